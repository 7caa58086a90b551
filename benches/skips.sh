#!/usr/bin/env bash
# The skips that keep the answer, on and off, in one run:
#   benches/skips.sh SIZE ANGLES ITERATIONS [OUT]
# Simulates two scenes on a 360-degree orbit (ANGLES angles of SIZE x SIZE,
# Poisson noise at PSNR 32.9 dB, seed 1): 3D Shepp-Logan, and the small head
# of benches/phantoms/small-head.txt (7% of the box). Reconstructs each on
# CC and BCC (NN, the default chord model) with the skips (the default) and
# with --no-skip-zero, and prints the device seconds per iteration, the
# speed-up, the lattice points at 0 after the last update, and whether the
# two volumes are identical.
# Needs: a release build of vkem.
set -euo pipefail
size=${1:?size}
angles=${2:?angles}
iterations=${3:?iterations}
out=${4:-vkem-skips-$size}
here="$(cd "$(dirname "$0")/.." && pwd)"
vkem="${CARGO_TARGET_DIR:-$here/target}/release/vkem"
[ -x "$vkem" ] || { echo "build vkem first: cargo build --release" >&2; exit 1; }
mkdir -p "$out"
echo "| scene | lattice | s/iter skips on | s/iter off | speed-up | points at 0 | identical |"
echo "|---|---|---|---|---|---|---|"
for scene in shepp-logan small-head; do
  phantom=$scene
  [ "$scene" = small-head ] && phantom="$here/benches/phantoms/small-head.txt"
  "$vkem" simulate -o "$out/$scene" --phantom "$phantom" --angles "$angles" \
    --detector "$size,$size" --psnr 32.9 --seed 1 >/dev/null
  for lattice in cc bcc; do
    for skip in on off; do
      flag=""
      [ "$skip" = off ] && flag="--no-skip-zero"
      "$vkem" reconstruct "$out/$scene" -o "$out/$scene-$lattice-$skip" --lattice "$lattice" \
        --iterations "$iterations" $flag >/dev/null
    done
    python3 - "$out/$scene-$lattice" "$scene" "$lattice" <<'PY'
import csv, sys
base, scene, lattice = sys.argv[1:]
def log(skip):
    rows = list(csv.DictReader(open(f"{base}-{skip}.log.csv")))
    return sum(float(r["seconds"]) for r in rows) / len(rows), rows[-1]["zero_points"]
(on, zeros), (off, _) = log("on"), log("off")
same = open(f"{base}-on.raw", "rb").read() == open(f"{base}-off.raw", "rb").read()
print(f"| {scene} | {lattice} | {on:.4f} | {off:.4f} | {off / on:.2f} | {zeros} | {'yes' if same else 'NO'} |")
PY
  done
done
