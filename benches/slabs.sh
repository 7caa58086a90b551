#!/usr/bin/env bash
# Time per iteration against the number of slabs for one problem: what the
# halos and the streaming cost (src/engine/slabs.rs).
#   benches/slabs.sh [N] [ANGLES] [OUT]   (defaults 128, 128, vkem-slabs)
# It simulates ANGLES angles of N x N (Shepp-Logan, exact line integrals,
# Poisson noise at 32.9 dB), then reconstructs it for each lattice in
# LATTICES (default "cc bcc") and each count in SLABS (default "1 2 4 8"):
# ITERATIONS (default 2) iterations of MLEM, SUBSETS (default 1) subsets.
# Each row gives the seconds per iteration (the sidecar's iteration wall
# time over the iterations), that against one slab's (measured in the same
# run of the script), the device memory planned and held, the window's
# slices, and whether the volume is the one-slab volume to the bit (cmp).
# With DEVICES (a --devices list, say "0,1"), every count of at least that
# many slabs runs again spread over those devices (one more row each).
set -euo pipefail
n=${1:-128}
angles=${2:-128}
out=${3:-vkem-slabs}
lattices=${LATTICES:-cc bcc}
counts=${SLABS:-1 2 4 8}
iterations=${ITERATIONS:-2}
subsets=${SUBSETS:-1}
. "$(dirname "$0")/scan.sh"
echo "N = $n, $angles angles of $n x $n, $iterations iterations, $subsets subset(s)"
echo
devices=${DEVICES:-}
spread=$(python3 -c "print(len('$devices'.split(',')) if '$devices' else 0)")
echo "| lattice | slabs | devices | window slices | s / iteration | against 1 slab | planned | peak held | same volume |"
echo "|---|---|---|---|---|---|---|---|---|"
for lattice in $lattices; do
  base=""
  for s in $counts; do
   for on in one spread; do
    words=()
    rec="$out/rec-$lattice-$s"
    if [ "$on" = spread ]; then
      { [ "$spread" -gt 0 ] && [ "$s" -ge "$spread" ]; } || continue
      words=(--devices "$devices")
      rec="$out/rec-$lattice-$s-spread"
    fi
    "$vkem" reconstruct "$out/proj" -o "$rec" --lattice "$lattice" --slabs "$s" \
      --iterations "$iterations" --subsets "$subsets" --overwrite "${words[@]}" >"$rec.txt" 2>&1
    read -r seconds planned peak window < <(python3 - "$rec.json" "$iterations" <<'EOF'
import json, sys
v = json.load(open(sys.argv[1]))["vkem"]
w = v["wall_seconds"]["iterations"] / int(sys.argv[2])
m = v["device_memory"]
slabs = v["slabs"]
window = slabs["window_slices"] if slabs else "all"
print(f"{w:.3f} {m['planned_bytes'] / 2**20:.2f} {m['peak_bytes'] / 2**20:.2f} {window}")
EOF
)
    [ -n "$base" ] || base=$seconds
    same=yes
    cmp -s "$rec.raw" "$out/rec-$lattice-1.raw" || same=no
    ratio=$(python3 -c "print(f'{$seconds / $base:.2f}')")
    shown=1
    [ "$on" = one ] || shown="$devices"
    echo "| $lattice | $s | $shown | $window | $seconds | $ratio | $planned MiB | $peak MiB | $same |"
   done
  done
done
