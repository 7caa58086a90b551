"""Attenuation inside the pair from Python: Projector(..., attenuation=mu)
is A_mu and its exact transpose; a point in uniform mu is seen through
exp(-mu l); a map on a grid of its own is resampled; vkem.mlem with every
term equals an f64 NumPy MLEM through the attenuated LinearOperator."""

import numpy as np
import pytest

import vkem

from test_physics import numpy_mlem


def problem():
    g = vkem.Geometry(8, detector=(12, 8))
    lat = vkem.Lattice.cc(geometry=g)
    z, y, x = np.meshgrid(*(np.arange(n) for n in lat.shape), indexing="ij")
    # A disc of mu = 1.5 (water at 140 keV for a 20 cm box) in air.
    c = (np.array(lat.shape) - 1) / 2
    mu = np.where((x - c[2]) ** 2 + (y - c[1]) ** 2 <= (0.35 * lat.shape[2]) ** 2, 1.5, 0.0)
    return g, lat, mu.astype(np.float32)


def test_the_attenuated_pair_is_its_own_transpose_and_attenuates():
    g, lat, mu = problem()
    p = vkem.Projector(g, lat, attenuation=mu)
    plain = vkem.Projector(g, lat)
    rng = np.random.default_rng(2)
    x = rng.uniform(0.1, 1.0, lat.shape).astype(np.float32)
    yv = rng.uniform(0.1, 1.0, g.shape).astype(np.float32)
    lhs = float(np.dot(p.forward(x).ravel().astype(np.float64), yv.ravel()))
    rhs = float(np.dot(x.ravel().astype(np.float64), p.back(yv).ravel()))
    assert abs(lhs - rhs) <= 1e-5 * abs(lhs)
    # Attenuation only takes: every ray sees at most its plain value.
    a, b = p.forward(x), plain.forward(x)
    assert np.all(a <= b * (1 + 1e-6)) and a.sum() < 0.8 * b.sum()


def test_a_point_in_uniform_mu_is_seen_through_exp_minus_mu_l():
    g = vkem.Geometry(4, detector=(16, 4))
    lat = vkem.Lattice.cc(geometry=g)
    mu = np.full(lat.shape, 0.8, np.float32)
    point = np.zeros(lat.shape, np.float32)
    k, j, i = lat.shape[0] // 2, lat.shape[1] // 2 + 1, lat.shape[2] // 2 - 2
    point[k, j, i] = 1.0
    seen = vkem.Projector(g, lat, attenuation=mu).forward(point)
    plain = vkem.Projector(g, lat).forward(point)
    lo = -lat.spacing / 2 + np.array(lat.origin)
    hi = lo + lat.spacing * np.array(lat.shape[::-1])
    pos = np.array(lat.origin) + lat.spacing * np.array([i, j, k])
    for view, theta in enumerate(g.angles):
        d = np.array([-np.sin(theta), np.cos(theta)])
        exit = min((hi[c] - pos[c]) / d[c] if d[c] > 0 else (lo[c] - pos[c]) / d[c]
                   for c in range(2) if abs(d[c]) > 1e-12)
        ratio = seen[view].sum() / plain[view].sum()
        # The march decides the box's side within a step (half a pixel).
        assert abs(np.log(ratio) + 0.8 * exit) <= 0.8 * g.pixel_size[0] / 2 + 1e-5, view


def test_a_map_on_its_own_grid_is_resampled_onto_the_lattice():
    g, lat, mu = problem()
    # The same map on the lattice's own grid, given as (array, Lattice).
    on = vkem.Projector(g, lat, attenuation=mu).forward(np.ones(lat.shape, np.float32))
    own = vkem.Projector(g, lat, attenuation=(mu, lat)).forward(np.ones(lat.shape, np.float32))
    assert np.array_equal(on, own)
    # A coarse grid of ones over the whole box is 1 at every lattice point.
    coarse = vkem.Lattice.cc(shape=(4, 4, 4), spacing=0.5)
    ones = np.ones(lat.shape, np.float32)
    resampled = vkem.Projector(g, lat, attenuation=(np.ones((4, 4, 4), np.float32), coarse))
    assert np.array_equal(resampled.forward(ones), vkem.Projector(g, lat, attenuation=ones).forward(ones))
    bad = mu.copy()
    bad[1, 2, 3] = -1.0
    with pytest.raises(ValueError, match="attenuation: value -1"):
        vkem.Projector(g, lat, attenuation=bad)


def test_mlem_with_every_term_equals_numpy_in_f64():
    g, lat, mu = problem()
    rng = np.random.default_rng(8)
    n = rng.uniform(0.5, 1.5, g.shape).astype(np.float32)
    n.flat[2::19] = 0.0
    p = vkem.Projector(g, lat, factors=n, attenuation=mu)
    A = p.as_linear_operator()
    truth = vkem.phantom_volume(lat)
    ybar = p.forward(truth)
    b = (0.1 * ybar.mean() * rng.uniform(0.5, 1.5, g.shape)).astype(np.float32)
    y = (n * ybar + b).astype(np.float32)
    for iterations in (1, 3):
        ours, _ = vkem.mlem(y, p, iterations=iterations, background=b)
        want = numpy_mlem(A, n, b, y, iterations).reshape(lat.shape)
        rel = np.linalg.norm(ours - want) / np.linalg.norm(want)
        assert rel < 1e-6, (iterations, rel)
