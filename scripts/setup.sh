#!/usr/bin/env bash
# One-time (idempotent) set-up on a fresh machine: Python venv at .venv with the training
# stack, the Rust simulator bindings built into it with maturin, and the release binaries.
set -euo pipefail
cd "$(dirname "$0")/.."
root=$PWD
# A fresh clone needs about 10 GB (measured on a clean clone of 793ca8e after `.ci/run`): .venv
# 5.9 GB (torch's PyPI wheel pulls ~4 GB of CUDA libraries; no CPU-only index is reachable
# here), target/ 2.0 GB, the test run's pytest tmp dirs 1.5 GB. Warn below 12 GB rather than
# fail with ENOSPC half-way through a link, as CI once did.
free_kb=$(df -Pk . | awk 'NR==2 {print $4}')
if [ "${free_kb:-0}" -lt $((12 * 1024 * 1024)) ]; then
  echo "setup: warning: only $((free_kb / 1024)) MB free on $(df -P . | awk 'NR==2 {print $6}'); a fresh set-up and test run needs about 12 GB" >&2
fi
if [ ! -x .venv/bin/python ]; then
  python3 -m venv .venv
fi
py=.venv/bin/python
# torch from PyPI; the other packages as pinned loosely in train/pyproject.toml.
$py -m pip install -q --disable-pip-version-check maturin pytest pymavlink mavsdk
# compat mode puts train/ on sys.path through a .pth file, so `python -m train` works from the
# repository root too (the default editable finder loses to the train/ folder there).
$py -m pip install -q --disable-pip-version-check -e train --config-settings editable_mode=compat
VIRTUAL_ENV="$root/.venv" PATH="$root/.venv/bin:$PATH" \
  .venv/bin/maturin develop -q --release -m sim-harness/py/Cargo.toml
cargo build -q --release --workspace --bins
echo "setup: ok (.venv, quadsim, target/release binaries)"
