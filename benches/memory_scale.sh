#!/usr/bin/env bash
# Device memory against problem size: the memory plan's total and the peak
# a run holds, in one table.
#   benches/memory_scale.sh [OUT]         (default vkem-memory-scale)
# For each N in SIZES (default "64 128 256") it simulates N angles of
# N x N (Shepp-Logan, exact line integrals), prints `vkem reconstruct
# --plan` for CC (MLEM and OSEM with 8 subsets) and BCC at equal density,
# and, for N in RUN_SIZES (default "64 128"), runs one iteration of each
# and reads the sidecar's `vkem.device_memory` (planned bytes and the
# peak held, staging included). A plan that does not fit is reported as
# such (exit status 2 from --plan), not as a failure of the script.
set -euo pipefail
out=${1:-vkem-memory-scale}
sizes=${SIZES:-64 128 256}
run_sizes=${RUN_SIZES:-64 128}
here="$(cd "$(dirname "$0")/.." && pwd)"
vkem="${CARGO_TARGET_DIR:-$here/target}/release/vkem"
[ -x "$vkem" ] || { echo "build vkem first: cargo build --release" >&2; exit 1; }
mkdir -p "$out"
echo "| N | lattice | subsets | planned | fits | peak held in a run |"
echo "|---|---|---|---|---|---|"
for n in $sizes; do
  "$vkem" simulate -o "$out/proj-$n" --angles "$n" --detector "$n,$n" --overwrite >/dev/null
  for case in "cc 1" "cc 8" "bcc 1"; do
    set -- $case
    lattice=$1
    s=$2
    plan="$out/plan-$n-$lattice-$s.md"
    fits=yes
    "$vkem" reconstruct "$out/proj-$n" -o "$out/rec" --lattice "$lattice" --subsets "$s" \
      --plan >"$plan" 2>&1 || fits=no
    planned=$(sed -n 's/^Total: \([^(]*\) (.*/\1/p' "$plan")
    peak="(not run)"
    if [ "$fits" = yes ] && [[ " $run_sizes " == *" $n "* ]]; then
      "$vkem" reconstruct "$out/proj-$n" -o "$out/rec" --lattice "$lattice" --subsets "$s" \
        --iterations 1 --overwrite >"$out/run-$n-$lattice-$s.txt" 2>&1
      peak=$(python3 -c "import json,sys; m=json.load(open(sys.argv[1]))['vkem']['device_memory']; print(f\"{m['peak_bytes']/2**20:.3f} MiB (planned {m['planned_bytes']/2**20:.3f} MiB)\")" "$out/rec.json")
    fi
    echo "| $n | $lattice | $s | $planned | $fits | $peak |"
  done
done
