#!/usr/bin/env bash
# Download the wheels the GPU machine lacks for `ns-train plenoci-splat` / `ns-train splatfacto` into .whl/.
#
# The GPU machine (device tool) has Python 3.12, torch 2.11 cu130, numpy, scipy, opencv-python-headless,
# transformers, timm, matplotlib, scikit-image, rich, tqdm, pytest, jaxtyping, torchvision, tensorboard, imageio,
# h5py, requests, psutil, packaging, ... but not nerfstudio, gsplat, tyro, viser and the packages below, and it
# has no network. The list was found by reading nerfstudio 1.1.5's imports and by iterating `ns-train --help` in
# an environment that only holds the GPU machine's packages (see docs/splat.md, "GPU machine").
#
# Usage: tools/prepare_device_wheels.sh [DEST=.whl] [PYVER=3.12]
# Carry DEST with the device call; tools/device_train_bench.sh installs them with pip --no-index --target.
set -euo pipefail
cd "$(dirname "$0")/.."
DEST=${1:-.whl}
PYVER=${2:-3.12}
mkdir -p "$DEST"
PY=${PYTHON:-python3}
PLAT=(--platform manylinux_2_39_x86_64 --platform manylinux_2_35_x86_64 --platform manylinux_2_34_x86_64
      --platform manylinux_2_31_x86_64 --platform manylinux_2_28_x86_64 --platform manylinux_2_27_x86_64 --platform manylinux_2_24_x86_64
      --platform manylinux_2_17_x86_64 --platform manylinux2014_x86_64 --platform manylinux1_x86_64)

# Pure-python or JIT packages (gsplat and nerfacc compile their CUDA code on first use).
PKGS=(
  gsplat==1.5.3          # 3DGUT (with_ut / with_eval3d); goes over nerfstudio's gsplat==1.4.0 pin (--no-deps)
  nerfstudio==1.1.5
  nerfacc==0.5.2         # imported by nerfstudio's method configs (instant-ngp); JIT, never built by us
  tyro==1.0.17 docstring-parser==0.18.0 typeguard==4.7.0
  viser==0.2.7 splines==0.3.0   # unpinned, pip takes viser 1.x, which nerfstudio 1.1.5 does not support
  nodeenv==1.12.0 trimesh==5.2.5 yourdfpy==0.0.60 plyfile==1.1.3
  appdirs==1.4.4 pyquaternion==0.9.9
  pathos==0.3.5 dill==0.4.1 multiprocess==0.70.19 pox==0.3.7 ppft==1.7.8
  pytorch-msssim==1.0.0 tensorly==0.10.0
  msgpack-numpy==0.4.8 mediapy==1.2.7
)
# Binary packages (manylinux x86_64 for PYVER).
BIN=(
  rawpy==0.28.0 fpsample==0.3.3 msgspec==0.23.0 websockets==17.4
)
"$PY" -m pip download -q --no-deps --only-binary=:all: --python-version "$PYVER" --implementation cp \
    "${PLAT[@]}" -d "$DEST" "${PKGS[@]}" "${BIN[@]}"
du -sh "$DEST"
ls "$DEST"
