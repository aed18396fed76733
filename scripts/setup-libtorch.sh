#!/usr/bin/env bash
# Installs the libtorch that tch 0.26 needs (torch 2.13.0 exactly) into .libtorch/ in the repository, from PyPI.
# Idempotent.
#
#   bash scripts/setup-libtorch.sh          CPU only: libtorch plus the two CUDA libraries libtorch_cpu.so needs
#                                           to start (about 500 MB)
#   bash scripts/setup-libtorch.sh --cuda   also the CUDA libraries libtorch_cuda.so needs (cuBLAS, cuDNN, ...;
#                                           about 3 GB more), for `imas2 plan --backend torch --device cuda`
#
# Versions are the ones torch 2.13.0's wheel requires, pinned, and installed with --no-deps.
set -euo pipefail
cd "$(dirname "$0")/.."
cuda=0
case "${1:-}" in
  "") ;;
  --cuda) cuda=1 ;;
  *) echo "usage: $0 [--cuda]" >&2; exit 2 ;;
esac
pip_install() { python3 -m pip install --quiet --no-deps --upgrade --target .libtorch "$@"; }
if [ -f .libtorch/torch/lib/libtorch_cpu.so ] && [ "$(cat .libtorch/.version 2>/dev/null)" = "2.13.0" ]; then
  echo "libtorch 2.13.0 already in .libtorch"
else
  rm -rf .libtorch
  pip_install torch==2.13.0 nvidia-cuda-runtime==13.0.96 nvidia-cuda-cupti==13.0.85
  echo 2.13.0 > .libtorch/.version
  echo "libtorch installed in .libtorch/torch"
fi
if [ "$cuda" = 1 ]; then
  if [ -f .libtorch/.cuda ]; then
    echo "CUDA libraries already in .libtorch"
  else
    # pip's --target refuses to merge into the existing nvidia/ namespace folder without --upgrade;
    # the runtime and CUPTI wheels come again so the folder stays complete.
    pip_install nvidia-cuda-runtime==13.0.96 nvidia-cuda-cupti==13.0.85 \
      nvidia-cublas==13.1.1.3 nvidia-cuda-nvrtc==13.0.88 nvidia-cufft==12.0.0.61 nvidia-cufile==1.15.1.6 \
      nvidia-curand==10.4.0.35 nvidia-cusolver==12.0.4.66 nvidia-cusparse==12.6.3.3 nvidia-nvtx==13.0.85 \
      nvidia-nvjitlink==13.5.79 nvidia-cudnn-cu13==9.20.0.48 nvidia-cusparselt-cu13==0.8.1 \
      nvidia-nccl-cu13==2.29.7 nvidia-nvshmem-cu13==3.4.5
    touch .libtorch/.cuda
    echo "CUDA libraries installed in .libtorch/nvidia"
  fi
fi
