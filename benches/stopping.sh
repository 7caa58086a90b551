#!/usr/bin/env bash
# The stopping rules against OSEM's overshoot on noisy data, in one run:
#   benches/stopping.sh [SIZE] [ANGLES] [SUBSETS] [MAX] [OUT]
# Simulates 3D Shepp-Logan (SIZE^3 CC, default 128; ANGLES angles of
# SIZE x SIZE, default 256; exact line integrals, Poisson noise at PSNR
# 32.9 dB, seed 1: the data of BENCHMARKS' OSEM table), reconstructs it on
# CC with the chord model and SUBSETS ordered subsets (default 16) for at
# most MAX full iterations (default 20): without a rule, with each rule of
# RULES (default "objective:1e-4 objective:1e-5 change:0.05 change:0.02")
# and with the relative difference prior at BETA (default 0.02). Prints,
# per run, the iteration it stopped at, the RMSE there, and where the
# rule-free run was best.
# Needs: a release build of vkem and python3.
set -euo pipefail
size=${1:-128}
angles=${2:-256}
subsets=${3:-16}
max=${4:-20}
out=${5:-vkem-stopping-$size}
rules=${RULES:-objective:1e-4 objective:1e-5 change:0.05 change:0.02}
beta=${BETA:-0.02}
here="$(cd "$(dirname "$0")/.." && pwd)"
vkem="${CARGO_TARGET_DIR:-$here/target}/release/vkem"
[ -x "$vkem" ] || { echo "build vkem first: cargo build --release" >&2; exit 1; }
mkdir -p "$out"
"$vkem" simulate -o "$out/proj" --angles "$angles" --detector "$size,$size" \
  --psnr 32.9 --seed 1 --truth "$out/truth" --overwrite >/dev/null
run() {
  local name=$1
  shift
  "$vkem" reconstruct "$out/proj" -o "$out/$name" --lattice cc --model chord \
    --subsets "$subsets" --iterations "$max" --truth "$out/truth" --overwrite "$@" \
    >"$out/$name.txt"
  names+=("$name")
}
names=()
run none
for rule in $rules; do
  run "${rule//[:.]/-}" --stop-when "$rule"
done
run "rdp-$beta" --prior rdp --beta "$beta"
python3 - "$out" "$subsets" "${names[@]}" <<'EOF'
import csv, sys
out, subsets, names = sys.argv[1], int(sys.argv[2]), sys.argv[3:]
def curve(name):
    # RMSE and device seconds at the end of each full iteration.
    rows = list(csv.DictReader(open(f"{out}/{name}.log.csv")))
    points, seconds = [], 0.0
    for r in rows:
        seconds += float(r["seconds"])
        if int(r["subset"]) == subsets:
            points.append((int(r["iteration"]), float(r["rmse"]), seconds))
    return points
free = curve("none")
best = min(free, key=lambda p: p[1])
print(f"no rule: best RMSE {best[1]:.4f} at iteration {best[0]}, "
      f"{free[-1][1]:.4f} after {free[-1][0]} ({100 * (free[-1][1] / best[1] - 1):+.0f}%)")
print("| run | stopped at | RMSE there | against the best | device s | why |")
print("|---|---|---|---|---|---|")
for name in names:
    c = curve(name)
    it, rmse, s = c[-1]
    text = open(f"{out}/{name}.txt").read()
    why = next((l.strip() for l in text.splitlines() if l.startswith("stopped after")), "ran all")
    print(f"| {name} | {it} | {rmse:.4f} | {100 * (rmse / best[1] - 1):+.1f}% | {s:.2f} | {why} |")
EOF
