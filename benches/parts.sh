#!/usr/bin/env bash
# What spreading one problem over processes costs (vkem reconstruct
# --slab I/N, vkem stitch): the same problem as one process of P slabs and
# as P processes of one slab each, started together on this machine and
# meeting through a folder after every sub-iteration.
#   benches/parts.sh [N] [ANGLES] [OUT]   (defaults 128, 128, vkem-parts)
# PARTS (default "2 4"), LATTICES (default "cc bcc"), ITERATIONS (default 2),
# SUBSETS (default 1). Each row: seconds per iteration of the one process
# (sidecar's iteration wall time over the iterations) and of the slowest
# part (its wait for the others included), their ratio, and whether the
# stitched volume is the one process's to the bit (cmp). On one machine the
# parts share its cores (on lavapipe, the device), so the ratio is the
# exchange's cost plus the contention, not a speed-up.
set -euo pipefail
n=${1:-128}
angles=${2:-128}
out=${3:-vkem-parts}
counts=${PARTS:-2 4}
lattices=${LATTICES:-cc bcc}
iterations=${ITERATIONS:-2}
subsets=${SUBSETS:-1}
. "$(dirname "$0")/scan.sh"
per_iteration() {
  python3 - "$iterations" "$@" <<'PY'
import json, sys
n = int(sys.argv[1])
print(f"{max(json.load(open(p))['vkem']['wall_seconds']['iterations'] for p in sys.argv[2:]) / n:.3f}")
PY
}
echo "N = $n, $angles angles of $n x $n, $iterations iterations, $subsets subset(s)"
echo
echo "| lattice | parts | one process, s / iteration | slowest part, s / iteration | parts against one | same volume |"
echo "|---|---|---|---|---|---|"
for lattice in $lattices; do
  for p in $counts; do
    words=(--lattice "$lattice" --iterations "$iterations" --subsets "$subsets" --overwrite)
    one="$out/one-$lattice-$p"
    "$vkem" reconstruct "$out/proj" -o "$one" --slabs "$p" "${words[@]}" >"$one.txt" 2>&1
    rec="$out/rec-$lattice-$p"
    rm -rf "$rec.exchange"
    pids=()
    for ((i = 0; i < p; i++)); do
      "$vkem" reconstruct "$out/proj" -o "$rec" --slab "$i/$p" "${words[@]}" \
        >"$rec.part-$i.txt" 2>&1 &
      pids+=($!)
    done
    for pid in "${pids[@]}"; do wait "$pid"; done
    parts=()
    for ((i = 0; i < p; i++)); do parts+=("$rec.part-$i-of-$p.json"); done
    a=$(per_iteration "$one.json")
    b=$(per_iteration "${parts[@]}")
    "$vkem" stitch "$rec" --overwrite >/dev/null
    same=yes
    cmp -s "$rec.raw" "$one.raw" || same=no
    ratio=$(python3 -c "print(f'{$b / $a:.2f}')")
    echo "| $lattice | $p | $a | $b | $ratio | $same |"
  done
done
