#!/usr/bin/env bash
# The GPU run of issue 22: the paper's scale on one device, in one folder.
#   benches/gpu.sh [OUT]              (default vkem-gpu)
# 1. A release build (cargo build --release), unless VKEM names a built
#    binary (the device machines reach no crate registry: build where one
#    is reached and carry the binary).
# 2. `vkem info` (the devices, their limits).
# 3. The paper's scale: 3D Shepp-Logan, 400 projections of 512 x 512 over
#    360 degrees (exact line integrals, PSNR 32.9 dB), reconstructed with
#    30 MLEM iterations of the chord model on CC at 1.6 pixels' spacing
#    (320^3, 32.8M points) and on BCC of equal density (about 32.8M
#    points; the paper's was about 30M), with the ground truth for the RMSE.
#    SIZE, ANGLES, SPACING and ITERATIONS override the scale (a smoke test
#    on lavapipe: SIZE=64 ANGLES=32 SPACING=1.6 ITERATIONS=2).
# 4. Forward samples per second and per-pass seconds from the projector
#    bench (cargo bench --bench projectors) where cargo can build it.
# 5. The roofline (`vkem roofline`): the device's FP32 rate, bandwidth and
#    image-load rate from the probes, and each MLEM phase against them, at
#    ROOFLINE_SIZE (default 128) with the run's angles.
# Writes OUT/summary.md (device seconds per iteration and per phase, the
# whole run's wall seconds by stage, the RMSE, forward samples per second)
# beside every log, sidecar and printed line.
set -euo pipefail
out=${1:-vkem-gpu}
size=${SIZE:-512}
angles=${ANGLES:-400}
spacing=${SPACING:-1.6}
iterations=${ITERATIONS:-30}
here="$(cd "$(dirname "$0")/.." && pwd)"
mkdir -p "$out"
started=$(date +%s)
if [ -n "${VKEM:-}" ]; then
  vkem=$VKEM
else
  (cd "$here" && cargo build --release) >"$out/build.txt" 2>&1
  vkem="${CARGO_TARGET_DIR:-$here/target}/release/vkem"
fi
[ -x "$vkem" ] || { echo "no vkem binary at $vkem" >&2; exit 1; }
"$vkem" info >"$out/info.txt" 2>&1
du=$(python3 -c "print(2.0 / $size)")
"$vkem" simulate -o "$out/proj" --detector "$size,$size" --angles "$angles" \
  --psnr 32.9 --seed 1 >"$out/simulate.txt" 2>&1
h=$(python3 -c "print($spacing * $du)")
for lattice in cc bcc; do
  # BCC's spacing is its cubic cell's side: equal density at 2^(1/3) h.
  a=$h
  [ "$lattice" = bcc ] && a=$(python3 -c "print($h * 2 ** (1 / 3))")
  # The truth on the reconstruction's lattice, then the run.
  "$vkem" simulate -o "$out/unused-$lattice" --detector "$size,$size" --angles 1 \
    --lattice "$lattice" --spacing "$a" --truth "$out/truth-$lattice" >/dev/null 2>&1
  "$vkem" reconstruct "$out/proj" -o "$out/rec-$lattice" --lattice "$lattice" \
    --spacing "$a" --iterations "$iterations" --truth "$out/truth-$lattice" \
    >"$out/reconstruct-$lattice.txt" 2>&1
done
"$vkem" roofline --size "${ROOFLINE_SIZE:-128}" --angles "$angles" \
  --out "$out/roofline.md" >"$out/roofline.txt" 2>&1 || true
if command -v cargo >/dev/null && [ -z "${NO_PROJECTOR_BENCH:-}" ]; then
  (cd "$here" && cargo bench --bench projectors -- --sizes "$((size * 10 / 16))" \
    --angles "$angles" --iterations 3) >"$out/projectors.txt" 2>&1 || true
fi
python3 - "$out" "$started" <<'PY'
import csv, json, os, sys, time
out, started = sys.argv[1], int(sys.argv[2])
lines = ["# vkem on the paper's scale", ""]
info = open(f"{out}/info.txt").read().strip().splitlines()
lines += ["```", *info[:12], "```", ""]
lines += ["| lattice | points | s/iter | forward | correction | gather | update | whole run, s | sensitivities, s | RMSE |",
          "|---|---|---|---|---|---|---|---|---|---|"]
for lattice in ("cc", "bcc"):
    rows = list(csv.DictReader(open(f"{out}/rec-{lattice}.log.csv")))
    meta = json.load(open(f"{out}/rec-{lattice}.json"))
    n = len(rows)
    t = lambda k: sum(float(r[k]) for r in rows) / n
    points = 1
    for d in meta["shape"]:
        points *= d
    wall = meta["vkem"]["wall_seconds"]
    lines.append(f"| {lattice} | {points} | {t('seconds'):.4f} | {t('forward_seconds'):.4f} | "
                 f"{t('correction_seconds'):.4f} | {t('gather_seconds'):.4f} | {t('update_seconds'):.4f} | "
                 f"{sum(wall.values()):.2f} | {wall['sensitivities']:.2f} | {float(rows[-1]['rmse']):.5f} |")
if os.path.exists(f"{out}/projectors.txt"):
    lines += ["", "Projector bench (forward samples per second, per-pass seconds):", "", "```",
              *open(f"{out}/projectors.txt").read().strip().splitlines()[-30:], "```"]
if os.path.exists(f"{out}/roofline.md"):
    lines += ["", "Roofline (`vkem roofline`):", "", *open(f"{out}/roofline.md").read().strip().splitlines()]
lines += ["", f"Script wall time: {int(time.time()) - started} s."]
open(f"{out}/summary.md", "w").write("\n".join(lines) + "\n")
print("\n".join(lines))
PY
