#!/usr/bin/env bash
# The GPU figures in one short run, for a lent device machine (benchmarks/README.md 'GPU'):
# jaxbed's step in float64 and mixed precision at 34 952 and 139 808 particles (no LAMMPS
# there), B members batched against one by one, and a gradient's time and memory against its
# forward run. Results go to benchmarks/results/*_gpu.{json,csv} and, where $OUT is set (the
# device machine's folder that comes back), are copied there with the log.
#
# The device image has JAX with CUDA, h5py, scipy, tqdm and matplotlib, but not jax-md, and
# fetches nothing: unpack jax-md's wheel into .gpu_deps/ here first (git ignores it) and carry
# that folder:
#     pip download jax-md --no-deps -d /tmp/w && python -m zipfile -e /tmp/w/jax_md-*.whl .gpu_deps
# Usage: bash benchmarks/gpu_check.sh            (on the GPU; ≈ 10 min of device time at most)
#        bash benchmarks/gpu_check.sh --smoke    (this script's check on a CPU: tiny sizes)
set -euo pipefail
cd "$(dirname "$0")/.."
export PYTHONPATH="$PWD:$PWD/.gpu_deps${PYTHONPATH:+:$PYTHONPATH}"
if [ "${1:-}" = "--smoke" ]; then
    suffix=gpu_smoke; dem=(--quick); quick=(--quick)
else
    suffix=gpu; dem=(--n 34952 139808 --repeats 3); quick=()
fi
log="benchmarks/results/$suffix.log"
{
    nvidia-smi -L 2>/dev/null || echo "no nvidia-smi"
    python3 -c "import jax, jax_md; print('jax', jax.__version__, jax.devices())"
    python3 -m benchmarks.dem_throughput "${dem[@]}" --no-lammps --no-switches \
        --name "dem_throughput_$suffix"
    python3 -m benchmarks.ensemble_throughput "${quick[@]}" --name "ensemble_throughput_$suffix"
    python3 -m benchmarks.gradient_cost "${quick[@]}" --name "gradient_cost_$suffix"
} 2>&1 | tee "$log"
if [ -n "${OUT:-}" ]; then
    cp "$log" benchmarks/results/*_"$suffix".json benchmarks/results/*_"$suffix".csv "$OUT"/
fi
