#!/usr/bin/env bash
# Set up a fresh Debian/Ubuntu machine: headless GL packages, a virtual environment in .venv with the
# CPU build of torch, and this project with its extras (EXTRAS, default "torch,metaworld,robosuite,adroit,maniskill,rl,tensorboard,wandb,ray,stats,dev").
# Safe to re-run: it installs only what is missing.
set -euo pipefail
cd "$(dirname "$0")/.."

EXTRAS="${EXTRAS:-torch,metaworld,robosuite,adroit,maniskill,rl,tensorboard,wandb,ray,stats,dev}"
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

# ManiSkill (SAPIEN) renders through Vulkan; on a CPU that is Mesa's lavapipe, and SAPIEN needs a newer
# one than Debian bookworm's Mesa 22.3 (it lacks VK_KHR_external_semaphore_fd): bookworm-backports has
# Mesa 25. The backports source reuses the mirror of the machine's own Debian source.
if [[ ",${EXTRAS}," == *",maniskill,"* || ",${EXTRAS}," == *",all,"* ]]; then
  sudo=""; [ "$(id -u)" -eq 0 ] || sudo="sudo"
  codename="$(. /etc/os-release && echo "${VERSION_CODENAME:-}")"
  vulkan_release=()
  if [ "$codename" = "bookworm" ]; then
    backports=/etc/apt/sources.list.d/h3dp-bench-backports.sources
    if [ ! -f "$backports" ]; then
      mirror="$(grep -rhoE 'https?://[^ ]+/debian/?$' /etc/apt/sources.list.d/*.sources /etc/apt/sources.list 2>/dev/null \
                | head -1 || true)"
      mirror="${mirror:-http://deb.debian.org/debian}"
      printf 'Types: deb\nURIs: %s\nSuites: bookworm-backports\nComponents: main\nSigned-By: %s\n' \
        "$mirror" /usr/share/keyrings/debian-archive-keyring.gpg | $sudo tee "$backports" >/dev/null
      $sudo apt-get update -qq
    fi
    vulkan_release=(-t bookworm-backports)
  fi
  mesa_major="$(dpkg-query -W -f='${Version}' mesa-vulkan-drivers 2>/dev/null | cut -d. -f1 || true)"
  if ! dpkg -s libvulkan1 >/dev/null 2>&1 || [ "${mesa_major:-0}" -lt 24 ]; then
    echo "installing Vulkan (libvulkan1, mesa-vulkan-drivers ${vulkan_release[*]:-})"
    $sudo apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq --no-install-recommends "${vulkan_release[@]}" \
      libvulkan1 mesa-vulkan-drivers >/dev/null
  fi
fi

[ -x .venv/bin/python ] || python3 -m venv .venv
.venv/bin/python -m pip install -q --upgrade pip
# torch first and pinned: 2.13.0 is the CPU build; anything that pulls plain `torch` may fetch CUDA.
.venv/bin/python -m pip install -q "torch==2.13.0"
.venv/bin/python -m pip install -q -e ".[${EXTRAS}]"
echo "set up: $(.venv/bin/harness --help >/dev/null && echo 'harness ok') in $(pwd)/.venv"
