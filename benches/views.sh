#!/usr/bin/env bash
# What a per-view geometry costs, in one run:
#   benches/views.sh SIZE ANGLES ITERATIONS [OUT]
# Simulates Shepp-Logan on SIZE x SIZE pixels at ANGLES angles, and writes
# two sets of per-view vectors (ASTRA's parallel3d_vec rows) for it: the
# same circular orbit with one view moved by 1e-4 pixel ("nearly"), which
# runs on the views' frames, and a rotation axis tilted by 0.1 rad with
# per-view shifts of up to 1.5 pixels ("tilted"). Reconstructs each with
# the sampled model (step half the pitch) for nearest neighbour and
# trilinear on CC: the circular orbit with its per-ray forward pass and
# per-point gather (the forms the views use), and the two sets of views.
# Prints the device seconds per iteration of the forward pass and the
# gather, and each one's ratio to the circular orbit's.
# Needs: a release build of vkem and python3.
set -euo pipefail
size=${1:?size}
angles=${2:?angles}
iterations=${3:?iterations}
out=${4:-vkem-views-$size}
here="$(cd "$(dirname "$0")/.." && pwd)"
vkem="${CARGO_TARGET_DIR:-$here/target}/release/vkem"
[ -x "$vkem" ] || { echo "build vkem first: cargo build --release" >&2; exit 1; }
mkdir -p "$out"
"$vkem" simulate -o "$out/scan" --angles "$angles" --detector "$size,$size" --overwrite >/dev/null
python3 - "$out" "$angles" "$size" <<'PY'
import math, sys
out, m, n = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
du = 2.0 / n
def row(k, tilt, shift):
    t = 2 * math.pi * k / m
    s, c = math.sin(t), math.cos(t)
    ray = [-s * math.cos(tilt), c * math.cos(tilt), math.sin(tilt)]
    u = [du * c, du * s, 0.0]
    v = [du * s * math.sin(tilt), -du * c * math.sin(tilt), du * math.cos(tilt)]
    centre = [shift * u[0], shift * u[1], 0.0]
    return " ".join(f"{x:.17g}" for x in ray + centre + u + v)
with open(f"{out}/nearly.txt", "w") as f:
    f.write("\n".join(row(k, 0.0, 1e-4 if k == 1 else 0.0) for k in range(m)) + "\n")
with open(f"{out}/tilted.txt", "w") as f:
    f.write("\n".join(row(k, 0.1, 1.5 * math.sin(6 * math.pi * k / m)) for k in range(m)) + "\n")
PY
phase() { sed -n "s/.*device time by phase: forward \([0-9.]*\) s, correction [0-9.]* s, gather \([0-9.]*\) s.*/\1 \2/p"; }
echo "| kernel | geometry | forward s/iter | gather s/iter | forward / circular | gather / circular |"
echo "|---|---|---|---|---|---|"
for kernel in nn trilinear; do
  base=""
  for geometry in circular nearly tilted; do
    case $geometry in
      circular) flags="--per-ray-forward --per-point-gather" ;;
      *) flags="--geometry $out/$geometry.txt" ;;
    esac
    # shellcheck disable=SC2086
    read -r fwd gather < <("$vkem" reconstruct "$out/scan" -o "$out/$kernel-$geometry" --overwrite \
      --model sampled --forward "$kernel" --iterations "$iterations" $flags | phase)
    fwd=$(python3 -c "print(f'{$fwd / $iterations:.4f}')")
    gather=$(python3 -c "print(f'{$gather / $iterations:.4f}')")
    [ -z "$base" ] && base="$fwd $gather"
    set -- $base
    echo "| $kernel | $geometry | $fwd | $gather | $(python3 -c "print(f'{$fwd / $1:.2f}')") | $(python3 -c "print(f'{$gather / $2:.2f}')") |"
  done
done
