#!/usr/bin/env bash
# The test command: installs what the tests need (the Rerun CLI, the minari package, and
# safetensors for scripts/fold_ensemble.py, from PyPI, in a venv under ~/.cache), runs the
# whole Rust suite in release mode, then builds the Python package (`python/`, PyO3 + maturin)
# into a fresh venv with Gymnasium and runs its tests (Gymnasium's env checker, the vector
# environment against Gymnasium's SyncVectorEnv, a dataset of the engine read with minari and
# replayed). Arguments go to `cargo test`; DEADSTICK_SKIP_PYTHON=1 skips the Python part.
set -euo pipefail
cd "$(dirname "$0")/.."
VENV="${DEADSTICK_VENV:-$HOME/.cache/deadstick-venv}"
if [ ! -x "$VENV/bin/rerun" ] || ! "$VENV/bin/python" -c "import minari, safetensors" 2>/dev/null; then
    python3 -m venv "$VENV"
    "$VENV/bin/pip" install --quiet --disable-pip-version-check "rerun-sdk==0.36.3" "minari[arrow]==0.5.4" pillow safetensors
fi
export DEADSTICK_RERUN="$VENV/bin/rerun"
export DEADSTICK_PYTHON="$VENV/bin/python"
"$DEADSTICK_RERUN" analytics disable >/dev/null 2>&1 || true
# The same build as the README's run command (`cargo run --release` builds into ./target), so
# a fresh machine compiles every crate once; CI points CARGO_TARGET_DIR at a folder it keeps.
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$PWD/target}"
cargo test --release "$@"

if [ "${DEADSTICK_SKIP_PYTHON:-0}" = 1 ]; then
    exit 0
fi
# The Python package, installed the way a user installs it (`pip install ./python`), in a
# venv made for this run.
PYVENV="$(mktemp -d "${TMPDIR:-/tmp}/deadstick-pytest.XXXXXX")"
trap 'rm -rf "$PYVENV"' EXIT
python3 -m venv "$PYVENV"
"$PYVENV/bin/pip" install --quiet --disable-pip-version-check "./python[test]"
DEADSTICK_ENGINE="$CARGO_TARGET_DIR/release/engine" "$PYVENV/bin/python" -m pytest -q python/tests
