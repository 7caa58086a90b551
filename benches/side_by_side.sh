#!/usr/bin/env bash
# vkem against ASTRA's CPU 2D projectors on identical data, in one run:
#   benches/side_by_side.sh SIZE ANGLES ITERATIONS [OUT]
# Simulates 3D Shepp-Logan (SIZE^3 CC, ANGLES angles of SIZE x SIZE, exact
# line integrals, Poisson noise at PSNR 32.9 dB, seed 1) with its truth,
# reconstructs it with vkem (CC and BCC at equal density, NN matched, each
# forward model in MODELS, default "sampled chord") and with
# benches/astra_mlem.py (2 processes), and prints seconds per iteration,
# RMSE and the per-phase split of vkem's device time.
# Needs: a release build of vkem, and python3 with astra-toolbox and numpy
# (PYTHON=/path/to/venv/bin/python to choose the interpreter).
set -euo pipefail
size=${1:?size}
angles=${2:?angles}
iterations=${3:?iterations}
out=${4:-vkem-side-by-side-$size}
python=${PYTHON:-python3}
models=${MODELS:-sampled chord}
here="$(cd "$(dirname "$0")/.." && pwd)"
vkem="${CARGO_TARGET_DIR:-$here/target}/release/vkem"
[ -x "$vkem" ] || { echo "build vkem first: cargo build --release" >&2; exit 1; }
mkdir -p "$out"
"$vkem" simulate -o "$out/proj" --angles "$angles" --detector "$size,$size" \
  --psnr 32.9 --seed 1 --truth "$out/truth-cc" >/dev/null
"$vkem" simulate -o "$out/unused" --angles 1 --detector "$size,$size" \
  --lattice bcc --truth "$out/truth-bcc" >/dev/null
for model in $models; do
  for lattice in cc bcc; do
    "$vkem" reconstruct "$out/proj" -o "$out/vkem-$lattice-$model" --lattice "$lattice" \
      --model "$model" --iterations "$iterations" --truth "$out/truth-$lattice" \
      >"$out/vkem-$lattice-$model.txt"
  done
done
"$python" "$here/benches/astra_mlem.py" "$out/proj" --truth "$out/truth-cc" \
  --iterations "$iterations" --log "$out/astra.log.csv" --processes 2 >"$out/astra.txt"
"$python" - "$out" $models <<'EOF'
import csv, sys
out = sys.argv[1]
def log(name):
    rows = list(csv.DictReader(open(f"{out}/{name}")))
    mean = lambda k: sum(float(r[k]) for r in rows) / len(rows)
    rmse = [float(r["rmse"]) for r in rows]
    return rows, mean, rmse
_, astra_mean, astra_rmse = log("astra.log.csv")
a = astra_mean("seconds")
print("| run | s/iter | ratio to ASTRA | RMSE last | RMSE best | forward | correction | gather | update |")
print("|---|---|---|---|---|---|---|---|---|")
print(f"| ASTRA 2D CPU 'linear', 2 processes | {a:.4f} | 1 | {astra_rmse[-1]:.4f} | {min(astra_rmse):.4f} | | | | |")
for model in sys.argv[2:]:
    for lattice in ("cc", "bcc"):
        _, mean, rmse = log(f"vkem-{lattice}-{model}.log.csv")
        s = mean("seconds")
        phases = " | ".join(f"{mean(k + '_seconds'):.4f}" for k in ("forward", "correction", "gather", "update"))
        print(f"| vkem {lattice.upper()} NN {model} | {s:.4f} | {s / a:.2f} | {rmse[-1]:.4f} | {min(rmse):.4f} | {phases} |")
EOF
