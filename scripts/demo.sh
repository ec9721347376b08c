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
# configured for that cell) and runs `handeyectl calibrate`, printing progress, then the stored
# result next to the simulator's ground truth. Everything it starts stops when it ends.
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
    -h|--help) sed -n '2,13p' "$0"; exit 0 ;;
    *) echo "demo.sh: unknown argument $arg (see --help)" >&2; exit 64 ;;
  esac
done
bash scripts/install-deps.sh >/dev/null
build=${HANDEYE_BUILD_DIR:-build}
cmake -S . -B "$build" -DCMAKE_BUILD_TYPE=Release >/dev/null
cmake --build "$build" -j "$(nproc)" --target handeyectl handeyed handeye-sim >/dev/null
ctl="$build/daemon/handeyectl"

if [ "$mode" = offline ]; then
  out="$build/demo-offline"
  rm -rf "$out"
  "$ctl" simulate "$out" --plan translations --noise 0.3
  "$ctl" solve "$out" --output "$out/result.json" --truth "$out/truth.json" >/dev/null
  echo "result (handeye-result/1) written to $out/result.json"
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
"$ctl" --socket "$out/control.sock" calibrate
echo
echo "stored result next to the simulator's ground truth:"
"$ctl" compare "$out/state/result.json" "$out/truth.json"
echo "result: $out/state/result.json; recorded session: $(ls -d "$out"/state/sessions/* | head -n 1)"
