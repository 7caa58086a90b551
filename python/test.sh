#!/usr/bin/env bash
# The Python package's tests: builds vkem's bindings into a virtual
# environment (made on first use, from the package index) and runs pytest
# on lavapipe with the validation layer on, against the CLI cargo builds
# (and ASTRA, for the comparison example; pydicom writes the DICOM test
# files; RTK checks the per-view geometry).
set -euo pipefail
cd "$(dirname "$0")/.."
# The workspace's own target directory (cargo's default, or the user's
# CARGO_TARGET_DIR), so that `cargo test --release` and this script build
# shaderc (glslang) once between them.
target="${CARGO_TARGET_DIR:-$PWD/target}"
venv="${VKEM_VENV:-$HOME/.cache/vkem-python-venv}"
[ -x "$venv/bin/python" ] || python3 -m venv "$venv"
"$venv/bin/python" -m pip install -q --disable-pip-version-check \
  "maturin>=1.5,<2" "numpy>=1.22" "scipy>=1.8" "pytest>=7" "pydicom>=3" astra-toolbox itk-rtk
cargo build --release --bin vkem
VIRTUAL_ENV="$venv" PATH="$venv/bin:$PATH" maturin develop --release -q -m python/Cargo.toml
VKEM_BIN="$target/release/vkem" "$venv/bin/python" -m pytest -q python/tests
