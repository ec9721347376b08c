#!/usr/bin/env bash
# Soak: N calibrations back to back against one daemon and the simulated cell (default 100).
# Prints, per run, the daemon's open descriptors and resident memory and the result's error
# against the truth; fails on a descriptor leak, more than 1 MB memory growth after the first
# calibration, or a result outside its own 3-sigma. The table goes to build/soak.txt too.
#
#   scripts/soak.sh [N]
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
cd "$here"
runs=${1:-100}
build=${HANDEYE_BUILD_DIR:-build}
bash scripts/install-deps.sh >/dev/null
cmake -S . -B "$build" -DCMAKE_BUILD_TYPE=Release >/dev/null
cmake --build "$build" -j "$(nproc)" --target system_tests handeyed handeyectl handeye-sim >/dev/null
HANDEYE_SOAK_RUNS=$runs "$build/tests/system/system_tests" --gtest_filter='Soak.*' | tee "$build/soak.txt"
