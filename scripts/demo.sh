#!/usr/bin/env bash
# The main job: a complete calibration against the simulated cell, result next to ground truth.
#
#   scripts/demo.sh              taught mask: the paper's translation-only plan
#   scripts/demo.sh --tilted     mask pose unknown: tilted views, the mask pose estimated too
#   scripts/demo.sh --can        the robot over CAN (PiPER frames) instead of Modbus/TCP
#   scripts/demo.sh --offline    no processes: synthetic observations solved by handeyectl solve
#
# Installs what is missing and builds (Release). Then starts handeye-sim (a robot controller on
# Modbus/TCP 127.0.0.1, or with --can on a CAN seam socket, and a GigE Vision camera on
# 127.0.0.1, one process), handeyed (the service,
# configured for that cell) and runs `handeyectl calibrate` (a progress bar on a terminal, lines
# otherwise), then prints the stored result next to the simulator's ground truth and the path of
# the calibration report (report.html). Everything it starts stops when it ends.
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
cd "$here"
mode=taught
link=modbus
for arg in "$@"; do
  case "$arg" in
    --tilted) mode=tilted ;;
    --can) link=can ;;
    --offline) mode=offline ;;
    -h|--help) sed -n '2,14p' "$0"; exit 0 ;;
    *) echo "demo.sh: unknown argument $arg (see --help)" >&2; exit 64 ;;
  esac
done
build=${HANDEYE_BUILD_DIR:-build}
mkdir -p "$build"
# Each step says what it does and how long it usually takes; its output goes to a log, whose end
# is printed if the step fails.
step() {
  local what=$1 log=$2 started=$SECONDS
  shift 2
  echo "demo.sh: $what..."
  if ! "$@" >"$log" 2>&1; then
    echo "demo.sh: failed: $*; the end of $log:" >&2
    tail -n 40 "$log" >&2
    exit 1
  fi
  echo "demo.sh:   done in $((SECONDS - started)) s"
}
step "installing the Debian packages that are missing (the first time: a few minutes; seconds after)" \
  "$build/demo-install.log" bash scripts/install-deps.sh
step "configuring the build (CMake, Release)" "$build/demo-configure.log" \
  cmake -S . -B "$build" -DCMAKE_BUILD_TYPE=Release
step "building handeyectl, handeyed and handeye-sim (about 5 minutes on 2 cores the first time, seconds after)" \
  "$build/demo-build.log" cmake --build "$build" -j "$(nproc)" --target handeyectl handeyed handeye-sim
ctl="$build/daemon/handeyectl"

if [ "$mode" = offline ]; then
  out="$build/demo-offline"
  rm -rf "$out"
  "$ctl" simulate "$out" --plan translations --noise 0.3
  "$ctl" solve "$out" --output "$out/result.json" --truth "$out/truth.json" >/dev/null
  "$ctl" report "$out/result.json" --output "$out/report.html" >/dev/null
  echo "result (handeye-result/1) written to $out/result.json"
  echo "report: $(realpath "$out/report.html") (open it in a browser)"
  exit 0
fi

out="$build/demo-cell-$mode-$link"
rm -rf "$out"
mkdir -p "$out"
pids=()
cleanup() {
  for p in "${pids[@]}"; do kill "$p" 2>/dev/null || true; done
  wait 2>/dev/null || true
}
trap cleanup EXIT
extra=()
[ "$mode" = tilted ] && extra+=(--unknown-mask)
[ "$link" = can ] && extra+=(--link can --can-socket "$out/can.sock")
"$build/sim/handeye-sim" --port 0 --map config/presets/generic.toml --camera-address 127.0.0.1 \
  --truth "$out/truth.json" --daemon-config "$out/handeyed.toml" --lifetime 300 "${extra[@]}" >"$out/sim.log" 2>&1 &
pids+=($!)
for _ in $(seq 100); do [ -s "$out/handeyed.toml" ] && break; sleep 0.1; done
[ -s "$out/handeyed.toml" ] || { echo "demo.sh: handeye-sim did not start:"; cat "$out/sim.log"; exit 1; }
"$build/daemon/handeyed" --config "$out/handeyed.toml" >"$out/handeyed.log" 2>&1 &
pids+=($!)
for _ in $(seq 100); do [ -S "$out/control.sock" ] && "$ctl" --socket "$out/control.sock" status >/dev/null 2>&1 && break; sleep 0.1; done
echo "simulated cell: $(head -n 1 "$out/sim.log" | sed 's/^handeye-sim: //')"
echo "handeyed: $("$ctl" --socket "$out/control.sock" --json status)"
echo "demo.sh: calibrating: the robot visits the planned views (on the simulated cell: under a minute)..."
"$ctl" --socket "$out/control.sock" calibrate
echo
echo "stored result next to the simulator's ground truth:"
"$ctl" compare "$out/state/result.json" "$out/truth.json"
echo "result: $out/state/result.json; recorded session: $(ls -d "$out"/state/sessions/* | head -n 1)"
# The calibration report handeyed writes beside every result it stores (docs/formats.md).
if [ -s "$out/state/report.html" ]; then
  echo "report: $(realpath "$out/state/report.html") (open it in a browser: the result, its uncertainty, the convergence and the residuals)"
else
  echo "demo.sh: no calibration report at $out/state/report.html (see $out/handeyed.log)" >&2
  exit 1
fi
