#!/usr/bin/env bash
# A virtual environment with LeRobot beside this project's, for bench/lerobot_compare.py:
#     bash bench/lerobot_env.sh [DIR]   (default .venv-lerobot; then LEROBOT_PYTHON=DIR/bin/python)
# lerobot 0.4.4 (the newest for Python 3.11) pins torch<2.11, and its DiffusionPolicy needs a
# torchvision that has no wheel matching this project's torch 2.13.0+cpu; torch 2.14.1 with
# torchvision 0.29.1 works, with lerobot installed without its pins and its runtime needs by hand.
# The two sides thus run different torch builds (ours 2.13.0+cpu, LeRobot's 2.14.1 as pip resolves
# it: PyPI's Linux default, the CUDA build, which runs on the CPU too); the comparison prints both.
# TORCH_INDEX=https://download.pytorch.org/whl/cpu takes the CPU build where that index is reachable.
set -euo pipefail
VENV=${1:-.venv-lerobot}
PYTHON=${PYTHON:-python3.11}
"$PYTHON" -m venv "$VENV"
"$VENV/bin/pip" install -q torch==2.14.1 torchvision==0.29.1 ${TORCH_INDEX:+--index-url "$TORCH_INDEX"}
pins=$(mktemp)
trap 'rm -f "$pins"' EXIT
printf 'torch==2.14.1\ntorchvision==0.29.1\n' > "$pins"
"$VENV/bin/pip" install -q --no-deps lerobot==0.4.4
"$VENV/bin/pip" install -q -c "$pins" 'diffusers>=0.27.2,<0.36.0' 'huggingface-hub>=0.34.2,<0.36.0' \
  'einops>=0.8.0,<0.9.0' 'draccus==0.10.0' safetensors 'packaging>=24.2,<26.0' \
  'termcolor>=2.4.0,<4.0.0' 'datasets>=4.0.0,<5.0.0' 'deepdiff>=7.0.1,<9.0.0' \
  'jsonlines>=4.0.0,<5.0.0' 'setuptools>=71.0.0,<81.0.0' 'accelerate>=1.10.0,<2.0.0' \
  'imageio>=2.34.0,<3.0.0' 'pyserial>=3.5,<4.0' 'gymnasium>=1.1.1,<2.0.0' 'av>=15.0.0,<16.0.0'
"$VENV/bin/python" -c "from lerobot.policies.diffusion.modeling_diffusion import DiffusionPolicy"
echo "LeRobot ready: LEROBOT_PYTHON=$VENV/bin/python python bench/lerobot_compare.py"
