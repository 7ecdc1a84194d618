#!/usr/bin/env bash
# The CUDA checks in one run: the device tests (tests/test_device.py, each against the CPU), then the
# preprocessing, sparse convolution and network benchmarks on the device; logs in $OUT (default
# results/device_check). On a machine with the venv: `. .venv/bin/activate; scripts/device_check.sh`.
# DEVICE (default cuda) names the device; ONLY="tests bench_model" runs only the steps named.
# For a GPU machine that has torch but no network, prepare two ignored paths beside it and carry them:
#   .whl/         the other dependencies as wheels for its Python: `pip download --no-deps
#                 --only-binary=:all: --python-version 3.12 --platform manylinux_2_28_x86_64 ...`
#                 of pydantic(-core, -settings), small_gicp, kiss-icp, trimesh, plyfile, pypcd4,
#                 rosbags and what they need (each wheel's METADATA lists it)
#   .device_data  a link to the real KITTI sample (../shared/data); carry .device_data/kitti_sweeps
set -u -o pipefail
cd "$(dirname "$0")/.."
OUT=${OUT:-results/device_check}
DEVICE=${DEVICE:-cuda}
ONLY=${ONLY:-}
mkdir -p "$OUT"
export PYTHONUNBUFFERED=1 PYTHONPATH=src
if compgen -G ".whl/*.whl" >/dev/null; then
    SITE=$(mktemp -d)
    python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade --target "$SITE" .whl/*.whl \
        || { echo "device_check: installing .whl/ failed"; exit 1; }
    export PYTHONPATH="$SITE:src"
fi
[ -d .device_data/kitti_sweeps ] && export SELFVOXELO_SHARED_DATA=.device_data
PYTHON=${PYTHON:-$(command -v python || command -v python3)}
status=0
step() {  # name, limit in seconds, command...: its output in $OUT/name.txt and here
    local name=$1 limit=$2; shift 2
    if [ -n "$ONLY" ] && [[ " $ONLY " != *" $name "* ]]; then return; fi
    echo "=== $name: $*"
    timeout "$limit" "$@" 2>&1 | tee "$OUT/$name.txt" || { echo "=== $name failed ($?)"; status=1; }
}
if [ "$DEVICE" != cpu ]; then
    step device 30 sh -c "nvidia-smi -L; $PYTHON -c 'import torch; print(torch.__version__, torch.cuda.get_device_name())'"
fi
step tests 240 "$PYTHON" -m pytest -q -p no:cacheprovider tests/test_device.py --device "$DEVICE"
step bench_preprocess 60 "$PYTHON" benchmarks/bench_preprocess.py --device "$DEVICE"
step bench_sparse_conv 90 "$PYTHON" benchmarks/bench_sparse_conv.py --device "$DEVICE"
step bench_model 150 "$PYTHON" benchmarks/bench_model.py --device "$DEVICE"
exit $status
