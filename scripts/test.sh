#!/usr/bin/env bash
# The test command: installs what the tests need (the Rerun CLI and the minari package, from
# PyPI, in a venv under ~/.cache) and runs the whole suite in release mode.
set -euo pipefail
cd "$(dirname "$0")/.."
VENV="${DEADSTICK_VENV:-$HOME/.cache/deadstick-venv}"
if [ ! -x "$VENV/bin/rerun" ] || ! "$VENV/bin/python" -c "import minari" 2>/dev/null; then
    python3 -m venv "$VENV"
    "$VENV/bin/pip" install --quiet --disable-pip-version-check "rerun-sdk==0.36.3" "minari[arrow]==0.5.4" pillow
fi
export DEADSTICK_RERUN="$VENV/bin/rerun"
export DEADSTICK_PYTHON="$VENV/bin/python"
"$DEADSTICK_RERUN" analytics disable >/dev/null 2>&1 || true
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/deadstick-target}"
cargo test --release "$@"
