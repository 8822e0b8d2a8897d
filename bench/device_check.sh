#!/usr/bin/env bash
# The device check of the fleet issue: fleets of 5 and 10 runs of E2M2 and MOMA-TD3 trained
# for 2,000 learning steps each on the GPU (bf16), then the paper protocol extrapolated from
# them. Under 5 minutes on one H100; needs no network.
#
#   bash bench/device_check.sh                 # on a machine with CUDA and the packages
#   make device-wheels                          # here: the wheels a bare GPU machine lacks
#
# A bare GPU machine (Python 3.12 and torch, no MuJoCo) installs the wheels that
# `make device-wheels` put in .whl/ first. Prints update ms, env ms, steps/s per run and the
# extrapolated paper protocol; writes results/bench/device.csv (and $OUT/device.csv if set).
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
if compgen -G ".whl/*.whl" > /dev/null; then
    "$PY" -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade \
        --target /tmp/e2m2-site .whl/*.whl
    export PYTHONPATH=/tmp/e2m2-site:${PYTHONPATH:-}
fi
export PYTHONPATH=$PWD:${PYTHONPATH:-} PYTHONUNBUFFERED=1
"$PY" -c 'import torch, sys; sys.exit(0 if torch.cuda.is_available() else "no CUDA device: the device check needs one")'
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader || true
timeout 290 "$PY" -m e2m2.bench.device --device cuda --steps "${STEPS:-2000}"
if [ -n "${OUT:-}" ]; then cp results/bench/device.csv "$OUT/"; fi
