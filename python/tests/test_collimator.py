"""The collimator-detector response from Python: Projector(...,
collimator=(sigma0, slope), radius=R) is its own exact transpose, keeps a
point's counts on a wide detector and spreads its projection by sigma(d)^2
at its depth; vkem.mlem with it equals an f64 NumPy MLEM through its
LinearOperator; what it cannot take is refused."""

import numpy as np
import pytest

import vkem

from test_physics import assert_mlem_equals_numpy


def test_the_collimated_pair_is_its_own_transpose_and_spreads_by_sigma():
    g = vkem.Geometry(2, detector=(64, 4))
    lat = vkem.Lattice.cc(geometry=g)
    sigma0, slope, radius = 0.02, 0.1, 2.0
    p = vkem.Projector(g, lat, collimator=(sigma0, slope), radius=radius)
    plain = vkem.Projector(g, lat)
    rng = np.random.default_rng(4)
    x = rng.uniform(0.1, 1.0, lat.shape).astype(np.float32)
    yv = rng.uniform(0.1, 1.0, g.shape).astype(np.float32)
    lhs = float(np.dot(p.forward(x).ravel().astype(np.float64), yv.ravel()))
    rhs = float(np.dot(x.ravel().astype(np.float64), p.back(yv).ravel()))
    assert abs(lhs - rhs) <= 1e-5 * abs(lhs)
    # A point at the centre: depth = radius in every view.
    point = np.zeros(lat.shape, np.float32)
    c = tuple(n // 2 for n in lat.shape)
    point[c] = 1.0
    pos = lat.positions()[c]
    blurred, unblurred = p.forward(point), plain.forward(point)
    pitch = 2.0 / 64
    u = (np.arange(64) - 31.5) * pitch
    for view, theta in enumerate(g.angles):
        depth = radius - (pos[1] * np.cos(theta) - pos[0] * np.sin(theta))
        sigma = np.hypot(sigma0, slope * depth)
        def variance(proj):
            w = proj[view].sum(axis=0)
            mean = (w * u).sum() / w.sum()
            return (w * (u - mean) ** 2).sum() / w.sum()
        grown = np.sqrt(variance(blurred) - variance(unblurred))
        assert abs(grown - sigma) <= 0.02 * sigma, (view, grown, sigma)


def test_mlem_with_the_response_equals_numpy_in_f64():
    g = vkem.Geometry(6, detector=(12, 8))
    lat = vkem.Lattice.cc(geometry=g)
    p = vkem.Projector(g, lat, collimator=(0.05, 0.08), radius=[1.8, 1.9, 2.0, 2.1, 2.0, 1.9])
    assert_mlem_equals_numpy(p, p.forward(vkem.phantom_volume(lat)))


def test_what_it_cannot_take_is_refused():
    g = vkem.Geometry(4, detector=(12, 8))
    lat = vkem.Lattice.cc(geometry=g)
    with pytest.raises(ValueError, match="needs radius"):
        vkem.Projector(g, lat, collimator=(0.05, 0.08))
    with pytest.raises(ValueError, match="cuts"):
        vkem.Projector(g, lat, collimator=(0.05, 0.08), radius=0.5)
    with pytest.raises(ValueError, match="radii for 4 angles"):
        vkem.Projector(g, lat, collimator=(0.05, 0.08), radius=[2.0, 2.0])
    with pytest.raises(ValueError, match="non-negative"):
        vkem.Projector(g, lat, collimator=(-0.05, 0.08), radius=2.0)
