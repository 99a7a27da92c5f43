#!/usr/bin/env bash
# The main job on the bundled sample: install, build, generate a small synthetic V2X-Seq-SPD
# tree and read it back. Later stages extend this same script until it ends in a release.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install-deps.sh
bash scripts/build.sh
out=${COVLM_SAMPLE_DIR:-sample}
./build/covlm synth --out "$out" --seed 7 --sequences 4 --frames 120 --images keyframes --force
./build/covlm inspect --spd "$out/V2X-Seq-SPD"
echo "sample tree: $out/V2X-Seq-SPD (ground truth: $out/ground-truth)"
