#!/usr/bin/env python3
"""MLEM with ASTRA's CPU 2D projectors on a vkem projection file, slice by
slice, in vkem's conventions: the side-by-side peer of `vkem reconstruct`.

    pip install astra-toolbox numpy     # optional; only this script needs them
    python3 benches/astra_mlem.py PROJ --truth TRUTH --iterations 30 \
        --log astra.log.csv [--projector linear] [--processes 2]

PROJ and TRUTH are vkem files (NAME.raw + NAME.json, raw data only): the
projections `[M][Nv][Nu]` and the ground truth on a CC lattice whose slices
sit at the detector rows (the default lattice of `vkem simulate --truth`).
The geometry is given to ASTRA as `parallel_vec` vectors built from vkem's
own definitions (DESIGN section 1: e_u = (cos t, sin t), rays along
(-sin t, cos t), pixel a at (a - (Nu-1)/2) du + u_off), and a point test at
start checks ASTRA's image orientation against them. MLEM follows vkem's
safety rules (model floor 1e-30 times the data scale, ratio cap 1e6, unseen
points held at 0), starts from 1 and writes the same CSV columns as vkem's
log that both share: iteration, seconds (wall time of the iteration, the
slowest process), log_likelihood, rmse. Slices are split over processes.
"""

import argparse
import json
import math
import os
import sys
import time
from multiprocessing import Pool

import numpy as np

try:
    import astra
except ImportError:
    sys.exit("astra_mlem.py needs the ASTRA toolbox: pip install astra-toolbox numpy")


def read_pair(name, kind):
    base = name[:-5] if name.endswith(".json") else name[:-4] if name.endswith(".raw") else name
    with open(base + ".json") as f:
        meta = json.load(f)
    if meta.get("kind") != kind:
        sys.exit(f"{base}.json: kind {meta.get('kind')!r}, expected {kind!r}")
    fmt = meta.get("data", {}).get("format", "raw")
    if fmt != "raw":
        sys.exit(f"{base}.json: data format {fmt!r}; this script reads raw data only")
    shape = meta["shape"]
    data = np.fromfile(base + ".raw", dtype="<f4")
    if data.size != math.prod(shape):
        sys.exit(f"{base}.raw: {data.size} values, the sidecar's shape {shape} needs {math.prod(shape)}")
    return meta, data.reshape(shape)


def geometry(meta, truth):
    """ASTRA volume and projection geometry of one slice, and the slice
    heights, from the vkem sidecars."""
    m, nv, nu = meta["shape"]
    du, dv = meta["pixel_size"]
    u_off, v_off = meta.get("center_offset", [0.0, 0.0])
    angles = np.asarray(meta["angles"], dtype=np.float64)
    if truth["lattice"] != "cc":
        sys.exit("the ASTRA peer reconstructs on CC only")
    nz, ny, nx = truth["shape"]
    h = truth["spacing"]
    ox, oy, oz = truth["origin"]
    rows = (np.arange(nv) - (nv - 1) / 2) * dv + v_off
    slices = oz + h * np.arange(nz)
    if nv != nz or np.max(np.abs(rows - slices)) > 1e-6 * h:
        sys.exit("slice by slice needs one detector row per lattice slice, at its height")
    # Texel (i, j) is the point (ox + i h, oy + j h); ASTRA's extent is the
    # pixels' outer edges.
    vol = astra.create_vol_geom(ny, nx, ox - h / 2, ox + (nx - 0.5) * h, oy - h / 2, oy + (ny - 0.5) * h)
    c, s = np.cos(angles), np.sin(angles)
    vectors = np.stack([-s, c, u_off * c, u_off * s, du * c, du * s], axis=1)
    proj = astra.create_proj_geom("parallel_vec", nu, vectors)
    return vol, proj, (ny, nx)


