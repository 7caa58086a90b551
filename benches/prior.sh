#!/usr/bin/env bash
# What a prior costs per iteration, in one run:
#   benches/prior.sh SIZE ANGLES ITERATIONS SUBSETS [OUT]
# Simulates Shepp-Logan (ANGLES angles of SIZE x SIZE, PSNR 32.9 dB) and
# reconstructs it on CC and BCC (nearest neighbour, the default chord
# model) by OSEM with SUBSETS subsets, by OSL with the relative difference
# prior, and by BSREM with it. Prints the device seconds per full
# iteration and their ratio to OSEM's (the prior's pass runs once per
# sub-iteration, in the update's phase).
# Needs: a release build of vkem and python3.
set -euo pipefail
size=${1:?size}
angles=${2:?angles}
iterations=${3:?iterations}
subsets=${4:?subsets}
out=${5:-vkem-prior-$size}
here="$(cd "$(dirname "$0")/.." && pwd)"
vkem="${CARGO_TARGET_DIR:-$here/target}/release/vkem"
[ -x "$vkem" ] || { echo "build vkem first: cargo build --release" >&2; exit 1; }
mkdir -p "$out"
"$vkem" simulate -o "$out/scan" --angles "$angles" --detector "$size,$size" --psnr 32.9 --seed 1 \
  --overwrite >/dev/null
seconds() { sed -n "s/^$1 iterations in \([0-9.]*\) s on the device.*/\1/p"; }
echo "| lattice | algorithm | s/iteration | ratio to OSEM |"
echo "|---|---|---|---|"
for lattice in cc bcc; do
  base=""
  for config in osem osl bsrem; do
    case $config in
      osem) flags="" ;;
      osl) flags="--prior rdp --beta 0.02 --rdp-epsilon 0.01" ;;
      bsrem) flags="--prior rdp --beta 0.02 --rdp-epsilon 0.01 --algorithm bsrem" ;;
    esac
    # shellcheck disable=SC2086
    total=$("$vkem" reconstruct "$out/scan" -o "$out/$lattice-$config" --overwrite --lattice "$lattice" \
      --subsets "$subsets" --iterations "$iterations" $flags | seconds "$iterations")
    per=$(python3 -c "print(f'{$total / $iterations:.4f}')")
    [ -z "$base" ] && base=$per
    echo "| $lattice | $config | $per | $(python3 -c "print(f'{$per / $base:.3f}')") |"
  done
done
