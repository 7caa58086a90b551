#!/usr/bin/env bash
# vkem against ASTRA's CPU 2D projectors on identical data, in one run:
#   benches/side_by_side.sh SIZE ANGLES ITERATIONS [OUT]
# Simulates 3D Shepp-Logan (SIZE^3 CC, ANGLES angles of SIZE x SIZE, exact
# line integrals, Poisson noise at PSNR 32.9 dB, seed 1) with its truth,
# reconstructs it with benches/astra_mlem.py (MLEM, ITERATIONS, 2
# processes; and OSEM with the same subsets as vkem's for each S > 1 in
# SUBSETS, OSEM_ITERATIONS full iterations) and with vkem, NN matched, for
# each lattice in LATTICES (default "cc bcc"; BCC at equal density),
# forward model in MODELS (default "sampled chord") and number of ordered
# subsets in SUBSETS (default "1", MLEM; OSEM runs OSEM_ITERATIONS full
# iterations, default ITERATIONS). The target is ASTRA's MLEM RMSE after
# ITERATIONS. It prints seconds per (full) iteration, RMSE, the time each
# run takes to reach the target (vkem: device seconds; ASTRA: its
# iterations' seconds) against ASTRA's MLEM run, the per-phase split of
# vkem's device time, and the same as whole runs: set-up (process start,
# reading, sensitivities; ASTRA's pool and sensitivities) plus the
# iterations' wall time up to the target.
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
  --iterations "$iterations" --log "$out/astra-s1.log.csv" --summary "$out/astra-s1.json" \
  --processes 2 >"$out/astra-s1.txt"
for s in $subsets; do
  [ "$s" = 1 ] && continue
  "$python" "$here/benches/astra_mlem.py" "$out/proj" --truth "$out/truth-cc" \
    --iterations "$osem_iterations" --subsets "$s" --log "$out/astra-s$s.log.csv" \
    --summary "$out/astra-s$s.json" --processes 2 >"$out/astra-s$s.txt"
done
"$python" - "$out" "${runs[@]}" <<'EOF'
import csv, json, os, sys
out = sys.argv[1]
def log(name):
    rows = list(csv.DictReader(open(f"{out}/{name}")))
    rmse = [float(r["rmse"]) for r in rows]
    return rows, rmse
def to_target(rows, rmse, target):
    """Seconds of the (sub-)iterations up to the first at or below the target."""
    elapsed = 0.0
    for r, e in zip(rows, rmse):
        elapsed += float(r["seconds"])
        if e <= target:
            return elapsed
    return None
astra, astra_rmse = log("astra-s1.log.csv")
astra_total = sum(float(r["seconds"]) for r in astra)
astra_wall = json.load(open(f"{out}/astra-s1.json"))["wall_seconds"]
a = astra_total / len(astra)
target = astra_rmse[-1]
print(f"target: ASTRA's MLEM RMSE after {len(astra)} iterations, {target:.4f}, reached in "
      f"{astra_total:.2f} s of iterations, {astra_wall:.2f} s of whole run")
print("| run | s/iter | ratio to ASTRA | RMSE last | RMSE best | s to target | ASTRA MLEM's s / that "
      "| whole run to target, s | ASTRA MLEM's whole run / that | forward | correction | gather | update |")
print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
print(f"| ASTRA 2D CPU 'linear', 2 processes, MLEM | {a:.4f} | 1 | {astra_rmse[-1]:.4f} | {min(astra_rmse):.4f} "
      f"| {astra_total:.2f} | 1 | {astra_wall:.2f} | 1 | | | | |")
def row(label, rows, rmse, whole_of, phases=""):
    full = max(int(r["iteration"]) for r in rows)
    s = sum(float(r["seconds"]) for r in rows) / full
    reached = to_target(rows, rmse, target)
    if reached:
        whole = whole_of(reached)
        cells = f"{reached:.2f} | {astra_total / reached:.1f} | {whole:.2f} | {astra_wall / whole:.1f}"
    else:
        cells = "not reached | | |"
    print(f"| {label} | {s:.4f} | {s / a:.2f} | {rmse[-1]:.4f} | {min(rmse):.4f} | {cells} |{phases}")
for s in sorted({n.split("-")[3] for n in sys.argv[2:]} - {"s1"}, key=lambda t: int(t[1:])):
    rows, rmse = log(f"astra-{s}.log.csv")
    summary = json.load(open(f"{out}/astra-{s}.json"))
    total = sum(float(r["seconds"]) for r in rows)
    # Set-up (pool, sensitivities) plus the sub-iterations up to the target.
    setup = summary["wall_seconds"] - total
    row(f"ASTRA 2D CPU 'linear', 2 processes, {s[1:]} subsets", rows, rmse,
        lambda reached: setup + reached, " | | | |")
for name in sys.argv[2:]:
    rows, rmse = log(f"{name}.log.csv")
    full = max(int(r["iteration"]) for r in rows)
    total = lambda k: sum(float(r[k]) for r in rows)
    wall = json.load(open(f"{out}/{name}.json"))["vkem"]["wall_seconds"]
    # The run's wall time but for its iterations, plus their wall time in
    # the share of device time up to the target.
    device = total("seconds")
    outside = sum(v for k, v in wall.items() if k != "iterations")
    whole_of = lambda reached: outside + wall["iterations"] * reached / device
    phases = " | ".join(f"{total(k + '_seconds') / full:.4f}" for k in ("forward", "correction", "gather", "update"))
    _, lattice, model, subsets = name.split("-")
    label = f"vkem {lattice.upper()} NN {model}" + ("" if subsets == "s1" else f", {subsets[1:]} subsets")
    row(label, rows, rmse, whole_of, f" {phases} |")
EOF
