#!/usr/bin/env bash
# Idempotent set-up for a fresh Debian machine (Python >= 3.10, no GPU): system libraries for
# headless MuJoCo rendering (Mesa EGL / OSMesa), network tests and the C compiler of the mapper's rasteriser, then a virtualenv in .venv
# with the project installed. Re-runs are cheap: each step is skipped when already done.
set -euo pipefail
cd "$(dirname "$0")/.."

APT_PACKAGES="libegl1 libgl1 libopengl0 libegl-mesa0 libgl1-mesa-dri libosmesa6 iproute2 openssl gcc libc6-dev"
need_apt=""
for p in $APT_PACKAGES; do
  dpkg -s "$p" >/dev/null 2>&1 || need_apt="$need_apt $p"
done
if [ -n "$need_apt" ]; then
  if [ "$(id -u)" = "0" ]; then SUDO=""; else SUDO="sudo"; fi
  echo "[bootstrap] installing Debian packages:$need_apt"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends $need_apt >/dev/null
fi

PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  echo "[bootstrap] creating .venv"
  "$PY" -m venv .venv
fi
stamp=".venv/.atlas-flow-installed"
want="$(sha256sum pyproject.toml | cut -d' ' -f1)"
if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ]; then
  echo "[bootstrap] installing Python packages into .venv (first run takes a few minutes)"
  .venv/bin/python -m pip install -q --upgrade pip
  # torch first, pinned (on our build machines 2.13.0 is a local CPU wheel): an open range
  # pulls a multi-GB CUDA build
  .venv/bin/python -m pip install -q "torch==2.13.0" || .venv/bin/python -m pip install -q "torch>=2.3,<2.14"
  .venv/bin/python -m pip install -q -e ".[test]"
  # The CLIP backends take open_clip's BPE tokenizer and vocabulary from the installed
  # open-clip-torch package. Its own dependencies would pull torchvision, which cannot load
  # beside the CPU torch wheel, so it goes in without them plus what the tokenizer imports;
  # the towers then come from our own ViT-B/16 (operators/encoder/backends/clip_model.py).
  .venv/bin/python -m pip install -q "ftfy>=6" "regex>=2023"
  .venv/bin/python -m pip install -q --no-deps "open-clip-torch>=2.24,<5"
  .venv/bin/python -m pip uninstall -y -q torchvision >/dev/null 2>&1 || true
  echo "$want" > "$stamp"
fi
.venv/bin/python -m operators.mapper.raster_native --build >/dev/null   # the mapper's C rasteriser (needs cc)
