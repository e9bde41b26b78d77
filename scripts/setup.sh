#!/usr/bin/env bash
# Set up a fresh Debian/Ubuntu machine: headless GL packages, a virtual environment in .venv with the
# CPU build of torch, and this project with its extras (EXTRAS, default "torch,metaworld,robosuite,adroit,rl,tensorboard,wandb,ray,stats,dev").
# Safe to re-run: it installs only what is missing.
set -euo pipefail
cd "$(dirname "$0")/.."

EXTRAS="${EXTRAS:-torch,metaworld,robosuite,adroit,rl,tensorboard,wandb,ray,stats,dev}"
# GL for headless MuJoCo; LaTeX and poppler so `harness report` tables are compiled and looked at in tests.
APT_PACKAGES=(libegl1 libegl-mesa0 libgl1-mesa-dri libosmesa6 libgles2 texlive-latex-base texlive-latex-recommended
              poppler-utils)

missing=()
for pkg in "${APT_PACKAGES[@]}"; do
  dpkg -s "$pkg" >/dev/null 2>&1 || missing+=("$pkg")
done
if ((${#missing[@]})); then
  sudo=""; [ "$(id -u)" -eq 0 ] || sudo="sudo"
  echo "installing ${missing[*]}"
  $sudo apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
fi

[ -x .venv/bin/python ] || python3 -m venv .venv
.venv/bin/python -m pip install -q --upgrade pip
# torch first and pinned: 2.13.0 is the CPU build; anything that pulls plain `torch` may fetch CUDA.
.venv/bin/python -m pip install -q "torch==2.13.0"
.venv/bin/python -m pip install -q -e ".[${EXTRAS}]"
echo "set up: $(.venv/bin/harness --help >/dev/null && echo 'harness ok') in $(pwd)/.venv"
