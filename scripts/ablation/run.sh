#!/usr/bin/env bash
# Dataset ablations of the v2 behaviour cloning policy, evaluated on held-out maps and goals
# (scripts/ablation/{size,diversity}.ron: held-out terrain seeds and goals).
#   size:      the first 500, 2 000, 8 000 and 16 000 episodes of datasets/general (1 000 maps);
#   diversity: 2 000 episodes drawn from 1, 10, 100 and 1 000 maps (1 000: the same prefix).
# Every arm trains a BC policy with the shipped recipe (2 × 256, batch 256, cosine) for
# STEPS steps (default 20 000, the shipped recipe: at 6 000 steps every arm, the full 8 000
# episodes included, landed on 0–25% of these starts, so shorter runs measure the training
# length, not the data) and keeps its last weights (the small arms' best validation loss
# comes early, at a high learning rate, and those weights fly far worse), then all arms fly
# the same starts. Resumable: datasets and
# models that exist are kept. Run from the repository root after
#   engine dataset scenarios/general.ron --out datasets/general --episodes 16000
# Writes runs/ablation/{size,diversity}/success.png and summary.csv.
set -euo pipefail
cd "$(dirname "$0")/../.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$PWD/target}"
E="${DEADSTICK_ENGINE:-$CARGO_TARGET_DIR/release/engine}"
[ -x "$E" ] || cargo build --release --bin engine
STEPS="${STEPS:-20000}"
W=runs/ablation
mkdir -p "$W/models"
# Diversity datasets: scenarios/general.ron with fewer maps.
for m in 1 10 100; do
    if [ ! -f "$W/data/m$m/deadstick/general_m$m-v0/data/metadata.json" ]; then
        sed -e "s/name: \"general\"/name: \"general_m$m\"/" -e "s/maps: 1000,/maps: $m,/" \
            scenarios/general.ron > "$W/general_m$m.ron"
        "$E" dataset "$W/general_m$m.ron" --out "$W/data/m$m" --episodes 2000 --quiet
    fi
done
train() { # name dataset-root max-episodes
    cat > "$W/models/$1.train.ron" <<RON
TrainConfig(
    dataset: "../../../$2",
    out: "$1",
    models: [Policy],
    net: NetConfig(hidden: [256, 256]),
    max_steps: $STEPS,
    max_episodes: Some($3),
    seed: 0,
)
RON
    "$E" train "$W/models/$1.train.ron" --quiet
}
train n500 datasets/general 500
train n2000 datasets/general 2000
train n8000 datasets/general 8000
train n16000 datasets/general 16000
for m in 1 10 100; do train "m$m" "$W/data/m$m" 2000; done
"$E" run scripts/ablation/size.ron --out "$W/size" --quiet
"$E" run scripts/ablation/diversity.ron --out "$W/diversity" --quiet
echo "wrote $W/size/success.png and $W/diversity/success.png (summary.csv beside each)"
