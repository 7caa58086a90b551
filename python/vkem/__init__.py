"""vkem: MLEM emission tomography on CC and BCC lattices, on Vulkan.

The projector pair and the reconstructions of the ``vkem`` engine on
NumPy arrays::

    import numpy as np, vkem
    g = vkem.Geometry(64, detector=(64, 64))          # 64 angles over 360 degrees
    p = vkem.Projector(g, vkem.Lattice.cc(geometry=g))
    y = vkem.phantom_projections(g)                    # exact line integrals
    x, log = vkem.mlem(y, p, iterations=20)

and the reconstruction from files, as ``vkem reconstruct`` runs it::

    vkem.reconstruct("scan", "out.nii.gz", lattice="bcc", iterations=20)

Conventions (the engine's, DESIGN section 1): volumes are ``(nz, ny, nx)``
float32 arrays, x fastest (BCC in its interleaved storage); projections
are ``(angles, rows, columns)``; angles are radians, ray direction
``(-sin t, cos t, 0)`` and detector axis ``u = x cos t + y sin t``.
float64 input is converted to float32 with a warning; other dtypes,
strided views, wrong shapes and NaN raise ``ValueError``. Device faults
raise ``RuntimeError``. The GIL is released while the device works;
Ctrl-C stops a reconstruction between submits (``KeyboardInterrupt``).
"""

from __future__ import annotations

import numpy as np

import json
import os

from . import _vkem
from ._vkem import (
    Geometry,
    Lattice,
    devices,
    phantom_projections,
    phantom_volume,
    read,
    validation_errors,
    write,
)

__all__ = [
    "Geometry",
    "Lattice",
    "Projector",
    "mlem",
    "reconstruct",
    "plan",
    "devices",
    "read",
    "write",
    "phantom_volume",
    "phantom_projections",
    "validation_errors",
]


class Projector(_vkem.Projector):
    """A projector pair on one Vulkan device.

    ``Projector(geometry, lattice, kernel="nn", back="matched",
    rays_per_pixel=1, device=None, model=None, step=None, factors=None)``;
    the defaults are those of ``vkem reconstruct``. ``factors``: MLEM's
    per-ray n (0 where a ray is not measured); ``sensitivity()`` is then
    ``A^T n``. ``forward(x)`` is ``A x``,
    ``back(y)`` is ``B y`` (``A^T y`` for ``back="matched"``, exactly),
    ``sensitivity()`` is ``B 1``.
    """

    def as_linear_operator(self):
        """The pair as a ``scipy.sparse.linalg.LinearOperator`` on flat
        float32 vectors: ``matvec`` is ``forward``, ``rmatvec`` is
        ``back`` (the exact transpose for ``back="matched"``)."""
        from scipy.sparse.linalg import LinearOperator

        vshape = self.volume_shape
        pshape = self.projection_shape
        n = int(np.prod(vshape))
        m = int(np.prod(pshape))

        def matvec(v):
            v = np.ascontiguousarray(np.reshape(v, vshape), dtype=np.float32)
            return self.forward(v).ravel()

        def rmatvec(u):
            u = np.ascontiguousarray(np.reshape(u, pshape), dtype=np.float32)
            return self.back(u).ravel()

        return LinearOperator((m, n), matvec=matvec, rmatvec=rmatvec, dtype=np.float32)


