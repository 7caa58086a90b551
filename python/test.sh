#!/usr/bin/env bash
# The Python package's tests: builds vkem's bindings into a virtual
# environment (made on first use, from the package index) and runs pytest
# on lavapipe with the validation layer on, against the CLI cargo builds
# (and ASTRA, for the comparison example).
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/vkem-target}"
venv="${VKEM_VENV:-$HOME/.cache/vkem-python-venv}"
[ -x "$venv/bin/python" ] || python3 -m venv "$venv"
"$venv/bin/python" -m pip install -q --disable-pip-version-check \
  "maturin>=1.5,<2" "numpy>=1.22" "scipy>=1.8" "pytest>=7" astra-toolbox
cargo build --release --bin vkem
VIRTUAL_ENV="$venv" PATH="$venv/bin:$PATH" maturin develop --release -q -m python/Cargo.toml
VKEM_BIN="$CARGO_TARGET_DIR/release/vkem" "$venv/bin/python" -m pytest -q python/tests
