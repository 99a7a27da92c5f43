#!/usr/bin/env bash
# The main job on the bundled sample: install, build the covlm binary (only it: the tests and
# benchmarks are not needed here), generate a small synthetic V2X-Seq-SPD tree, read it back,
# build the rule layers and offline drafts, write the release (with every item marked pending,
# since nobody has reviewed the sample), render one review sheet, and say what you got.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install-deps.sh
bash scripts/build.sh covlm
out=${COVLM_SAMPLE_DIR:-sample}
covlm=./build/covlm
log=$out/run.log
mkdir -p "$out"
: >"$log"

# Each step prints one line; its full output is in the run log (its tail is shown on failure).
step() {
  local name=$1
  shift
  local t0
  t0=$(date +%s%N)
  if ! "$@" >>"$log" 2>&1; then
    echo "sample: $name FAILED; the end of $log:" >&2
    tail -n 40 "$log" >&2
    exit 1
  fi
  local ms=$(( ($(date +%s%N) - t0) / 1000000 ))
  printf 'sample: %-46s %3d.%01ds\n' "$name" $((ms / 1000)) $((ms % 1000 / 100))
}

step "synthetic tree (4 sequences x 120 frames)" \
  $covlm synth --out "$out" --seed 7 --sequences 4 --frames 120 --images keyframes --force
step "inspect the tree" $covlm inspect --spd "$out/V2X-Seq-SPD"
rm -f "$out/work.db" "$out/work.db-wal" "$out/work.db-shm"
step "build rule layers and offline drafts" \
  $covlm build --spd "$out/V2X-Seq-SPD" --work "$out/work.db" --drafter offline
step "release (pending items included)" \
  $covlm export --work "$out/work.db" --out "$out/release" --include-pending --force

echo
$covlm stats --work "$out/work.db" | tee -a "$log"
echo

# One evaluation frame that has both annotated views, and its L4 review sheet.
views=$out/release/cdqa_eval/images
frame=$(find "$views" -name '*.roadside.jpg' -printf '%f\n' 2>/dev/null | sort | head -n 1)
frame=${frame%.roadside.jpg}
sheet=""
if [ -n "$frame" ] && [ -f "$views/$frame.ego.jpg" ]; then
  rm -rf "$out/sheets"
  step "one review sheet ($frame, L4)" \
    $covlm review sheets --work "$out/work.db" --out "$out/sheets" --layer L4 --sample "$frame"
  sheet=$(find "$out/sheets" -name '*.png' | sort | head -n 1)
fi

validity=$out/release/stats/cdqa_validity.json
verdict="not in this release"
if [ -f "$validity" ]; then
  case "$(grep -o '"passed": *[a-z]*' "$validity" | head -n 1 | grep -o '[a-z]*$')" in
    true) verdict="passed (the text alone does not answer the roadside tasks)" ;;
    false) verdict="FAILED (the text alone answers a roadside task; see the file)" ;;
    *) verdict="unreadable" ;;
  esac
fi

first_item=$(find "$out/sheets" -name '*.png' -printf '%f\n' 2>/dev/null | sort | head -n 1)
first_item=${first_item%.png}
first_item=${first_item:-$frame.L4}

cat <<EOF

What you got
  release          $out/release/  (docs/release.md; pending items are marked)
  annotated views  $views/$frame.ego.jpg
                   $views/$frame.roadside.jpg
  review sheet     ${sheet:-"(none: no evaluation frame with both views)"}
  validity report  $validity: $verdict
  work database    $out/work.db     tree: $out/V2X-Seq-SPD  (ground truth: $out/ground-truth)
  run log          $log

What a reviewer types next
  $covlm review register alice --work $out/work.db
  $covlm review --work $out/work.db --reviewer alice --layer L4
  $covlm review mark $first_item --work $out/work.db --reviewer alice --pass
EOF
