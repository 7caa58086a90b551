#!/usr/bin/env bash
# The skips that keep the answer, alone and together, in one run:
#   benches/skips.sh SIZE ANGLES ITERATIONS [OUT]
# Simulates two scenes on a 360-degree orbit (ANGLES angles of SIZE x SIZE,
# Poisson noise at PSNR 32.9 dB, seed 1): 3D Shepp-Logan, and the small head
# of benches/phantoms/small-head.txt (7% of the box). Reconstructs each on
# CC and BCC (NN, the default chord model) six ways: with every skip (the
# default), with none, and with each one alone: the zero-point gathers
# (--no-skip-zero off), the ray clip to the slice occupancy (--no-ray-clip
# off), the zero-ray skip (--no-skip-zero-rays off) and the opposite-angle
# pairs (--no-opposite-pairs off). Prints the device seconds per
# iteration, each skip's speed-up alone (seconds with none / seconds with
# it alone) and all together, the lattice points at 0 and the rays skipped
# for measuring 0 in the last iteration, whether the exact skips left the
# volume byte for byte the same, and the relative L2 difference the pairs
# made (f32 summation order).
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
echo "| scene | lattice | s/iter all | s/iter none | zero points alone | ray clip alone | zero rays alone | pairs alone | together | points at 0 | rays skipped | exact skips: same bytes | pairs: relative L2 |"
echo "|---|---|---|---|---|---|---|---|---|---|---|---|---|"
every="--no-skip-zero --no-ray-clip --no-skip-zero-rays --no-opposite-pairs"
for scene in shepp-logan small-head; do
  phantom=$scene
  [ "$scene" = small-head ] && phantom="$here/benches/phantoms/small-head.txt"
  "$vkem" simulate -o "$out/$scene" --phantom "$phantom" --angles "$angles" \
    --detector "$size,$size" --psnr 32.9 --seed 1 >/dev/null
  for lattice in cc bcc; do
    for config in all none zero clip rays pairs; do
      case $config in
        all) flags="" ;;
        none) flags="$every" ;;
        zero) flags="${every/--no-skip-zero /}" ;;
        clip) flags="${every/--no-ray-clip /}" ;;
        rays) flags="${every/--no-skip-zero-rays /}" ;;
        pairs) flags="${every/ --no-opposite-pairs/}" ;;
      esac
      # shellcheck disable=SC2086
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
    return sum(float(r["seconds"]) for r in rows) / len(rows), rows[-1], volume
runs = {c: run(c) for c in ("all", "none", "zero", "clip", "rays", "pairs")}
none = runs["none"][0]
exact = "yes" if all(np.array_equal(runs[c][2], runs["none"][2]) for c in ("zero", "clip", "rays")) else "NO"
v_none = runs["none"][2].astype(np.float64)
pairs = np.linalg.norm(runs["pairs"][2] - v_none) / np.linalg.norm(v_none)
alone = " | ".join(f"{none / runs[c][0]:.2f}" for c in ("zero", "clip", "rays", "pairs"))
last = runs["all"][1]
print(f"| {scene} | {lattice} | {runs['all'][0]:.4f} | {none:.4f} | {alone} | {none / runs['all'][0]:.2f} | "
      f"{last['zero_points']} | {last['skipped_rays']} | {exact} | {pairs:.1e} |")
PY
  done
done
