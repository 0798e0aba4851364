#!/usr/bin/env bash
# One-time (idempotent) set-up on Debian 12: system packages, the Python venv, and a release
# build. Called by `make run` and `make test`; safe to run again.
set -euo pipefail
cd "$(dirname "$0")/.."

APT_PACKAGES=(libopencv-dev libopencv-contrib-dev clang libclang-dev libudev-dev pkg-config python3-venv chromium)
PY_PACKAGES=(maturin numpy pytest pytest-timeout mcap matplotlib scipy pymavlink jsonschema pandas "dask[distributed]" ray opencv-python-headless)

missing=()
for p in "${APT_PACKAGES[@]}"; do
    dpkg -s "$p" >/dev/null 2>&1 || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
    if [ "$(id -u)" -eq 0 ]; then
        echo "setup: installing system packages: ${missing[*]}"
        apt-get update -qq
        DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${missing[@]}" >/dev/null
    else
        echo "setup: missing system packages. Run as root:" >&2
        echo "  sudo apt-get update && sudo apt-get install -y ${missing[*]}" >&2
        exit 1
    fi
fi

if ! command -v cargo >/dev/null 2>&1; then
    echo "setup: cargo not found. Install Rust (https://rustup.rs) and re-run." >&2
    exit 1
fi

if [ ! -x .venv/bin/python ]; then
    echo "setup: creating the Python venv in .venv"
    python3 -m venv .venv
fi
if ! .venv/bin/python -c "import maturin, numpy, pytest, pytest_timeout, mcap, matplotlib, scipy, pymavlink, jsonschema, pandas, dask.distributed, ray, cv2" >/dev/null 2>&1; then
    echo "setup: installing Python packages: ${PY_PACKAGES[*]}"
    .venv/bin/python -m pip install -q --upgrade pip
    .venv/bin/python -m pip install -q "${PY_PACKAGES[@]}"
fi
