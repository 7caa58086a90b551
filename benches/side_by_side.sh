#!/usr/bin/env bash
# vkem against ASTRA's CPU 2D projectors on identical data, in one run:
#   benches/side_by_side.sh SIZE ANGLES ITERATIONS [OUT]
# Simulates 3D Shepp-Logan (SIZE^3 CC, ANGLES angles of SIZE x SIZE, exact
# line integrals, Poisson noise at PSNR 32.9 dB, seed 1) with its truth,
# reconstructs it with benches/astra_mlem.py (MLEM, ITERATIONS, 2
# processes) and with vkem, NN matched, for each lattice in LATTICES
# (default "cc bcc"; BCC at equal density), forward model in MODELS
# (default "sampled chord") and number of ordered subsets in SUBSETS
# (default "1", MLEM; OSEM runs OSEM_ITERATIONS full iterations, default
# ITERATIONS), and prints seconds per (full) iteration, RMSE, the time each
# vkem run takes to reach ASTRA's final RMSE against ASTRA's whole run, and
# the per-phase split of vkem's device time.
# Needs: a release build of vkem, and python3 with astra-toolbox and numpy
# (PYTHON=/path/to/venv/bin/python to choose the interpreter).
set -euo pipefail
size=${1:?size}
angles=${2:?angles}
iterations=${3:?iterations}
out=${4:-vkem-side-by-side-$size}
python=${PYTHON:-python3}
models=${MODELS:-sampled chord}
lattices=${LATTICES:-cc bcc}
subsets=${SUBSETS:-1}
osem_iterations=${OSEM_ITERATIONS:-$iterations}
here="$(cd "$(dirname "$0")/.." && pwd)"
vkem="${CARGO_TARGET_DIR:-$here/target}/release/vkem"
[ -x "$vkem" ] || { echo "build vkem first: cargo build --release" >&2; exit 1; }
mkdir -p "$out"
"$vkem" simulate -o "$out/proj" --angles "$angles" --detector "$size,$size" \
  --psnr 32.9 --seed 1 --truth "$out/truth-cc" >/dev/null
"$vkem" simulate -o "$out/unused" --angles 1 --detector "$size,$size" \
  --lattice bcc --truth "$out/truth-bcc" >/dev/null
runs=()
for model in $models; do
  for lattice in $lattices; do
    for s in $subsets; do
      n=$iterations
      [ "$s" = 1 ] || n=$osem_iterations
      name="vkem-$lattice-$model-s$s"
      "$vkem" reconstruct "$out/proj" -o "$out/$name" --lattice "$lattice" \
        --model "$model" --subsets "$s" --iterations "$n" --truth "$out/truth-$lattice" \
        >"$out/$name.txt"
      runs+=("$name")
    done
  done
done
"$python" "$here/benches/astra_mlem.py" "$out/proj" --truth "$out/truth-cc" \
  --iterations "$iterations" --log "$out/astra.log.csv" --processes 2 >"$out/astra.txt"
"$python" - "$out" "${runs[@]}" <<'EOF'
import csv, sys
out = sys.argv[1]
def log(name):
    rows = list(csv.DictReader(open(f"{out}/{name}")))
    rmse = [float(r["rmse"]) for r in rows]
    return rows, rmse
astra, astra_rmse = log("astra.log.csv")
astra_total = sum(float(r["seconds"]) for r in astra)
a = astra_total / len(astra)
target = astra_rmse[-1]
print(f"target: ASTRA's RMSE after {len(astra)} iterations, {target:.4f}, reached in {astra_total:.2f} s")
print("| run | s/iter | ratio to ASTRA | RMSE last | RMSE best | s to target | ASTRA's s / that | forward | correction | gather | update |")
print("|---|---|---|---|---|---|---|---|---|---|---|")
print(f"| ASTRA 2D CPU 'linear', 2 processes | {a:.4f} | 1 | {astra_rmse[-1]:.4f} | {min(astra_rmse):.4f} | {astra_total:.2f} | 1 | | | | |")
for name in sys.argv[2:]:
    rows, rmse = log(f"{name}.log.csv")
    full = max(int(r["iteration"]) for r in rows)
    total = lambda k: sum(float(r[k]) for r in rows)
    s = total("seconds") / full
    elapsed, reached = 0.0, None
    for r, e in zip(rows, rmse):
        elapsed += float(r["seconds"])
        if reached is None and e <= target:
            reached = elapsed
    to_target = f"{reached:.2f} | {astra_total / reached:.1f}" if reached else "not reached | "
    phases = " | ".join(f"{total(k + '_seconds') / full:.4f}" for k in ("forward", "correction", "gather", "update"))
    _, lattice, model, subsets = name.split("-")
    label = f"vkem {lattice.upper()} NN {model}" + ("" if subsets == "s1" else f", {subsets[1:]} subsets")
    print(f"| {label} | {s:.4f} | {s / a:.2f} | {rmse[-1]:.4f} | {min(rmse):.4f} | {to_target} | {phases} |")
EOF
