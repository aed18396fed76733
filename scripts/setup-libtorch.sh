#!/usr/bin/env bash
# Installs the libtorch that tch 0.26 needs (torch 2.13.0 exactly) into .libtorch/ in the repository,
# from PyPI, without CUDA libraries beyond the two libtorch_cpu.so needs to start. Idempotent.
set -euo pipefail
cd "$(dirname "$0")/.."
if [ -f .libtorch/torch/lib/libtorch_cpu.so ] && [ "$(cat .libtorch/.version 2>/dev/null)" = "2.13.0" ]; then
  echo "libtorch 2.13.0 already in .libtorch"
  exit 0
fi
rm -rf .libtorch
python3 -m pip install --quiet --no-deps --target .libtorch torch==2.13.0 nvidia-cuda-runtime==13.0.96 nvidia-cuda-cupti==13.0.85
echo 2.13.0 > .libtorch/.version
echo "libtorch installed in .libtorch/torch"
