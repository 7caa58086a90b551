"""The cost of the data model's terms (--factors, --background) per MLEM
iteration against the plain pair, from one run of `vkem reconstruct`s
interleaved: `python examples/python/data_model_cost.py [VKEM_BIN]`.
Prints the median device seconds per iteration of each and their ratio."""

import subprocess
import sys
import tempfile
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
    runs = {"plain": [], "factors + background": []}
    for r in range(repeats):
        for name, extra in (("plain", []), ("factors + background",
                                             ["--factors", str(tmp / "n"), "--background", str(tmp / "b")])):
            out = tmp / f"{r}-{name.replace(' ', '')}"
            subprocess.run([vkem_bin, "reconstruct", str(tmp / "scan"), "-o", str(out),
                            "--iterations", str(iterations)] + extra, check=True, capture_output=True)
            log = np.genfromtxt(str(out) + ".log.csv", delimiter=",", names=True)
            runs[name].append(np.median(log["seconds"]))
    plain = np.median(runs["plain"])
    for name, seconds in runs.items():
        s = np.median(seconds)
        print(f"{name:22s} {s * 1e3:8.2f} ms per iteration  ({s / plain:.3f} x plain)")
