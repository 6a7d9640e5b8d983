#!/usr/bin/env bash
# Installs what `make lerobot-check` needs, outside the clone and once per machine:
#   - Debian's FFmpeg 5 libraries torchcodec's decoder links (libavdevice59, libavfilter8);
#   - PyTorch 2.13 from PyPI into TORCH_PY (shared with `make bench-policy`);
#   - lerobot 0.4.4 (the newest release for Python 3.11) into LEROBOT_PY, beside the
#     torchvision and torchcodec builds for PyTorch 2.13 and the data libraries it imports.
#     lerobot pins torch < 2.11; its dataset reader runs on 2.13, so it is installed without
#     its pins and its imports installed one by one (no second PyTorch).
# Usage: scripts/lerobot_setup.sh TORCH_PY LEROBOT_PY
set -euo pipefail
torch_py=$1
lerobot_py=$2
log() { printf 'lerobot-setup: %s\n' "$*" >&2; }

# shellcheck source=scripts/apt.sh
source "$(dirname "$0")/apt.sh"
apt_ensure lerobot-setup libavdevice59 libavfilter8
if [ ! -f "$torch_py/.ready" ]; then
    log "installing PyTorch 2.13 into $torch_py (~4.7 GB)"
    python3 -m pip install --quiet --target "$torch_py" torch==2.13.0
    touch "$torch_py/.ready"
fi
if [ ! -f "$lerobot_py/.ready" ]; then
    log "installing lerobot 0.4.4 into $lerobot_py"
    python3 -m pip install --quiet --target "$lerobot_py" --no-deps \
        lerobot==0.4.4 torchvision==0.28.0 torchcodec==0.17.0 accelerate==1.10.1
    python3 -m pip install --quiet --target "$lerobot_py" \
        'datasets>=4,<5' 'huggingface-hub<0.36' 'av>=15,<16' pillow psutil pyyaml safetensors \
        jsonlines polars==2.2.0 deltalake==1.7.0
    touch "$lerobot_py/.ready"
fi
