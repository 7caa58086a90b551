#!/usr/bin/env bash
# Two vkem binaries (an older commit's build and this one's) on the same
# data, in one run, so that their figures compare on a noisy machine:
#   benches/compare_binaries.sh OLD NEW [SIZE] [ANGLES] [OUT]
# Simulates Shepp-Logan (SIZE^3 CC, default 64; ANGLES views, default 128;
# PSNR 32.9 dB, seed 1) with NEW, then runs each binary on LATTICE
# (default cc; bcc at equal density) with MODEL (default chord; or
# sampled) and S subsets for S in SUBSETS (default "1 8 16"), ITERATIONS
# full iterations (default 4), and prints one Markdown row per run: seconds per
# full iteration and per phase (device), the sensitivities', iterations'
# and whole run's wall seconds (the sidecar's vkem.wall_seconds) and the
# final RMSE.
set -euo pipefail
old=${1:?old binary}
new=${2:?new binary}
size=${3:-64}
angles=${4:-128}
out=${5:-vkem-compare-$size}
subsets=${SUBSETS:-1 8 16}
iterations=${ITERATIONS:-4}
lattice=${LATTICE:-cc}
model=${MODEL:-chord}
mkdir -p "$out"
"$new" simulate -o "$out/proj" --angles "$angles" --detector "$size,$size" \
  --psnr 32.9 --seed 1 --lattice "$lattice" --truth "$out/truth" --overwrite >/dev/null
echo "| binary | S | s/iter | forward | correction | gather | update | sensitivities | iterations | whole run | RMSE |"
echo "|---|---|---|---|---|---|---|---|---|---|---|"
for bin in "$old" "$new"; do
  for s in $subsets; do
    "$bin" reconstruct "$out/proj" -o "$out/run" --lattice "$lattice" --model "$model" \
      --subsets "$s" --iterations "$iterations" --truth "$out/truth" --overwrite >"$out/run.txt" 2>&1
    python3 - "$out" "$bin" "$s" <<'PY'
import csv, json, sys
out, binary, subsets = sys.argv[1:]
rows = list(csv.DictReader(open(f"{out}/run.log.csv")))
full = max(int(r["iteration"]) for r in rows)
t = lambda k: sum(float(r[k]) for r in rows) / full
w = json.load(open(f"{out}/run.json"))["vkem"]["wall_seconds"]
print(f"| {binary} | {subsets} | {t('seconds'):.4f} | {t('forward_seconds'):.4f} | "
      f"{t('correction_seconds'):.4f} | {t('gather_seconds'):.4f} | {t('update_seconds'):.4f} | "
      f"{w['sensitivities']:.3f} | {w['iterations']:.3f} | {sum(w.values()):.3f} | "
      f"{float(rows[-1]['rmse']):.4f} |")
PY
  done
done
