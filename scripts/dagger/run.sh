#!/usr/bin/env bash
# DAgger with the planner as the expert (not offline: a policy flies in the loop), one round:
#   1. datasets/general_dagger: scenarios/general_dagger.ron, the worlds and plans of
#      scenarios/general.ron plus, per attempt, two plans from states that the round-0 policy
#      (the shipped models/general, BC on datasets/general alone) flew to;
#   2. the round-1 policy, runs/dagger/model: the shipped recipe on that dataset
#      (scripts/dagger/train.ron);
#   3. the round-0 and round-1 policies flown from the same held-out starts
#      (scripts/dagger/eval.ron: forest_oob's conditions and maps, none of them a training
#      seed), written to runs/dagger (summary.csv, success.png).
# Resumable: the dataset job resumes, training resumes from its checkpoint.
# Run from the repository root.
set -euo pipefail
cd "$(dirname "$0")/../.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$PWD/target}"
E="${DEADSTICK_ENGINE:-$CARGO_TARGET_DIR/release/engine}"
[ -x "$E" ] || cargo build --release --bin engine
"$E" dataset scenarios/general_dagger.ron --out datasets/general_dagger --episodes 16000 --quiet
"$E" train scripts/dagger/train.ron --quiet
"$E" run scripts/dagger/eval.ron --out runs/dagger --quiet
python3 scripts/paired.py runs/dagger/results.json bc_v2 bc_v2_r1
