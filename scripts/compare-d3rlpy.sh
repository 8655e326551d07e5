#!/usr/bin/env bash
# The engine's BC against d3rlpy's BC and IQL on one dataset, flown from the same fresh starts
# (python/bench/compare_d3rlpy.py). Sets up a venv with torch and d3rlpy 2.8.1 under ~/.cache
# once (torch from PyPI, about 3 GB with its CUDA libraries; d3rlpy with --no-deps, since it
# pins gymnasium 1.0.0 and works with 1.x), builds the engine and the Python package, makes
# the default dataset if it is missing, and runs the comparison. Arguments go to the script
# (e.g. --eval-n 200 --skip-iql). Takes about 8 minutes on 2 cores once set up.
set -euo pipefail
cd "$(dirname "$0")/.."
VENV="${DEADSTICK_D3RLPY_VENV:-$HOME/.cache/deadstick-d3rlpy-venv}"
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$PWD/target}"
if ! "$VENV/bin/python" -c "import torch, d3rlpy, minari" 2>/dev/null; then
    python3 -m venv "$VENV"
    "$VENV/bin/pip" install --quiet torch "minari[arrow]==0.5.4" "gymnasium>=1.1,<2" numpy
    "$VENV/bin/pip" install --quiet --no-deps d3rlpy==2.8.1 tqdm h5py gym gym-notices click \
        structlog colorama dataclasses-json marshmallow typing-inspect mypy-extensions \
        scikit-learn scipy joblib threadpoolctl narwhals cloudpickle
fi
"$VENV/bin/pip" install --quiet ./python
cargo build --release --bin engine
if [ ! -f datasets/deadstick/default-v0/data/metadata.json ]; then
    "$CARGO_TARGET_DIR/release/engine" dataset scenarios/default.ron --out datasets --episodes 500 --quiet
fi
"$VENV/bin/python" python/bench/compare_d3rlpy.py --datasets datasets --name default \
    --models models/default --out runs/d3rlpy "$@"
