"""MLEM with the data model n (A x) + b from Python: vkem.mlem with a
projector's factors and a background equals an f64 NumPy MLEM driven
through the projector's LinearOperator at every iteration."""

import numpy as np
import pytest

import vkem


def problem():
    g = vkem.Geometry(8, detector=(12, 8))
    lat = vkem.Lattice.cc(geometry=g)
    truth = vkem.phantom_volume(lat)
    rng = np.random.default_rng(5)
    n = rng.uniform(0.5, 1.5, g.shape).astype(np.float32)
    n.flat[3::17] = 0.0  # detector gaps
    plain = vkem.Projector(g, lat)
    p = plain.forward(truth)
    b = (0.1 * p.mean() * rng.uniform(0.5, 1.5, g.shape)).astype(np.float32)
    y = (n * p + b).astype(np.float32)
    y.flat[5::23] = 0.0
    return g, lat, n, b, y


def numpy_mlem(A, n, b, y, iterations):
    """MLEM for ybar = n A x + b in f64 (the operator's products in f32)."""
    n64, b64, y64 = (v.ravel().astype(np.float64) for v in (n, b, y))
    s = A.rmatvec(n.ravel()).astype(np.float64)
    x = np.where(s > 0, 1.0, 0.0)
    for _ in range(iterations):
        ybar = n64 * A.matvec(x.astype(np.float32)).astype(np.float64) + b64
        c = np.where((n64 > 0) & (ybar > 1e-30), n64 * y64 / np.where(ybar > 0, ybar, 1), 0.0)
        back = A.rmatvec(c.astype(np.float32)).astype(np.float64)
        x = np.where(s > 0, x * back / np.where(s > 0, s, 1), 0.0)
    return x


def assert_mlem_equals_numpy(p, y, n=None, b=None, iterations=(1, 3), **mlem_args):
    """vkem.mlem of y through projector p equals numpy_mlem through its
    LinearOperator (n = 1 and b = 0 where not given), for each count of
    iterations, to 1e-6."""
    A = p.as_linear_operator()
    n = np.ones(y.shape, np.float32) if n is None else n
    b = np.zeros(y.shape, np.float32) if b is None else b
    shape = p.lattice.shape
    for k in iterations:
        ours, log = vkem.mlem(y, p, iterations=k, **mlem_args)
        want = numpy_mlem(A, n, b, y, k).reshape(shape)
        rel = np.linalg.norm(ours - want) / np.linalg.norm(want)
        assert rel < 1e-6, (k, rel)
    return log


def test_mlem_with_factors_and_background_equals_numpy_in_f64():
    g, lat, n, b, y = problem()
    p = vkem.Projector(g, lat, factors=n)
    A = p.as_linear_operator()
    # The sensitivity is A^T n, the back-projection's own gather of n.
    assert np.array_equal(p.sensitivity(), p.back(n))
    for iterations in (1, 2, 4):
        ours, log = vkem.mlem(y, p, iterations=iterations, background=b)
        want = numpy_mlem(A, n, b, y, iterations).reshape(lat.shape)
        rel = np.linalg.norm(ours - want) / np.linalg.norm(want)
        assert rel < 1e-6, (iterations, rel)
        assert np.all(np.isfinite(np.asarray(log["log_likelihood"])))


def test_bad_factors_and_background_raise_value_error():
    g, lat, n, b, y = problem()
    bad = n.copy()
    bad[0, 0, 0] = -1.0
    with pytest.raises(ValueError, match="factors: value -1"):
        vkem.Projector(g, lat, factors=bad)
    p = vkem.Projector(g, lat, factors=n)
    with pytest.raises(ValueError, match="background"):
        vkem.mlem(y, p, iterations=1, background=b[:4])
    with pytest.raises(ValueError, match="background: value -1"):
        vkem.mlem(y, p, iterations=1, background=-np.ones_like(b))