def mlem(
    y,
    projector: Projector,
    iterations: int = 20,
    subsets: int = 1,
    truth=None,
    callback=None,
    initial=1.0,
    region=None,
    iterations_per_submit: int = 8,
    background=None,
    log_likelihood: str = "final",
):
    """MLEM (OSEM with ``subsets`` > 1) as ``vkem reconstruct`` runs it,
    with its defaults: 20 iterations from a constant 1.

    ``y``: the measured projections, ``(angles, rows, columns)``,
    non-negative. ``initial``: a positive number, ``"matched"`` (the
    constant whose projection has the data's counts) or a start volume.
    ``truth`` (a volume) adds RMSE and PSNR per iteration to the log;
    ``region`` (a mask volume, non-zero inside, or
    ``"shepp-logan-brain"``) its variance. ``callback(done, total)`` is
    called after every submit of ``iterations_per_submit`` iterations; an
    exception it raises stops the reconstruction and propagates.
    ``background`` (a projection array, finite, non-negative) is the
    additive b of the data model ``n (A x) + b`` (the projector's
    ``factors`` are its n): the correction is ``n y / (n A x + b)``.
    ``log_likelihood``: with subsets, ``"final"`` computes the
    log-likelihood of the whole data for the last estimate only, ``"each"``
    after every full iteration too (a projection of every angle more per
    iteration); MLEM logs every iteration's either way.

    Returns ``(volume, log)``: the log has one entry per sub-iteration,
    the columns of the CLI's ``.log.csv`` as a dict of arrays (NaN where
    the CSV is empty), or a pandas DataFrame when pandas is installed.
    """
    if not isinstance(projector, _vkem.Projector):
        raise ValueError(f"projector: expected a vkem.Projector, got {type(projector).__name__}")
    for name, value in (("iterations", iterations), ("subsets", subsets),
                        ("iterations_per_submit", iterations_per_submit)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
            raise ValueError(f"{name} = {value!r}: must be a whole number, at least 1")
    if isinstance(initial, bool):
        raise ValueError("initial: expected a number, \"matched\" or a volume, got a bool")
    volume, columns, rows = projector._mlem(
        y,
        int(iterations),
        int(subsets),
        initial,
        truth,
        region,
        callback,
        int(iterations_per_submit),
        background,
        log_likelihood,
    )
    table = np.asarray(rows, dtype=np.float64).reshape(len(rows), len(columns))
    log = {name: table[:, k] for k, name in enumerate(columns)}
    try:
        import pandas
    except ImportError:
        return volume, log
    return volume, pandas.DataFrame(log)


def reconstruct(projections, output, *, overwrite=False, log=None, device=None, **options):
    """Reconstructs a projection file into ``output`` exactly as ``vkem
    reconstruct PROJECTIONS -o OUTPUT`` does, writing the same files (the
    volume, its sidecar with the run's record, the iteration log, a
    viewer's copy where the name asks for one).

    ``options`` are the CLI's flags by name, ``_`` for ``-``, with its
    defaults: ``lattice="bcc"``, ``iterations=30``, ``subsets=8``,
    ``forward="trilinear"``, ``no_skip_zero=True``, ``shape=(64, 64, 64)``,
    ``angles=400`` (a count) or a list of degrees, ``center_offset="auto"``,
    ``export=["nii"]``, ``truth="phantom"``, and so on (``vkem reconstruct
    --help`` lists them). An unknown name or a value of the wrong type
    raises ``ValueError`` naming it; an existing output is kept, raising
    ``FileExistsError``, unless ``overwrite``. ``log``: the iteration
    log's path (default ``OUTPUT.log.csv``); ``device``: an index or part
    of a name (``vkem.devices()``).

    Returns a dict: ``iterations``, ``device_seconds``, ``log_likelihood``.
    """
    text = _options_text(options)
    log = None if log is None else os.fspath(log)
    return _vkem.reconstruct_file(
        os.fspath(projections), os.fspath(output), text, bool(overwrite), log, device
    )


def plan(projections, *, device=None, **options):
    """The memory plan of ``vkem reconstruct PROJECTIONS --plan`` with the
    same ``options`` as :func:`reconstruct`: every resource the run would
    allocate with its device memory (the driver's own requirements),
    against the device's heap and limits. Nothing is allocated or written;
    vkem's files are planned from their sidecar alone.

    Returns a dict: ``fits``, ``error`` (the message a run would refuse
    with, or None), ``total_bytes``, ``usable_bytes`` (the heap, or
    ``max_device_memory`` where smaller), ``heap_bytes``, ``device``,
    ``markdown`` (the CLI's table) and ``resources``, a list of dicts
    (``name``, ``holds``, ``kind``, ``extent``, ``bytes``, ``device_bytes``,
    ``used``, ``exceeds``).
    """
    return _vkem.plan_file(os.fspath(projections), _options_text(options), device)


def _options_text(options):
    """Keyword options as the JSON text the request is read from."""
    def plain(value):
        if isinstance(value, os.PathLike):
            return os.fspath(value)
        if isinstance(value, (tuple, list)):
            return [plain(v) for v in value]
        if isinstance(value, np.generic):
            return value.item()
        return value

    return json.dumps({k: plain(v) for k, v in options.items()})
