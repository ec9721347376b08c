#!/usr/bin/env bash
# The tests under the sanitizers, each in its own build folder:
#
#   scripts/sanitize.sh address   AddressSanitizer + UndefinedBehaviorSanitizer, the whole suite (build-asan)
#   scripts/sanitize.sh thread    ThreadSanitizer, the threaded parts: robot links, the camera watch,
#                                 procedure, daemon processes (build-tsan)
#
# Any report fails the run: UBSan halts on its first finding, ASan and TSan make the process fail
# (a daemon under test that exits non-zero fails its system test). Leak detection is off: OpenCV,
# Aravis and GLib keep global allocations for the life of the process. verify_asan_link_order=0:
# the SIGKILL system test preloads a small library into handeyed ahead of the ASan runtime. Third-party libraries are
# not instrumented; tests/tsan.supp lists the reports from inside them that TSan cannot judge.
# Warnings are not errors here: GCC's flow warnings (-Wmaybe-uninitialized inside std::regex)
# misfire on instrumented code; the release build of scripts/test.sh keeps -Werror.
#
# The statistical and coverage tests run a quarter of their seeded trials here
# (HANDEYE_TRIAL_FRACTION=0.25 unless set; tests/support/trials.hpp), with bounds derived from
# the count they ran: the sanitizers look for memory, undefined-behaviour and thread errors, which
# a few trials reach as well as many, and the statistics are checked at full size by
# scripts/test.sh. HANDEYE_TRIAL_FRACTION=1 runs them in full here too.
#
# The simulated cell the system tests start (handeye-sim, the tests' fixture) is the release
# build's when there is one (build/, made by scripts/test.sh; brought up to date here): rendering
# the simulator's frames under ASan took about 60 % of a system test's CPU time. The simulator's
# own code is still checked here, in process, by its tests (sim_tests: the renderer, the GigE
# camera, the robot, the frames prepared while the arm rests). HANDEYE_FIXTURE_SIM=PATH names
# another handeye-sim, HANDEYE_FIXTURE_SIM=self this build's own.
# package_deb is not run here: it checks the package of the release build (scripts/test.sh).
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
cd "$here"
kind=${1:?usage: scripts/sanitize.sh address|thread}
jobs=${HANDEYE_JOBS:-$(nproc)}
# Two tests per core, as scripts/test.sh runs them: measured, the ASan suite's tests use about half
# a core each on average (the system tests wait on the simulated robot's motion), so three at a
# time left the two cores short of work. At two per core beside a TSan build (load 4-6),
# System.AbortStopsTheJogInFlightAndDropsTheQueuedOnes once saw its first queued jog end before the
# abort came: that jog now takes 6 s instead of 3, and the whole ASan suite passed at four at a
# time beside another session's full suite (load 8-16; docs/testing.md).
test_jobs=${HANDEYE_TEST_JOBS:-$((2 * $(nproc)))}
export HANDEYE_TRIAL_FRACTION=${HANDEYE_TRIAL_FRACTION:-0.25}
say() { echo "sanitize.sh: $*" >&2; }
# ctest with the longest tests first (scripts/ctest-costs.sh), timed.
run_ctest() {
  local build=$1 name=$2 started=$SECONDS status=0
  shift 2
  bash scripts/ctest-costs.sh restore "$build" "$name"
  ctest --test-dir "$build" --output-on-failure -j "$test_jobs" --timeout 900 "$@" || status=$?
  bash scripts/ctest-costs.sh save "$build" "$name"
  say "$name: tests ran in $((SECONDS - started)) s"
  return $status
}
bash scripts/install-deps.sh >/dev/null
# The fixture simulator (above): "" means this build's own.
fixture_sim() {
  case "${HANDEYE_FIXTURE_SIM:-}" in
    self) echo "" ;;
    "")
      if [ -f build/CMakeCache.txt ] && cmake --build build --target handeye-sim >/dev/null; then
        echo "$here/build/sim/handeye-sim"
      else
        echo ""
      fi
      ;;
    *) echo "$HANDEYE_FIXTURE_SIM" ;;
  esac
}
sim=$(fixture_sim)
say "the simulated cell of the system tests: ${sim:-the handeye-sim of this build}"
case "$kind" in
  address)
    build=build-asan
    cmake -S . -B "$build" -DCMAKE_BUILD_TYPE=RelWithDebInfo -DHANDEYE_SANITIZE=address,undefined \
      -DHANDEYE_BUILD_BENCH=OFF -DHANDEYE_WERROR=OFF -DHANDEYE_FIXTURE_SIM="$sim" >/dev/null
    built_at=$SECONDS
    cmake --build "$build" -j "$jobs"
    say "asan: built in $((SECONDS - built_at)) s"
    # ReportInBrowser.TheChecksFail... checks the browser test's own checks: the code it runs is
    # Chromium's and the harness's; the page it breaks comes from the same `handeyectl report` of
    # the real data set as ReportInBrowser.RealDataSetReportLoadsCleanlyAndDrawsEveryPlot, which
    # runs here.
    ASAN_OPTIONS=detect_leaks=0:abort_on_error=1:verify_asan_link_order=0 UBSAN_OPTIONS=halt_on_error=1:print_stacktrace=1 \
      HANDEYE_SOAK_RUNS=3 run_ctest "$build" asan -E '^(package_deb|ReportInBrowser\.TheChecksFailOnAPageWhoseScriptThrowsOrWhosePlotsAreNotPainted)$'
    ;;
  thread)
    # Calibrations through the processes that differ from System.TaughtMaskCalibrationThroughTheDaemon
    # and ...OverCan only in their numbers (the mask unknown, the eye-to-hand set-up, the plans
    # compared, the arms with restricted rotation): the same daemon threads (service, procedure, camera watch, robot link) meet in
    # the same way, and the ASan stage and scripts/test.sh run them in full.
    tsan_same_threads='^System\.(UnknownMaskCalibrationThroughTheDaemon|EyeToHand.*|TheAdaptivePlanReachesTheFixedPlansStddevsInHalfTheViews|Restricted.*)$'
    build=build-tsan
    cmake -S . -B "$build" -DCMAKE_BUILD_TYPE=RelWithDebInfo -DHANDEYE_SANITIZE=thread \
      -DHANDEYE_BUILD_BENCH=OFF -DHANDEYE_WERROR=OFF -DHANDEYE_FIXTURE_SIM="$sim" >/dev/null
    built_at=$SECONDS
    cmake --build "$build" -j "$jobs" --target robot_modbus_driver_test robot_mbpoll_test robot_can_driver_test procedure_tests sim_tests daemon_tests system_tests camera_watch_tests handeyed handeyectl handeye-sim
    say "tsan: built in $((SECONDS - built_at)) s"
    TSAN_OPTIONS="halt_on_error=1:second_deadlock_stack=1:suppressions=$here/tests/tsan.supp" HANDEYE_SOAK_RUNS=2 \
      run_ctest "$build" tsan -R '^(ModbusDriver|CanDriver|SimulatedMotion|Mbpoll|Procedure|ServiceAuth|ServicePermissions|ServiceStatus|ServiceJog|ServiceMotion|ServiceBounds|ServiceReplies|MotionGate|System|Soak|StillSceneFrames|WatchedCamera)\.' \
        -E "$tsan_same_threads"
    ;;
  *) echo "sanitize.sh: $kind: must be address or thread" >&2; exit 64 ;;
esac
