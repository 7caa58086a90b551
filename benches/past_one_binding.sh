#!/usr/bin/env bash
# A problem past the device's limits, reconstructed in slabs: the whole
# problem's plan (refused), the split's plan, and a run with its time and
# the device memory it held.
#   benches/past_one_binding.sh [N] [ANGLES] [OUT]   (defaults 1024, 16, vkem-big)
# It simulates ANGLES angles of N x N (Shepp-Logan, 32.9 dB) and runs
# ITERATIONS (default 2) MLEM iterations on CC N^3 with `--slabs auto`.
# At N = 1024 the host needs about 16 GB and lavapipe about 35 minutes on
# two cores.
set -euo pipefail
n=${1:-1024}
angles=${2:-16}
out=${3:-vkem-big}
iterations=${ITERATIONS:-2}
. "$(dirname "$0")/scan.sh"
echo "## Whole (--slabs 1 --plan)"
"$vkem" reconstruct "$out/proj" -o "$out/rec" --lattice cc --slabs 1 --plan 2>&1 | grep "^Fits" || true
echo "## Split (--plan)"
"$vkem" reconstruct "$out/proj" -o "$out/rec" --lattice cc --plan 2>&1 | grep "^Fits" || true
echo "## Run"
"$vkem" reconstruct "$out/proj" -o "$out/rec" --lattice cc --iterations "$iterations" \
  --overwrite 2>&1 | grep -E "slabs|iterations in|wall time|device memory"
cut -d, -f1,4,5 "$out/rec.log.csv"
