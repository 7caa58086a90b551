#!/usr/bin/env python3
"""MLEM or OSEM with ASTRA's CPU 2D projectors on a vkem projection file,
slice by slice, in vkem's conventions: the side-by-side peer of `vkem
reconstruct`.

    pip install astra-toolbox numpy     # optional; only this script needs them
    python3 benches/astra_mlem.py PROJ --truth TRUTH --iterations 30 \
        --log astra.log.csv [--subsets S] [--projector linear] [--processes 2] \
        [--summary astra.json]

PROJ and TRUTH are vkem files (NAME.raw + NAME.json, raw data only): the
projections `[M][Nv][Nu]` and the ground truth on a CC lattice whose slices
sit at the detector rows (the default lattice of `vkem simulate --truth`).
The geometry is given to ASTRA as `parallel_vec` vectors built from vkem's
own definitions (DESIGN section 1: e_u = (cos t, sin t), rays along
(-sin t, cos t), pixel a at (a - (Nu-1)/2) du + u_off), and a point test at
start checks ASTRA's image orientation against them. MLEM follows vkem's
safety rules (model floor 1e-30 times the data scale, ratio cap 1e6, unseen
points held at 0), starts from 1 and writes the same CSV columns as vkem's
log that both share: iteration, subset, seconds (wall time of the
(sub-)iteration, the slowest process), log_likelihood, rmse. Slices are
split over processes.

With --subsets S it is OSEM as vkem runs it (DESIGN section 9): subset q
holds the angles q, q + S, q + 2S, ..., visited in bit-reversed order of q;
each sub-iteration is MLEM on one subset with that subset's own
sensitivity, a point the subset does not see keeps its value, and a point no
angle sees starts and stays at 0. As in vkem, only the final estimate's
log-likelihood is computed (one projection of every angle; the other rows
leave it empty). --summary writes the whole run's wall time and its parts
(sensitivities, iterations) as JSON.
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


def ordered_subsets(angles, subsets):
    """vkem's subsets (src/mlem/subsets.rs): interleaved, in bit-reversed
    order of q."""
    bits = (subsets - 1).bit_length()
    order = [int(format(q, f"0{bits}b")[::-1], 2) if bits else 0 for q in range(1 << bits)]
    return [list(range(q, angles, subsets)) for q in order if q < subsets]


def log_likelihood(y, p, floor):
    ok = p > floor
    return np.sum(np.where(ok & (y > 0), y * np.log(np.where(ok, p, 1.0)), 0.0) - np.where(ok, p, 0.0))


def osem_slices(task):
    """OSEM on a set of slices; per sub-iteration: seconds and the sum of
    squared errors; the final estimate's log-likelihood; the seconds of
    the sensitivities."""
    (vol, proj, projector, sinos, truths, iterations, scale, subsets) = task
    vectors = proj["Vectors"]
    order = ordered_subsets(vectors.shape[0], subsets)
    ops, pids = [], []
    for angles in order:
        sub = astra.create_proj_geom("parallel_vec", proj["DetectorCount"], vectors[angles])
        pid = astra.create_projector(projector, sub, vol)
        pids.append(pid)
        ops.append(astra.OpTomo(pid))
    whole_pid = astra.create_projector(projector, proj, vol)
    W = astra.OpTomo(whole_pid)
    floor, cap = 1e-30 * scale, 1e6
    started = time.perf_counter()
    states = []
    for y in sinos:
        y = y.astype(np.float64)
        parts = [y[angles] for angles in order]
        sens = [op.BP(np.ones_like(part)) for op, part in zip(ops, parts)]
        whole = np.sum(sens, axis=0)
        states.append([y, parts, sens, np.where(whole > 0, 1.0, 0.0)])
    setup = time.perf_counter() - started
    n = iterations * subsets
    seconds, sse = np.zeros(n), np.zeros(n)
    for g in range(n):
        q = g % subsets
        started = time.perf_counter()
        for st in states:
            _, parts, sens, l = st
            p = ops[q].FP(l)
            ok = p > floor
            c = np.where(ok, parts[q] / np.where(ok, p, 1.0), 0.0)
            np.minimum(c, cap, out=c)
            b = ops[q].BP(c)
            s = sens[q]
            st[3] = np.where(s > 0, l * b / np.where(s > 0, s, 1.0), l)
        seconds[g] = time.perf_counter() - started
        sse[g] = sum(float(np.sum((st[3] - t) ** 2)) for st, t in zip(states, truths))
    loglik = sum(log_likelihood(st[0], W.FP(st[3]), floor) for st in states)
    for pid in pids + [whole_pid]:
        astra.projector.delete(pid)
    return seconds, loglik, sse, setup


def mlem_slices(task):
    """MLEM on a set of slices; per iteration: seconds, log-likelihood and
    the sum of squared errors against the truth; the seconds of the
    sensitivities."""
    (vol, proj, projector, sinos, truths, iterations, scale, _) = task
    pid = astra.create_projector(projector, proj, vol)
    W = astra.OpTomo(pid)
    seconds = np.zeros(iterations)
    loglik = np.zeros(iterations + 1)
    sse = np.zeros(iterations)
    floor, cap = 1e-30 * scale, 1e6
    started = time.perf_counter()
    states = []
    for y in sinos:
        sens = W.BP(np.ones_like(y))
        states.append([y.astype(np.float64), sens, np.ones(sens.shape)])
    setup = time.perf_counter() - started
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
    return seconds, loglik, sse, setup


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("projections")
    ap.add_argument("--truth", required=True)
    ap.add_argument("--iterations", type=int, default=30)
    ap.add_argument("--log", required=True)
    ap.add_argument("--projector", default="linear", help="ASTRA CPU 2D projector: linear, line or strip")
    ap.add_argument("--processes", type=int, default=2)
    ap.add_argument("--subsets", type=int, default=1, help="ordered subsets (OSEM) as vkem's; 1 is MLEM")
    ap.add_argument("--summary", help="JSON file for the whole run's wall time and its parts")
    a = ap.parse_args()
    if a.subsets < 1:
        sys.exit(f"--subsets {a.subsets}: must be at least 1")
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
    S = a.subsets
    if S > data.shape[0]:
        sys.exit(f"--subsets {S}: more than the {data.shape[0]} angles")
    tasks = [(vol, proj, a.projector, [sinos[k] for k in p], [truth_slices[k] for k in p], a.iterations, scale, S)
             for p in parts if len(p)]
    started = time.perf_counter()
    with Pool(len(tasks)) as pool:
        results = pool.map(mlem_slices if S == 1 else osem_slices, tasks)
    wall = time.perf_counter() - started
    seconds = np.max([r[0] for r in results], axis=0)
    loglik = np.sum([r[1] for r in results], axis=0)
    sse = np.sum([r[2] for r in results], axis=0)
    setup = max(r[3] for r in results)
    rmse = np.sqrt(sse / truth.size)
    with open(a.log + ".tmp", "w") as f:
        f.write("iteration,subset,seconds,log_likelihood,rmse\n")
        for g in range(a.iterations * S):
            if S == 1:
                ll = f"{loglik[g + 1]:.10e}"
            else:
                ll = f"{loglik:.10e}" if g + 1 == a.iterations * S else ""
            f.write(f"{g // S + 1},{g % S + 1},{seconds[g]:.6f},{ll},{rmse[g]:.8e}\n")
    os.replace(a.log + ".tmp", a.log)
    if a.summary:
        with open(a.summary, "w") as f:
            json.dump({"wall_seconds": wall, "sensitivity_seconds": setup,
                       "iteration_seconds": float(np.sum(seconds)), "subsets": S,
                       "iterations": a.iterations, "processes": len(tasks)}, f, indent=1)
    kind = "MLEM" if S == 1 else f"OSEM, {S} subsets"
    print(f"ASTRA {astra.__version__} '{a.projector}', {kind}, {len(tasks)} processes: "
          f"{np.sum(seconds) / a.iterations:.4f} s per iteration (wall {wall:.1f} s with setup, "
          f"sensitivities {setup:.1f} s); RMSE after {a.iterations}: {rmse[-1]:.4f}, "
          f"best {rmse.min():.4f}; wrote {a.log}")


if __name__ == "__main__":
    main()
