#!/usr/bin/env bash
# Where a suite's time goes: each test's wall time beside its CPU time (user + system, its child
# processes included: the daemon and simulators of the system tests), to tell the tests that
# compute from those that wait. A loaded machine stretches wall time, not CPU time, so compare CPU
# seconds across runs; the ratio cpu/wall says how much of a test's time is its own work.
#
#   scripts/ctest-cpu.sh BUILD [ctest arguments]   e.g. scripts/ctest-cpu.sh build -j2
#
# It configures BUILD to run every test process under this script (CMAKE_CROSSCOMPILING_EMULATOR,
# which gtest_discover_tests honours), runs ctest, puts the configuration back, and prints the
# tests sorted by wall time (BUILD/test-cpu.tsv keeps them: name, wall s, cpu s, cpu/wall) and
# the sums. Environment for the stages (HANDEYE_TRIAL_FRACTION, *SAN_OPTIONS) is the caller's.
set -uo pipefail
if [ "${1:-}" = --wrap ]; then  # one test process: run it, append its figures to HANDEYE_CPU_LOG
  shift
  name=""
  for a in "$@"; do case "$a" in --gtest_filter=*) name=${a#--gtest_filter=} ;; esac; done
  if [ -z "$name" ]; then exec "$@"; fi  # test discovery (--gtest_list_tests): not a test
  # In the background so that a signal to this wrapper (ctest's timeout, Ctrl-C) reaches the test.
  /usr/bin/time -f "%e %U %S" -o "$HANDEYE_CPU_LOG.$$" "$@" &
  child=$!
  trap 'kill -TERM "$child" 2>/dev/null' TERM INT HUP
  wait "$child"
  status=$?
  if kill -0 "$child" 2>/dev/null; then wait "$child"; status=$?; fi  # woken by a signal
  # time(1) writes "Command exited with non-zero status N" first when the test fails.
  read -r wall user sys < <(tail -1 "$HANDEYE_CPU_LOG.$$")
  rm -f "$HANDEYE_CPU_LOG.$$"
  awk -v n="$name" -v w="$wall" -v u="$user" -v s="$sys" 'BEGIN { printf "%s\t%s\t%.2f\n", n, w, u + s }' >>"$HANDEYE_CPU_LOG"
  exit $status
fi
build=${1:?usage: scripts/ctest-cpu.sh BUILD [ctest arguments]}
shift
here=$(cd "$(dirname "$0")/.." && pwd)
self="$here/scripts/ctest-cpu.sh"
log="$(cd "$build" && pwd)/test-cpu.log"
: >"$log"
cmake -S "$here" -B "$build" "-DCMAKE_CROSSCOMPILING_EMULATOR=$self;--wrap" >/dev/null
started=$SECONDS
HANDEYE_CPU_LOG=$log ctest --test-dir "$build" "$@"
status=$?
elapsed=$((SECONDS - started))
cmake -S "$here" -B "$build" -UCMAKE_CROSSCOMPILING_EMULATOR >/dev/null
awk -F'\t' '{ r = ($2 > 0) ? $3 / $2 : 0; printf "%s\t%.2f\t%.2f\t%.2f\n", $1, $2, $3, r }' "$log" |
  sort -t$'\t' -k2,2 -g -r >"$build/test-cpu.tsv"
rm -f "$log"
printf '%-90s %8s %8s %6s\n' test wall_s cpu_s cpu/wall
head -40 "$build/test-cpu.tsv" | awk -F'\t' '{ printf "%-90s %8.1f %8.1f %6.2f\n", $1, $2, $3, $4 }'
awk -F'\t' -v el="$elapsed" '{ w += $2; c += $3 } END {
  printf "%d tests: wall %.0f s summed, cpu %.0f s summed (%.0f%%); ctest ran %d s (load at the end: ", NR, w, c, (w > 0 ? 100 * c / w : 0), el }' "$build/test-cpu.tsv"
cut -d' ' -f1-3 /proc/loadavg | tr '\n' ')'
echo
exit $status
