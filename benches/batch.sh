#!/usr/bin/env bash
# Batch throughput against a shell loop, in one run:
#   benches/batch.sh SCANS SIZE ANGLES ITERATIONS [OUT] [-- RECONSTRUCT_OPTIONS]
# Simulates SCANS scans of 3D Shepp-Logan (ANGLES angles of SIZE x SIZE,
# PSNR 32.9 dB, seeds 1..SCANS), then reconstructs them four ways and
# prints the wall seconds and scans per hour of each:
#   loop:       `vkem reconstruct` once per scan (a new process, device,
#               engine and sensitivity each time);
#   batch cold: `vkem batch --inputs ...` with an empty cache folder;
#   batch warm: the same again with --redo, the cache now holding the
#               sensitivities and the pipeline cache;
#   one scan:   a single `vkem batch` of one scan cold and warm, for the
#               set-up time per scan a warm cache saves.
# and checks that every batch volume equals the loop's byte for byte.
set -euo pipefail
scans=${1:?scans}
size=${2:?size}
angles=${3:?angles}
iterations=${4:?iterations}
out=${5:-vkem-batch-$size}
shift $(( $# >= 5 ? 5 : $# ))
[ "${1:-}" = "--" ] && shift
options=("$@")
here="$(cd "$(dirname "$0")/.." && pwd)"
vkem="${CARGO_TARGET_DIR:-$here/target}/release/vkem"
[ -x "$vkem" ] || { echo "build vkem first: cargo build --release" >&2; exit 1; }
rm -rf "$out"
mkdir -p "$out/in"
inputs=()
for i in $(seq 1 "$scans"); do
  "$vkem" simulate -o "$out/in/scan$i" --angles "$angles" --detector "$size,$size" \
    --psnr 32.9 --seed "$i" >/dev/null
  inputs+=("$out/in/scan$i.json")
done
now() { date +%s.%N; }
t0=$(now)
for i in $(seq 1 "$scans"); do
  "$vkem" reconstruct "$out/in/scan$i" -o "$out/loop/scan$i" --iterations "$iterations" \
    "${options[@]}" >/dev/null
done
t1=$(now)
# batch CACHE OUT [BATCH_OPTIONS]: a batch into $out/OUT with $out/CACHE.
batch() {
  local cache=$1 dest=$2
  shift 2
  "$vkem" batch --cache-dir "$out/$cache" --out-dir "$out/$dest" "$@" -- \
    --iterations "$iterations" "${options[@]}" >/dev/null
}
batch cache cold --inputs "${inputs[@]}"
t2=$(now)
batch cache warm --redo --inputs "${inputs[@]}"
t3=$(now)
batch cache1 one-cold --inputs "${inputs[0]}"
t4=$(now)
batch cache1 one-warm --redo --inputs "${inputs[0]}"
t5=$(now)
same=yes
for i in $(seq 1 "$scans"); do
  for d in cold warm; do
    cmp -s "$out/loop/scan$i.raw" "$out/$d/scan$i.raw" || same=NO
  done
done
awk -v n="$scans" -v a="$t0" -v b="$t1" -v c="$t2" -v d="$t3" -v e="$t4" -v f="$t5" \
  -v same="$same" 'BEGIN {
  loop = b - a; cold = c - b; warm = d - c;
  printf "| run | wall s | scans per hour | vs loop |\n|---|---|---|---|\n";
  printf "| loop of vkem reconstruct | %.2f | %.0f | 1 |\n", loop, 3600 * n / loop;
  printf "| vkem batch, cold cache | %.2f | %.0f | %.2f |\n", cold, 3600 * n / cold, loop / cold;
  printf "| vkem batch, warm cache | %.2f | %.0f | %.2f |\n", warm, 3600 * n / warm, loop / warm;
  printf "\none-scan batch: cold %.3f s, warm %.3f s (the warm cache saves %.3f s per process)\n", e - d, f - e, (e - d) - (f - e);
  printf "batch volumes byte for byte the loop'\''s: %s\n", same;
}'
