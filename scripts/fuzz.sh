#!/usr/bin/env bash
# Builds the libFuzzer targets (clang, AddressSanitizer + UndefinedBehaviorSanitizer) and runs
# each for SECONDS (default 30), starting from fuzz/corpus/TARGET; replays fuzz/regressions/TARGET
# (inputs that once crashed) first. A crash fails the script and leaves its input in build-fuzz/.
#
#   scripts/fuzz.sh [SECONDS]      e.g. scripts/fuzz.sh 600 for a longer run
#   scripts/fuzz.sh --ci           a short, reproducible run (seed 1, fixed run counts): .ci/run
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
cd "$here"
secs=${1:-30}
ci=0
if [ "$secs" = --ci ]; then ci=1; secs=0; fi
declare -A ci_runs=([fuzz_session]=20000 [fuzz_result]=20000 [fuzz_config]=50000 [fuzz_modbus]=100000 [fuzz_can]=200000 [fuzz_detect]=2000 [fuzz_request]=5000 [fuzz_reply]=1000)
build=${HANDEYE_FUZZ_BUILD_DIR:-build-fuzz}
targets=(fuzz_session fuzz_result fuzz_config fuzz_request fuzz_reply fuzz_modbus fuzz_can fuzz_detect)
cmake -S . -B "$build" -DCMAKE_CXX_COMPILER=clang++ -DCMAKE_BUILD_TYPE=RelWithDebInfo -DHANDEYE_FUZZ=ON \
  -DHANDEYE_BUILD_TESTS=OFF -DHANDEYE_BUILD_BENCH=OFF >/dev/null
cmake --build "$build" -j "$(nproc)" --target "${targets[@]}"
status=0
for t in "${targets[@]}"; do
  name=${t#fuzz_}
  work="$build/corpus/$name"
  mkdir -p "$work" "$build/artifacts/$name" "fuzz/corpus/$name"
  if [ -d "fuzz/regressions/$name" ] && [ -n "$(ls -A "fuzz/regressions/$name")" ]; then
    "$build/fuzz/$t" -runs=0 "fuzz/regressions/$name"/* >/dev/null 2>&1 || { echo "fuzz: $t crashes on a regression input"; status=1; }
  fi
  if [ $ci -eq 1 ]; then
    limit=(-seed=1 -runs="${ci_runs[$t]}")
    rm -rf "$work" && mkdir -p "$work"  # reproducible: start from the committed corpus only
  else
    limit=(-max_total_time="$secs")
  fi
  if "$build/fuzz/$t" "${limit[@]}" -timeout=10 -rss_limit_mb=2048 -print_final_stats=1 \
       -artifact_prefix="$build/artifacts/$name/" "$work" "fuzz/corpus/$name" >"$build/$name.log" 2>&1; then
    echo "fuzz: $t: $(grep -m1 -o 'stat::number_of_executed_units: *[0-9]*' "$build/$name.log" | grep -o '[0-9]*$') runs, no crash"
  else
    echo "fuzz: $t FAILED (see $build/$name.log and $build/artifacts/$name/)"
    tail -20 "$build/$name.log"
    status=1
  fi
done
exit $status
