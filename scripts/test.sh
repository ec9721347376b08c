#!/usr/bin/env bash
# The project's test command: installs what is missing, builds (Release), runs every test.
# Usage: scripts/test.sh [--under-load] [--runs N] [--isolated] [extra ctest arguments]
#   --under-load  runs the suite under a CPU load the script starts itself (stress-ng, one busy
#                 worker per core, as another CPU-heavy job beside it would) and always stops:
#                 the check that no test's verdict depends on machine load. Implies --runs 3.
#   --runs N      runs the suite N times in a row; every run must pass (stops at the first that
#                 does not).
#   --isolated    runs the tests in a network namespace of their own, with a TMPDIR of their own,
#                 so that another test run on the machine (another checkout, a CI job) cannot hold
#                 the simulated GigE camera's fixed address 127.0.0.1:3956 (needs root).
# Without options it is what CI runs: one run, no load, the machine's own network and TMPDIR.
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
cd "$here"

under_load=0
isolated=0
runs=""
ctest_args=()
while [ $# -gt 0 ]; do
  case "$1" in
    --under-load) under_load=1 ;;
    --isolated) isolated=1 ;;
    --runs)
      [ $# -ge 2 ] || { echo "test.sh: --runs needs a number" >&2; exit 2; }
      runs=$2
      shift
      ;;
    --runs=*) runs=${1#--runs=} ;;
    *) ctest_args+=("$1") ;;
  esac
  shift
done
if [ -z "$runs" ]; then
  if [ "$under_load" -eq 1 ]; then runs=3; else runs=1; fi
fi
if ! [[ "$runs" =~ ^[1-9][0-9]*$ ]]; then
  echo "test.sh: --runs $runs: must be a whole number of at least 1" >&2
  exit 2
fi

# Each step says what it does and how long it usually takes (on stderr; the tools' own output
# follows it unchanged, so CI logs keep every compiler message).
say() { echo "test.sh: $*" >&2; }
say "installing the Debian packages that are missing (the first time: a few minutes; seconds after)..."
bash scripts/install-deps.sh
build=${HANDEYE_BUILD_DIR:-build}
jobs=${HANDEYE_JOBS:-$(nproc)}
# Two tests per core (HANDEYE_TEST_JOBS to change it): most tests wait (on the daemon, the
# simulated robot and camera, bounded timeouts) more than they compute (docs/testing.md, "CI's
# stages and their time"; scripts/ctest-cpu.sh measures it).
test_jobs=${HANDEYE_TEST_JOBS:-$((2 * $(nproc)))}
# The statistical tests at their full size here, whatever the environment says: this is the stage
# that checks the statistics (the sanitizer stages run a fraction of the trials; tests/support/trials.hpp).
export HANDEYE_TRIAL_FRACTION=1
say "configuring the build (CMake, Release, warnings as errors)..."
cmake -S . -B "$build" -DCMAKE_BUILD_TYPE=Release -DHANDEYE_WERROR=ON
say "building everything with $jobs jobs (about 5 minutes on 2 idle cores the first time, seconds after)..."
built_at=$SECONDS
cmake --build "$build" -j "$jobs"
say "built in $((SECONDS - built_at)) s"

runner=()
if [ "$isolated" -eq 1 ]; then
  private_tmp="$here/$build/tmp-isolated"
  rm -rf "$private_tmp"
  mkdir -p "$private_tmp"
  # Root: in a user namespace (unshare --map-root-user) the tests that switch to uid 65534 fail.
  if [ "$(id -u)" -ne 0 ]; then
    echo "test.sh: --isolated needs root (it creates a network namespace)" >&2
    exit 2
  fi
  if ! unshare --net true 2>/dev/null; then
    echo "test.sh: --isolated: cannot create a network namespace here (unshare --net failed)" >&2
    exit 2
  fi
  # The namespace's loopback starts down.
  runner=(env "TMPDIR=$private_tmp" unshare --net bash -c 'ip link set lo up && exec "$@"' isolated)
fi

# The load: stress-ng bounded by its own timeout (it stops by itself even if this script is
# killed), and stopped by its process id when the runs end, whichever way they end.
load_pid=""
stop_load() {
  if [ -n "$load_pid" ]; then
    kill "$load_pid" 2>/dev/null || true
    wait "$load_pid" 2>/dev/null || true
    load_pid=""
    echo "test.sh: load stopped"
  fi
}
trap stop_load EXIT
trap 'stop_load; exit 130' INT TERM
if [ "$under_load" -eq 1 ]; then
  workers=${HANDEYE_LOAD_CPUS:-$(nproc)}
  bound_s=$((runs * 3600))
  stress-ng --cpu "$workers" --timeout "${bound_s}s" --quiet &
  load_pid=$!
  echo "test.sh: load started: stress-ng --cpu $workers (pid $load_pid, stops by itself after ${bound_s} s)"
fi

# How many tests the arguments select (ctest -N lists them without running any).
count=$(ctest --test-dir "$build" -N "${ctest_args[@]}" | sed -n 's/^Total Tests: //p')
for ((run = 1; run <= runs; run++)); do
  if [ "$runs" -gt 1 ]; then echo "test.sh: run $run of $runs"; fi
  say "running ${count:-the} tests with $test_jobs jobs (the whole suite: about 4 minutes on 2 idle cores; ctest prints each as it ends)..."
  started=$SECONDS
  status=0
  bash scripts/ctest-costs.sh restore "$build" release  # the longest tests first
  "${runner[@]}" ctest --test-dir "$build" --output-on-failure -j "$test_jobs" "${ctest_args[@]}" || status=$?
  bash scripts/ctest-costs.sh save "$build" release
  say "tests ran in $((SECONDS - started)) s"
  if [ "$runs" -gt 1 ]; then
    echo "test.sh: run $run of $runs $([ "$status" -eq 0 ] && echo passed || echo FAILED) in $((SECONDS - started)) s"
  fi
  if [ "$status" -ne 0 ]; then exit "$status"; fi
done
