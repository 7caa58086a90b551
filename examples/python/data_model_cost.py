"""The cost of the data model's terms (--factors, --background,
--attenuation, --psf, --collimator) per MLEM iteration against the plain pair, from one run of
`vkem reconstruct`s interleaved: `python examples/python/data_model_cost.py
[VKEM_BIN]`. Prints the median device seconds per iteration of each, their
ratio to the plain pair's, and the median wall time of a whole run (which
holds the sensitivity and, with attenuation, the transmission table)."""

import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import vkem

vkem_bin = sys.argv[1] if len(sys.argv) > 1 else "vkem"
size, angles, iterations, repeats = 64, 64, 10, 3
with tempfile.TemporaryDirectory() as tmp:
    tmp = Path(tmp)
    g = vkem.Geometry(angles, detector=(size, size))
    y = vkem.phantom_projections(g)
    vkem.write(tmp / "scan", y, g)
    rng = np.random.default_rng(1)
    vkem.write(tmp / "n", rng.uniform(0.8, 1.2, g.shape).astype(np.float32), g)
    vkem.write(tmp / "b", np.full(g.shape, 0.05 * y.mean(), np.float32), g)
    # Water (1.5 for the box [-1, 1] standing for 20 cm) in a cylinder of
    # radius 0.9 on the reconstruction's own lattice.
    lattice = vkem.Lattice.cc(geometry=g)
    xyz = lattice.positions()
    x, yy = xyz[..., 0], xyz[..., 1]
    mu = np.where(x**2 + yy**2 <= 0.81, 1.5, 0.0).astype(np.float32)
    vkem.write(tmp / "mu", mu, lattice)
    terms = {"factors": ["--factors", str(tmp / "n")],
             "background": ["--background", str(tmp / "b")],
             "attenuation": ["--attenuation", str(tmp / "mu")],
             # A PSF of two lattice spacings FWHM (kernel radius 4).
             "psf": ["--psf", str(2.0 * lattice.spacing)],
             # A SPECT collimator: sigma 0.02 (0.6 pixels) at the face,
             # growing 0.03 per unit of depth, the face 1.6 from the axis.
             "collimator": ["--collimator", "0.02,0.03", "--radius", "1.6"]}
    # Attenuation breaks the opposite-angle mirror, which the plain chord
    # pair takes: the plain pair without it is the fair base of its cost.
    cases = {"plain": [],
             "plain, no opposite pairs": ["--no-opposite-pairs"],
             "factors + background": terms["factors"] + terms["background"],
             "attenuation": terms["attenuation"],
             "psf": terms["psf"],
             "collimator": terms["collimator"],
             "every term": terms["factors"] + terms["background"] + terms["attenuation"]
             + terms["psf"] + terms["collimator"]}
    per_iteration = {name: [] for name in cases}
    wall = {name: [] for name in cases}
    for r in range(repeats):
        for name, extra in cases.items():
            out = tmp / f"{r}-{name.replace(' ', '').replace('+', '')}"
            begin = time.perf_counter()
            subprocess.run([vkem_bin, "reconstruct", str(tmp / "scan"), "-o", str(out),
                            "--iterations", str(iterations)] + extra, check=True, capture_output=True)
            wall[name].append(time.perf_counter() - begin)
            log = np.genfromtxt(str(out) + ".log.csv", delimiter=",", names=True)
            per_iteration[name].append(np.median(log["seconds"]))
    plain = np.median(per_iteration["plain"])
    for name, seconds in per_iteration.items():
        s = np.median(seconds)
        print(f"{name:26s} {s * 1e3:8.2f} ms per iteration  ({s / plain:.3f} x plain)"
              f"  whole run {np.median(wall[name]):6.2f} s")
