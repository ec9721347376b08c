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
built_at=$SECONDS
cmake --build "$build" -j "$(nproc)" --target "${targets[@]}"
echo "fuzz: built in $((SECONDS - built_at)) s" >&2

# One target: its regressions replayed, then fuzzed; the verdict (one line, "ok ..." or "FAILED ...")
# in $build/NAME.verdict, printed once every target has run.
fuzz_one() {
  local t=$1 name=${1#fuzz_} limit=() verdict
  local work="$build/corpus/$name"
  mkdir -p "$work" "$build/artifacts/$name" "fuzz/corpus/$name"
  verdict="$build/$name.verdict"
  : >"$verdict"
  if [ -d "fuzz/regressions/$name" ] && [ -n "$(ls -A "fuzz/regressions/$name")" ]; then
    "$build/fuzz/$t" -runs=0 "fuzz/regressions/$name"/* >/dev/null 2>&1 ||
      echo "FAILED fuzz: $t crashes on a regression input" >>"$verdict"
  fi
  if [ $ci -eq 1 ]; then
    limit=(-seed=1 -runs="${ci_runs[$t]}")
    rm -rf "$work" && mkdir -p "$work"  # reproducible: start from the committed corpus only
  else
    limit=(-max_total_time="$secs")
  fi
  if "$build/fuzz/$t" "${limit[@]}" -timeout=10 -rss_limit_mb=2048 -print_final_stats=1 \
       -artifact_prefix="$build/artifacts/$name/" "$work" "fuzz/corpus/$name" >"$build/$name.log" 2>&1; then
    echo "ok fuzz: $t: $(grep -m1 -o 'stat::number_of_executed_units: *[0-9]*' "$build/$name.log" | grep -o '[0-9]*$') runs, no crash" >>"$verdict"
  else
    echo "FAILED fuzz: $t FAILED (see $build/$name.log and $build/artifacts/$name/)" >>"$verdict"
  fi
}

# The targets run side by side, one per core (each fuzzer is one process on one core; a fixed run
# count and seed make the --ci run the same whichever order they end in).
ran_at=$SECONDS
running=0
for t in "${targets[@]}"; do
  fuzz_one "$t" &
  running=$((running + 1))
  if [ "$running" -ge "$(nproc)" ]; then wait -n || true; running=$((running - 1)); fi
done
wait
echo "fuzz: ran in $((SECONDS - ran_at)) s" >&2
status=0
for t in "${targets[@]}"; do
  name=${t#fuzz_}
  verdict="$build/$name.verdict"
  sed 's/^ok //; s/^FAILED //' "$verdict"
  if grep -q '^FAILED' "$verdict" || ! grep -q '^ok' "$verdict"; then
    status=1
    tail -20 "$build/$name.log"
  fi
done
exit $status
