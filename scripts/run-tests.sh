#!/usr/bin/env bash
# Install, build covlm and its test binary (not the benchmarks: no test runs one), and run the
# whole test suite (CTest over GoogleTest).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install-deps.sh
bash scripts/build.sh tests
cd build
ctest --output-on-failure -j "$(nproc 2>/dev/null || echo 2)"
