#!/usr/bin/env bash
# One-time (idempotent) set-up on Debian 12. Safe to run again.
#   scripts/setup.sh run   what `make run` needs: the Rust build's system packages (OpenCV,
#                          clang for its bindings, libudev for serial ports) — no Python
#   scripts/setup.sh       everything (`make test`, `make python`): also chromium (the report's
#                          browser tests) and the Python venv with the test and campaign extras
set -euo pipefail
cd "$(dirname "$0")/.."

PROFILE=${1:-all}
case "$PROFILE" in
    run | all) ;;
    *)
        echo "setup: unknown profile '$PROFILE' (expected: run, or nothing for everything)" >&2
        exit 2
        ;;
esac

APT_PACKAGES=(libopencv-dev libopencv-contrib-dev clang libclang-dev libudev-dev libzstd-dev pkg-config)
if [ "$PROFILE" = all ]; then
    APT_PACKAGES+=(python3-venv chromium)
fi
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

[ "$PROFILE" = run ] && exit 0

if [ ! -x .venv/bin/python ]; then
    echo "setup: creating the Python venv in .venv"
    python3 -m venv .venv
fi
if ! .venv/bin/python -c "import maturin, numpy, pytest, pytest_timeout, mcap, matplotlib, scipy, pymavlink, jsonschema, pandas, dask.distributed, ray, cv2" >/dev/null 2>&1; then
    echo "setup: installing Python packages: ${PY_PACKAGES[*]}"
    .venv/bin/python -m pip install -q --upgrade pip
    .venv/bin/python -m pip install -q "${PY_PACKAGES[@]}"
fi
