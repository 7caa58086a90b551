"""The image-space PSF from Python: Projector(..., psf=FWHM) is A C and its
exact transpose C A^T, where C, computed here in NumPy from its definition
(the lattice's Gaussian cut at 4 sigma and at the edge, normalised to 1 far
from it, plus the diagonal that gives back what the edge cut), keeps sums;
vkem.mlem with it equals an f64 NumPy MLEM through its LinearOperator;
widths it cannot take are refused."""

import numpy as np
import pytest

import vkem

from test_physics import assert_mlem_equals_numpy


def problem():
    g = vkem.Geometry(8, detector=(12, 8))
    lat = vkem.Lattice.cc(geometry=g)
    return g, lat


def numpy_psf(x, fwhm, spacing):
    """C x on CC in f64: per axis the sampled Gaussian, radius ceil(4 sigma)
    spacings, normalised over the whole axis, zero beyond the lattice; then
    the deficit 1 - (row sum of K) kept at each point."""
    sigma = fwhm / (2 * np.sqrt(2 * np.log(2))) / spacing
    r = max(1, int(np.ceil(4 * sigma)))
    w = np.exp(-0.5 * (np.arange(-r, r + 1) / sigma) ** 2)
    w /= w.sum()
    out = x.astype(np.float64)
    rows = np.ones_like(out)
    for axis in range(3):
        n = out.shape[axis]
        # The 1D matrix on this axis, cut at the edges.
        m = np.zeros((n, n))
        for i in range(n):
            for d in range(-r, r + 1):
                if 0 <= i + d < n:
                    m[i, i + d] = w[d + r]
        out = np.moveaxis(np.tensordot(m, np.moveaxis(out, axis, 0), axes=1), 0, axis)
        shape = [1, 1, 1]
        shape[axis] = n
        rows = rows * m.sum(axis=1).reshape(shape)
    return out + np.maximum(1 - rows, 0) * x


def test_the_blurred_pair_is_a_c_and_its_transpose():
    g, lat = problem()
    fwhm = 2.0 * lat.spacing
    p = vkem.Projector(g, lat, psf=fwhm)
    plain = vkem.Projector(g, lat)
    rng = np.random.default_rng(3)
    x = rng.uniform(0.1, 1.0, lat.shape).astype(np.float32)
    yv = rng.uniform(0.1, 1.0, g.shape).astype(np.float32)
    blurred = numpy_psf(x, fwhm, lat.spacing)
    # C keeps the total.
    assert abs(blurred.sum() - x.sum(dtype=np.float64)) <= 1e-9 * x.sum()
    want = plain.forward(blurred.astype(np.float32))
    assert np.linalg.norm(p.forward(x) - want) <= 2e-6 * np.linalg.norm(want)
    back = numpy_psf(plain.back(yv), fwhm, lat.spacing)
    assert np.linalg.norm(p.back(yv) - back) <= 2e-6 * np.linalg.norm(back)
    lhs = float(np.dot(p.forward(x).ravel().astype(np.float64), yv.ravel()))
    rhs = float(np.dot(x.ravel().astype(np.float64), p.back(yv).ravel()))
    assert abs(lhs - rhs) <= 1e-5 * abs(lhs)


def test_mlem_with_the_psf_equals_numpy_in_f64():
    g, lat = problem()
    p = vkem.Projector(g, lat, psf=1.5 * lat.spacing)
    assert_mlem_equals_numpy(p, p.forward(vkem.phantom_volume(lat)))


def test_widths_it_cannot_take_are_refused():
    g, lat = problem()
    # 0 blurs nothing: the plain pair.
    plain, zero = vkem.Projector(g, lat), vkem.Projector(g, lat, psf=0.0)
    x = np.ones(lat.shape, np.float32)
    assert np.array_equal(plain.forward(x), zero.forward(x))
    for fwhm, says in ((-1.0, "positive"), (float("nan"), "positive"), (100.0, "limit of 16")):
        with pytest.raises(ValueError, match=says):
            vkem.Projector(g, lat, psf=fwhm)
    with pytest.raises(ValueError, match="prefilter"):
        vkem.Projector(g, lat, kernel="cubic-prefiltered", psf=lat.spacing)
