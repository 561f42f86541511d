#!/usr/bin/env bash
# Cross-builds robot-bridge for the Raspberry Pi (aarch64, 64-bit Raspberry Pi OS) as it ships
# (`--no-default-features --features rpi`), checks that no physics, plotting or progress crate
# reached it, reports its size and build time, and smoke-tests an aarch64 build with the
# virtual robot added (`--features rpi,virtual`: the Pi's GPIO cannot be emulated) under
# qemu-user against a learner on loopback. Installs the cross C compiler and qemu if missing.
# Usage: deploy/pi/cross-check.sh   (from anywhere; CI calls it from .ci/run)
set -euo pipefail
cd "$(dirname "$0")/../.."
TARGET=aarch64-unknown-linux-gnu

if ! command -v aarch64-linux-gnu-gcc >/dev/null || ! command -v qemu-aarch64 >/dev/null; then
  apt-get update -qq
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq gcc-aarch64-linux-gnu qemu-user >/dev/null
fi
rustup target list --installed | grep -qx "$TARGET" || rustup target add "$TARGET"

export CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_LINKER=aarch64-linux-gnu-gcc
export CC_aarch64_unknown_linux_gnu=aarch64-linux-gnu-gcc
export AR_aarch64_unknown_linux_gnu=aarch64-linux-gnu-ar

PI_FEATURES=(--no-default-features --features rpi)
echo "== dependency check: no physics, plotting or progress crates in the Pi build"
if cargo tree -p robot_bridge --target "$TARGET" "${PI_FEATURES[@]}" -e normal --prefix none \
    | grep -E '^(rapier2d|plotters|indicatif) '; then
  echo "FAIL: the Pi build pulls a physics, plotting or progress crate" >&2
  exit 1
fi

is_aarch64() { [ "$(od -An -tx2 -j18 -N2 "$1" | tr -d ' ')" = "00b7" ]; }  # ELF e_machine
echo "== cross-build (the Pi's binary) ($(date +%T))"
START=$(date +%s)
cargo build --release -p robot_bridge --target "$TARGET" "${PI_FEATURES[@]}" --bin robot-bridge
BIN="target/$TARGET/release/robot-bridge"
is_aarch64 "$BIN" || { echo "FAIL: $BIN is not an aarch64 binary" >&2; exit 1; }
echo "pi binary: $(stat -c %s "$BIN") bytes, built in $(( $(date +%s) - START )) s"

echo "== cross-build with the virtual robot, for the qemu smoke test ($(date +%T))"
# (same target dir: the dependencies are shared; this binary replaces the Pi one, measured above)
cargo build --release -p robot_bridge --target "$TARGET" --features rpi,virtual --bin robot-bridge
is_aarch64 "$BIN" || { echo "FAIL: $BIN is not an aarch64 binary" >&2; exit 1; }

echo "== smoke test under qemu-aarch64 against a learner on loopback ($(date +%T))"
# The learner and the worker as snakectl runs them: the same build as deploy/faults/run.sh's,
# so CI builds the host's binaries once.
cargo build --release -p deploy --bin snakectl
WORK=$(mktemp -d)
PIDS=()
cleanup() { for p in "${PIDS[@]}"; do kill -9 "$p" 2>/dev/null || true; done; rm -rf "$WORK"; }
trap cleanup EXIT
PORT=$(python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])')
EP="tcp/127.0.0.1:$PORT"
FLEET=cross
# Durable (the bridge deletes journal records only on durable acks), its state in $WORK.
target/release/snakectl learner --fleet $FLEET --env snake --listen "$EP" --publish-interval-ms 100 \
  --ack-interval-ms 200 --duration 60 --state-dir "$WORK/learner-state" \
  >"$WORK/learner.out" 2>"$WORK/learner.err" &
PIDS+=($!)
disown $!
sleep 1
target/release/snakectl sim-worker --fleet $FLEET --env snake --connect "$EP" --envs 1 --rate 30 \
  --duration 3 --id w0 >"$WORK/worker.out" 2>"$WORK/worker.err"
cat >"$WORK/bridge.json" <<JSON
{"id":"pi","journal":{"dir":"$WORK/journal"},"policy_max_age_s":60,
 "hardware":{"virtual":{"speedup":10.0}}}
JSON
timeout 120 qemu-aarch64 -L /usr/aarch64-linux-gnu "$BIN" --fleet $FLEET --connect "$EP" \
  --config "$WORK/bridge.json" --duration 8 --drain-ms 5000 >"$WORK/bridge.out" 2>"$WORK/bridge.err" \
  || { tail -20 "$WORK/bridge.err"; exit 1; }
SUMMARY=$(tail -1 "$WORK/bridge.out")
echo "bridge (aarch64 under qemu): $SUMMARY" | cut -c1-400
python3 - "$SUMMARY" <<'PY'
import json, sys
s = json.loads(sys.argv[1])
assert s["transitions"] > 0, "the aarch64 bridge made no transitions"
assert s["acked_transitions"] == s["transitions"], "not every transition was acknowledged"
assert s["journal"]["unacked_transitions"] == 0
print(f"OK: {s['transitions']} real transitions from the aarch64 bridge, all acknowledged; "
      f"jitter p99 {s['jitter']['p99_us']:.0f} us under emulation")
PY
