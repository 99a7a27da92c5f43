#!/usr/bin/env bash
# Configures covlm in build/ (Release-with-debug-info, warnings as errors) and builds one set of
# targets, printing one line about what is built instead of the compiler's lines, which go to a
# log file (its tail is printed when the build fails).
#
#   bash scripts/build.sh            # covlm, the toolkit binary (what the main job needs)
#   bash scripts/build.sh tests      # covlm and covlm_tests (what the test suite needs)
#   bash scripts/build.sh benches    # the benchmarks under bench/
#   bash scripts/build.sh all        # every target
set -euo pipefail
cd "$(dirname "$0")/.."
what=${1:-covlm}
jobs=$(nproc 2>/dev/null || echo 2)

# Rough times on 2 cores from a fresh clone, so a newcomer knows what to expect.
case "$what" in
  covlm)   targets=(covlm);              label="covlm, the toolkit binary"; fresh="about 7 min" ;;
  tests)   targets=(covlm covlm_tests);  label="covlm and the test suite";  fresh="about 13 min" ;;
  benches) targets=(benches);            label="the benchmarks";            fresh="about 6 min" ;;
  all)     targets=(all);                label="every target";              fresh="about 17 min" ;;
  *) echo "build.sh: unknown target set '$what' (expected covlm, tests, benches or all)" >&2; exit 2 ;;
esac

mkdir -p build
log=build/build-$what.log
cmake -S . -B build -DCMAKE_BUILD_TYPE=RelWithDebInfo >build/configure.log 2>&1 || {
  echo "build.sh: cmake could not configure the build; the end of build/configure.log:" >&2
  tail -n 40 build/configure.log >&2
  exit 1
}

# Whether anything was rebuilt: make names every object it compiles and every target it links.
start=$(date +%s)
echo "build: $label ($fresh on $jobs cores from a fresh clone; seconds when up to date); log: $log"
status=0
if [ -t 1 ]; then
  # On a terminal, one line that follows make's percentage.
  cmake --build build -j "$jobs" --target "${targets[@]}" 2>&1 | tee "$log" | while IFS= read -r line; do
    if [[ $line =~ ^\[\ *([0-9]+)%\] ]]; then
      printf '\r  %3s%%  %ds ' "${BASH_REMATCH[1]}" "$(( $(date +%s) - start ))"
    fi
  done
  status=${PIPESTATUS[0]}
  printf '\r\033[K'
else
  cmake --build build -j "$jobs" --target "${targets[@]}" >"$log" 2>&1 || status=$?
fi
elapsed=$(( $(date +%s) - start ))
if [ "$status" -ne 0 ]; then
  echo "build: FAILED after ${elapsed}s; the end of $log:" >&2
  tail -n 60 "$log" >&2
  exit "$status"
fi
if grep -qE 'Building CXX object|Linking CXX' "$log"; then
  echo "build: done in ${elapsed}s"
else
  echo "build: up to date, nothing rebuilt (${elapsed}s)"
fi
