# Sourced by the slab benchmarks: finds the release binary (in
# CARGO_TARGET_DIR or target/) as $vkem and simulates their scan,
# $angles angles of $n x $n (Shepp-Logan, Poisson noise at 32.9 dB), as
# $out/proj.
here="$(cd "$(dirname "$0")/.." && pwd)"
vkem="${CARGO_TARGET_DIR:-$here/target}/release/vkem"
[ -x "$vkem" ] || { echo "build vkem first: cargo build --release" >&2; exit 1; }
mkdir -p "$out"
"$vkem" simulate -o "$out/proj" --angles "$angles" --detector "$n,$n" --psnr 32.9 \
  --overwrite >/dev/null
