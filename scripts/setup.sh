#!/usr/bin/env bash
# One-time set-up for `make demo` and `make test`: the Vulkan driver SAPIEN needs and
# the virtual environment. Idempotent: the second run only checks and returns.
set -euo pipefail
cd "$(dirname "$0")/.."
VENV=${VENV:-.venv}
PYTHON=${PYTHON:-python3}

say() { printf 'edd-sim setup: %s\n' "$*" >&2; }

# ---- 1. A Vulkan device for SAPIEN's renderer ---------------------------------
# A GPU driver (NVIDIA ICD) or Mesa's software driver lavapipe >= 25 will do;
# Debian bookworm's own Mesa 22 fails ("failed to find a rendering device").
vulkan_ok() {
  ls /usr/share/vulkan/icd.d/nvidia_icd*.json /etc/vulkan/icd.d/nvidia_icd*.json >/dev/null 2>&1 && return 0
  local v
  v=$(dpkg-query -W -f='${Version}' mesa-vulkan-drivers 2>/dev/null || true)
  [ -n "$v" ] && [ "${v%%.*}" -ge 25 ] 2>/dev/null && dpkg-query -W libvulkan1 >/dev/null 2>&1
}

if ! vulkan_ok; then
  codename=$(. /etc/os-release 2>/dev/null && echo "${VERSION_CODENAME:-}")
  if [ "$(id -u)" != 0 ] || [ "$codename" != bookworm ] || [ ! -f /etc/apt/sources.list.d/debian.sources ]; then
    say "no usable Vulkan device and cannot install one here (needs root on Debian bookworm)."
    say "install a Vulkan driver yourself: an NVIDIA driver with its Vulkan ICD, or Mesa >= 25's"
    say "lavapipe, e.g. on Debian bookworm as root:"
    say "  (bookworm-backports in /etc/apt/sources.list.d) apt-get install -t bookworm-backports mesa-vulkan-drivers libvulkan1"
    exit 1
  fi
  say "installing Mesa's software Vulkan driver from bookworm-backports"
  src=/etc/apt/sources.list.d/edd-sim-bookworm-backports.sources
  # The machine's own Debian source with the suite changed (keeps its mirror and key).
  awk 'BEGIN{RS=""; ORS="\n\n"} /debian-security/ {next} {print}' /etc/apt/sources.list.d/debian.sources \
    | sed 's/^Suites:.*/Suites: bookworm-backports/' > "$src.tmp"
  mv "$src.tmp" "$src"
  apt-get update -qq
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq -t bookworm-backports mesa-vulkan-drivers libvulkan1 >/dev/null
  vulkan_ok || { say "Mesa from bookworm-backports did not give a usable Vulkan driver"; exit 1; }
fi

# ---- 2. The virtual environment --------------------------------------------------
stamp="$VENV/.edd-sim-setup"
want=$(cat pyproject.toml constraints.txt | sha256sum | cut -d' ' -f1)
if [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$want" ]; then
  exit 0
fi
[ -x "$VENV/bin/python" ] || "$PYTHON" -m venv "$VENV"
say "installing Python packages into $VENV (pinned by constraints.txt; the first time takes minutes)"
"$VENV/bin/python" -m pip install -q --upgrade pip
# torch/torchvision: pip takes the 2.14.1/0.29.1 wheels from the machine's local disk.
# setuptools says "Editable installation ... be careful with folders ..." for every editable
# install with a package-dir mapping (ours ships scenes/ and assets/); that note alone is hidden.
PYTHONWARNINGS="ignore:Editable installation" "$VENV/bin/python" -m pip install -q -c constraints.txt -e ".[dev,ray,docs,hf,webdataset]"
# One OpenCV: SAPIEN requires opencv-python, so the project uses it too. Older set-ups also
# installed opencv-python-headless, which ships the same cv2/ files: remove it and restore
# opencv-python's files it shared.
if "$VENV/bin/python" -m pip show -q opencv-python-headless >/dev/null 2>&1; then
  say "removing opencv-python-headless (opencv-python, which SAPIEN requires, provides cv2)"
  "$VENV/bin/python" -m pip uninstall -q -y opencv-python-headless
  "$VENV/bin/python" -m pip install -q -c constraints.txt --no-deps --force-reinstall opencv-python
fi
# opencv-python loads the system's libGL and GLib; a bare Debian image lacks them.
if ! cv2_error=$("$VENV/bin/python" -c "import cv2" 2>&1); then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    say "installing libgl1 and libglib2.0-0 for OpenCV (${cv2_error##*$'\n'})"
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libgl1 libglib2.0-0 >/dev/null
  else
    say "OpenCV cannot load: ${cv2_error##*$'\n'}"
    say "install the system's libGL and GLib (Debian/Ubuntu: apt-get install libgl1 libglib2.0-0)"
    exit 1
  fi
  "$VENV/bin/python" -c "import cv2" || { say "OpenCV still cannot load after installing libgl1 and libglib2.0-0"; exit 1; }
fi
# The offline person segmenter: mediapipe 0.10.21 declares numpy<2 but runs beside
# numpy 2, so it goes in without its declared dependencies, plus the two it needs.
"$VENV/bin/python" -m pip install -q --no-deps mediapipe==0.10.21 flatbuffers==25.12.19 protobuf==4.25.9
say "note: 'pip check' lists mediapipe's jax, jaxlib, opencv-contrib-python, sentencepiece, sounddevice"
say "  and numpy<2: skipped on purpose (selfie segmentation needs none of them and runs on numpy 2)"
# Continual-learning baselines: transformers for train --method vlm (and its tests' tiny models);
# Avalanche 0.6.0, the library the method tests compare with, goes in without its declared
# dependencies (they would replace protobuf 4.25.9 above and pull jax, wandb 0.31 and tensorboard
# 2.22), with only the packages its EWC, LwF and DER modules import.
"$VENV/bin/python" -m pip install -q -c constraints.txt transformers
"$VENV/bin/python" -m pip install -q -c constraints.txt --no-deps avalanche-lib dill gdown beautifulsoup4 pytorchcv \
  wandb platformdirs docker-pycreds six sentry-sdk GPUtil tensorboard qpsolvers
echo "$want" > "$stamp"
say "ready: $VENV"
