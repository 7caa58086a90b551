#!/usr/bin/env bash
# The skips that keep the answer, alone and together, in one run:
#   benches/skips.sh SIZE ANGLES ITERATIONS [OUT]
# Simulates two scenes on a 360-degree orbit (ANGLES angles of SIZE x SIZE,
# Poisson noise at PSNR 32.9 dB, seed 1): 3D Shepp-Logan, and the small head
# of benches/phantoms/small-head.txt (7% of the box). Reconstructs each on
# CC and BCC (NN, the default chord model) four ways: with every skip (the
# default), without the zero-point and empty-slice skips (--no-skip-zero),
# without the opposite-angle pairs (--no-opposite-pairs), and without both;
# prints the device seconds per iteration, each skip's speed-up alone and
# both together, the lattice points at 0 after the last update, whether the
# zero skips left the volumes byte for byte the same, and the relative L2
# difference the pairs made (f32 summation order).
# Needs: a release build of vkem and python3 with numpy.
set -euo pipefail
size=${1:?size}
angles=${2:?angles}
iterations=${3:?iterations}
out=${4:-vkem-skips-$size}
python=${PYTHON:-python3}
here="$(cd "$(dirname "$0")/.." && pwd)"
vkem="${CARGO_TARGET_DIR:-$here/target}/release/vkem"
[ -x "$vkem" ] || { echo "build vkem first: cargo build --release" >&2; exit 1; }
mkdir -p "$out"
echo "| scene | lattice | s/iter all skips | s/iter none | zero skips alone | pairs alone | together | points at 0 | zero skips: same bytes | pairs: relative L2 |"
echo "|---|---|---|---|---|---|---|---|---|---|"
for scene in shepp-logan small-head; do
  phantom=$scene
  [ "$scene" = small-head ] && phantom="$here/benches/phantoms/small-head.txt"
  "$vkem" simulate -o "$out/$scene" --phantom "$phantom" --angles "$angles" \
    --detector "$size,$size" --psnr 32.9 --seed 1 >/dev/null
  for lattice in cc bcc; do
    for config in all nozero nopairs none; do
      case $config in
        all) flags="" ;;
        nozero) flags="--no-skip-zero" ;;
        nopairs) flags="--no-opposite-pairs" ;;
        none) flags="--no-skip-zero --no-opposite-pairs" ;;
      esac
      "$vkem" reconstruct "$out/$scene" -o "$out/$scene-$lattice-$config" --lattice "$lattice" \
        --iterations "$iterations" $flags >/dev/null
    done
    "$python" - "$out/$scene-$lattice" "$scene" "$lattice" <<'PY'
import csv, sys
import numpy as np
base, scene, lattice = sys.argv[1:]
def run(config):
    rows = list(csv.DictReader(open(f"{base}-{config}.log.csv")))
    volume = np.fromfile(f"{base}-{config}.raw", dtype="<f4")
    return sum(float(r["seconds"]) for r in rows) / len(rows), rows[-1]["zero_points"], volume
(all_, zeros, v_all), (nozero, _, v_nozero), (nopairs, _, v_nopairs), (none, _, v_none) = (
    run(c) for c in ("all", "nozero", "nopairs", "none"))
exact = "yes" if np.array_equal(v_all, v_nozero) and np.array_equal(v_nopairs, v_none) else "NO"
pairs = np.linalg.norm(v_all.astype(np.float64) - v_nopairs) / np.linalg.norm(v_nopairs.astype(np.float64))
print(f"| {scene} | {lattice} | {all_:.4f} | {none:.4f} | {none / nopairs:.2f} | {none / nozero:.2f} | "
      f"{none / all_:.2f} | {zeros} | {exact} | {pairs:.1e} |")
PY
  done
done