def orientation(vol, proj, shape, projector, vectors, h, origin):
    """+1 if ASTRA's image rows run with y, -1 if against: a lit pixel off
    the centre must land where u = x cos t + y sin t says."""
    ny, nx = shape
    j, i = ny // 4, (3 * nx) // 5
    x, y = origin[0] + i * h, origin[1] + j * h
    found = {}
    for flip in (1, -1):
        img = np.zeros(shape, dtype=np.float32)
        img[j if flip == 1 else ny - 1 - j, i] = 1.0
        pid = astra.create_projector(projector, proj, vol)
        sid, sino = astra.create_sino(img, pid)
        astra.data2d.delete(sid)
        astra.projector.delete(pid)
        err = 0.0
        for k in range(0, vectors.shape[0], max(1, vectors.shape[0] // 7)):
            u = x * vectors[k, 1] - y * vectors[k, 0]  # x cos + y sin
            centre = np.sum(sino[k] * np.arange(sino.shape[1])) / max(np.sum(sino[k]), 1e-30)
            du = math.hypot(vectors[k, 4], vectors[k, 5])
            u0 = vectors[k, 2] * vectors[k, 4] / du + vectors[k, 3] * vectors[k, 5] / du
            expected = (u - u0) / du + (sino.shape[1] - 1) / 2
            err = max(err, abs(centre - expected))
        found[flip] = err
    flip = min(found, key=found.get)
    if found[flip] > 0.5:
        sys.exit(f"ASTRA's geometry does not match vkem's (point test errors {found} pixels)")
    return flip


def mlem_slices(task):
    """MLEM on a set of slices; per iteration: seconds, log-likelihood and
    the sum of squared errors against the truth."""
    (vol, proj, projector, sinos, truths, iterations, scale) = task
    pid = astra.create_projector(projector, proj, vol)
    W = astra.OpTomo(pid)
    seconds = np.zeros(iterations)
    loglik = np.zeros(iterations + 1)
    sse = np.zeros(iterations)
    floor, cap = 1e-30 * scale, 1e6
    states = []
    for y in sinos:
        sens = W.BP(np.ones_like(y))
        states.append([y.astype(np.float64), sens, np.ones(sens.shape)])
    for n in range(iterations + 1):
        started = time.perf_counter()
        for st in states:
            y, sens, l = st
            p = W.FP(l)
            ok = p > floor
            if n == iterations:
                loglik[n] += np.sum(np.where(ok & (y > 0), y * np.log(np.where(ok, p, 1.0)), 0.0) - np.where(ok, p, 0.0))
                continue
            c = np.where(ok, y / np.where(ok, p, 1.0), 0.0)
            np.minimum(c, cap, out=c)
            loglik[n] += np.sum(np.where(ok & (y > 0), y * np.log(np.where(ok, p, 1.0)), 0.0) - np.where(ok, p, 0.0))
            b = W.BP(c)
            st[2] = np.where(sens > 0, l * b / np.where(sens > 0, sens, 1.0), 0.0)
        if n < iterations:
            seconds[n] = time.perf_counter() - started
            sse[n] = sum(float(np.sum((st[2] - t) ** 2)) for st, t in zip(states, truths))
    astra.projector.delete(pid)
    return seconds, loglik, sse


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("projections")
    ap.add_argument("--truth", required=True)
    ap.add_argument("--iterations", type=int, default=30)
    ap.add_argument("--log", required=True)
    ap.add_argument("--projector", default="linear", help="ASTRA CPU 2D projector: linear, line or strip")
    ap.add_argument("--processes", type=int, default=2)
    a = ap.parse_args()
    meta, data = read_pair(a.projections, "projections")
    tmeta, truth = read_pair(a.truth, "volume")
    vol, proj, shape = geometry(meta, tmeta)
    flip = orientation(vol, proj, shape, a.projector, proj["Vectors"], tmeta["spacing"], tmeta["origin"])
    nz = truth.shape[0]
    # vkem's slices with y along ASTRA's rows.
    truth_slices = [truth[k, ::flip, :].astype(np.float64) for k in range(nz)]
    sinos = [np.ascontiguousarray(data[:, k, :]) for k in range(nz)]
    positive = data[data > 0]
    scale = 2.0 ** round(math.log2(positive.mean())) if positive.size else 1.0
    parts = np.array_split(np.arange(nz), max(1, a.processes))
    tasks = [(vol, proj, a.projector, [sinos[k] for k in p], [truth_slices[k] for k in p], a.iterations, scale)
             for p in parts if len(p)]
    started = time.perf_counter()
    with Pool(len(tasks)) as pool:
        results = pool.map(mlem_slices, tasks)
    wall = time.perf_counter() - started
    seconds = np.max([r[0] for r in results], axis=0)
    loglik = np.sum([r[1] for r in results], axis=0)
    sse = np.sum([r[2] for r in results], axis=0)
    rmse = np.sqrt(sse / truth.size)
    with open(a.log + ".tmp", "w") as f:
        f.write("iteration,seconds,log_likelihood,rmse\n")
        for n in range(a.iterations):
            f.write(f"{n + 1},{seconds[n]:.6f},{loglik[n + 1]:.10e},{rmse[n]:.8e}\n")
    os.replace(a.log + ".tmp", a.log)
    print(f"ASTRA {astra.__version__} '{a.projector}', {len(tasks)} processes: "
          f"{seconds.mean():.4f} s per iteration (wall {wall:.1f} s with setup); "
          f"RMSE after {a.iterations}: {rmse[-1]:.4f}, best {rmse.min():.4f}; wrote {a.log}")


if __name__ == "__main__":
    main()
