#!/usr/bin/env bash
# The snake-rl fault suite, on the snake MDP: SIGKILLs of the learner, the sim workers, the
# robot bridge (virtual robot, journal on disk) and the edge router at random times (and
# restarts), the robot bridge and a worker cut off from the learner by a TCP proxy, floods
# of hostile payloads on the transition keys. Prints and writes (report.json) acknowledged
# data lost, transitions counted twice, real transitions lost, learner panics and time to
# recover; exits non-zero unless all must-be-zero figures are zero.
#
#   deploy/faults/run.sh            # bounded: 60 s of faults (what .ci/run runs, < 2.5 min)
#   deploy/faults/run.sh 1800 7     # 30 min of faults, schedule seed 7
set -euo pipefail
cd "$(dirname "$0")/../.."
duration="${1:-60}"
seed="${2:-1}"
out="${FAULTS_DIR:-target/faults}"
mkdir -p "$out"
# snakectl runs every role itself (learner, sim-worker, robot-bridge, router subcommands).
cargo build --release -p deploy --bin snakectl
./target/release/snakectl faults --duration "$duration" --seed "$seed" \
    --dir "$out/nodes" --json "$out/report.json"
