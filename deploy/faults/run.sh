#!/usr/bin/env bash
# The snake-rl fault suite, on the snake MDP (deploy/README.md, "The fault suite"): SIGKILLs
# of the learner, the sim workers, the robot bridge (virtual robot, journal on disk) and the
# edge router at random times (and restarts), cuts through a TCP proxy, floods of hostile
# payloads, a learner without a checkpoint, a damaged checkpoint, an e-stop across a bridge
# restart, a full journal, a bridge kill during a learner outage. Prints and writes
# (report.json) acknowledged data lost, transitions counted twice, real transitions lost,
# hostile transitions folded, moves while latched, learner panics and time to recover; exits
# non-zero unless all must-be-zero figures are zero.
#
#   deploy/faults/run.sh            # bounded: whole rounds for at least 60 s (what .ci/run runs)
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
