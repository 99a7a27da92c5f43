#!/usr/bin/env bash
# Regenerates the README's pictures under docs/images/ from the sample (scripts/run-sample.sh
# writes it): one annotated view pair (ego | roadside) side by side and one review sheet, both
# scaled down to a width that reads on a repository page. Needs ImageMagick (installed here if
# missing).
set -euo pipefail
cd "$(dirname "$0")/.."
out=${COVLM_SAMPLE_DIR:-sample}
views=$out/release/cdqa_eval/images
if [ ! -d "$views" ] || [ ! -d "$out/sheets" ]; then
  echo "readme-images: run scripts/run-sample.sh first (no $views or $out/sheets)" >&2
  exit 1
fi
if ! convert -version 2>/dev/null | grep -q ImageMagick; then
  SUDO=""; if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi
  $SUDO apt-get install -y -qq --no-install-recommends imagemagick >/dev/null
fi
frame=$(find "$views" -name '*.roadside.jpg' -printf '%f\n' | sort | head -n 1)
frame=${frame%.roadside.jpg}
sheet=$(find "$out/sheets" -name '*.png' | sort | head -n 1)
mkdir -p docs/images
# Both views to one height, then side by side with a white gap.
convert "$views/$frame.ego.jpg" "$views/$frame.roadside.jpg" -resize x540 \
  -bordercolor white -border 6x0 +append -resize 1400x -strip -quality 85 \
  docs/images/readme-view-pair.jpg
convert "$sheet" -resize 1400x -strip -quality 85 docs/images/readme-review-sheet.jpg
echo "readme-images: docs/images/readme-view-pair.jpg ($frame), docs/images/readme-review-sheet.jpg ($(basename "$sheet"))"
