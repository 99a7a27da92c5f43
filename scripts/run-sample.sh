#!/usr/bin/env bash
# The main job on the bundled sample: install, build, generate a small synthetic V2X-Seq-SPD
# tree, read it back, build the rule layers and offline drafts, and write the release (with
# every item marked pending, since nobody has reviewed the sample).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install-deps.sh
bash scripts/build.sh
out=${COVLM_SAMPLE_DIR:-sample}
covlm=./build/covlm
$covlm synth --out "$out" --seed 7 --sequences 4 --frames 120 --images keyframes --force
$covlm inspect --spd "$out/V2X-Seq-SPD"
rm -f "$out/work.db" "$out/work.db-wal" "$out/work.db-shm"
$covlm build --spd "$out/V2X-Seq-SPD" --work "$out/work.db" --drafter offline
$covlm stats --work "$out/work.db"
$covlm export --work "$out/work.db" --out "$out/release" --include-pending --force
echo "sample tree:   $out/V2X-Seq-SPD (ground truth beside it: $out/ground-truth)"
echo "work database: $out/work.db"
echo "release:       $out/release (items pending review are included and marked; see docs/release.md)"
