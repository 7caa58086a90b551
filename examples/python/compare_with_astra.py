#!/usr/bin/env python3
"""The same data through vkem's matched pair and ASTRA's CPU projectors:
MLEM with both, and RMSE against iteration and against seconds.

    pip install ./python astra-toolbox matplotlib   # matplotlib is optional
    python3 examples/python/compare_with_astra.py [--size 64] [--angles 64]
        [--iterations 30] [--projector linear] [--out compare-with-astra]

The data are the 3D Shepp-Logan phantom's exact line integrals (vkem's),
on a CC lattice whose slices sit at the detector rows. ASTRA runs slice by
slice with its 2D CPU projector, through benches/astra_mlem.py (the
geometry from vkem's conventions, checked by a point test, and MLEM with
vkem's safety rules). vkem's seconds are wall-clock per iteration, taken
between submits of one iteration each. Writes CSV, and a plot where
matplotlib is installed.
"""

import argparse
import os
import sys
import time

import numpy as np

import vkem

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "benches"))
try:
    import astra  # noqa: F401  (astra_mlem needs it; say so here first)
    import astra_mlem
except ImportError:
    sys.exit("this example needs the ASTRA toolbox: pip install astra-toolbox")


def run_vkem(y, projector, truth, iterations):
    """MLEM on vkem; RMSE and wall seconds per iteration (after a first
    run that builds the engine and its sensitivity, as ASTRA's is computed
    before its clock starts)."""
    vkem.mlem(y, projector, iterations=1, truth=truth, iterations_per_submit=1)
    stamps = []
    started = time.perf_counter()
    _, log = vkem.mlem(y, projector, iterations=iterations, truth=truth, iterations_per_submit=1,
                       callback=lambda done, total: stamps.append(time.perf_counter()))
    seconds = np.diff([started] + stamps)
    return np.asarray(log["rmse"]), seconds


def run_astra(y, geometry, lattice, truth, iterations, projector):
    """MLEM on ASTRA's 2D CPU projector, slice by slice, in one process."""
    meta = {"shape": list(geometry.shape), "pixel_size": list(geometry.pixel_size),
            "center_offset": list(geometry.center_offset), "angles": list(geometry.angles)}
    tmeta = {"lattice": "cc", "shape": list(lattice.shape), "spacing": lattice.spacing,
             "origin": list(lattice.origin)}
    vol, proj, shape = astra_mlem.geometry(meta, tmeta)
    flip = astra_mlem.orientation(vol, proj, shape, projector, proj["Vectors"], lattice.spacing, lattice.origin)
    truths = [truth[k, ::flip, :].astype(np.float64) for k in range(truth.shape[0])]
    sinos = [np.ascontiguousarray(y[:, k, :]) for k in range(truth.shape[0])]
    positive = y[y > 0]
    scale = 2.0 ** round(np.log2(positive.mean()))
    seconds, _, sse, _ = astra_mlem.mlem_slices((vol, proj, projector, sinos, truths, iterations, scale, 1))
    return np.sqrt(sse / truth.size), seconds


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--size", type=int, default=64, help="CC lattice N^3 and an N x N detector")
    ap.add_argument("--angles", type=int, default=64, help="angles over 360 degrees")
    ap.add_argument("--iterations", type=int, default=30)
    ap.add_argument("--projector", default="linear", help="ASTRA CPU 2D projector: linear, line or strip")
    ap.add_argument("--out", default="compare-with-astra", help="folder for the CSV and the plot")
    a = ap.parse_args()
    if a.size < 4 or a.angles < 1 or a.iterations < 1:
        sys.exit("--size must be at least 4, --angles and --iterations at least 1")
    os.makedirs(a.out, exist_ok=True)
    g = vkem.Geometry(a.angles, detector=(a.size, a.size))
    lattice = vkem.Lattice.cc(geometry=g)
    truth = vkem.phantom_volume(lattice)
    y = vkem.phantom_projections(g)
    projector = vkem.Projector(g, lattice)
    runs = {
        "vkem matched NN (chord)": run_vkem(y, projector, truth, a.iterations),
        f"ASTRA CPU '{a.projector}'": run_astra(y, g, lattice, truth, a.iterations, a.projector),
    }
    csv = os.path.join(a.out, "rmse.csv")
    with open(csv + ".tmp", "w") as f:
        f.write("peer,iteration,seconds,rmse\n")
        for name, (rmse, seconds) in runs.items():
            for n in range(a.iterations):
                f.write(f"{name},{n + 1},{seconds[n]:.6f},{rmse[n]:.8e}\n")
    os.replace(csv + ".tmp", csv)
    for name, (rmse, seconds) in runs.items():
        print(f"{name}: {seconds.mean():.4f} s per iteration, RMSE after {a.iterations} "
              f"{rmse[-1]:.5f} (best {rmse.min():.5f})")
    print(f"wrote {csv}")
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("matplotlib is not installed, so no plot was drawn (pip install matplotlib); "
              "the CSV has the curves")
        return
    fig, (left, right) = plt.subplots(1, 2, figsize=(11, 4.2))
    for name, (rmse, seconds) in runs.items():
        left.plot(np.arange(1, a.iterations + 1), rmse, label=name)
        right.plot(np.cumsum(seconds), rmse, label=name)
    left.set(xlabel="iteration", ylabel="RMSE against the phantom", title="RMSE per iteration")
    right.set(xlabel="seconds (wall)", ylabel="RMSE against the phantom", title="RMSE against time")
    for ax in (left, right):
        ax.legend()
        ax.grid(alpha=0.3)
    fig.suptitle(f"3D Shepp-Logan, CC {a.size}^3, {a.angles} angles; vkem on {projector.device}")
    fig.tight_layout()
    png = os.path.join(a.out, "rmse.png")
    fig.savefig(png, dpi=110)
    print(f"wrote {png}")


if __name__ == "__main__":
    main()
