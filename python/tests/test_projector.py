"""The projector pair through the Python API, against independent truth:
the adjoint identity, an ellipsoid's analytic chords computed here in
NumPy, and a dense matrix built column by column for SciPy's lsqr."""

import numpy as np
import pytest

import vkem


def random_pair(projector, seed):
    rng = np.random.default_rng(seed)
    x = rng.random(projector.volume_shape, dtype=np.float32)
    y = rng.random(projector.projection_shape, dtype=np.float32)
    return x, y


def adjoint_mismatch(projector, seed=1):
    x, y = random_pair(projector, seed)
    ax_y = np.dot(projector.forward(x).ravel().astype(np.float64), y.ravel())
    x_by = np.dot(x.ravel().astype(np.float64), projector.back(y).ravel())
    return abs(ax_y - x_by) / abs(ax_y)


@pytest.mark.parametrize(
    "lattice,kernel,model",
    [
        ("cc", "nn", None),
        ("cc", "nn", "sampled"),
        ("cc", "trilinear", None),
        ("bcc", "nn", None),
        ("bcc", "linear-box", None),
    ],
)
def test_matched_pair_is_the_exact_transpose(lattice, kernel, model):
    g = vkem.Geometry(12, detector=(16, 12))
    lat = vkem.Lattice.cc(geometry=g) if lattice == "cc" else vkem.Lattice.bcc(geometry=g)
    p = vkem.Projector(g, lat, kernel=kernel, model=model)
    assert adjoint_mismatch(p) < 1e-5


def test_the_unmatched_pair_fails_the_adjoint_identity():
    # The identity above can fail: the voxel-driven back-projector is not
    # the forward projector's transpose (it misses by 3.6e-4 here, 36
    # times the matched pair's tolerance).
    g = vkem.Geometry(12, detector=(16, 12))
    p = vkem.Projector(g, vkem.Lattice.cc(geometry=g), back="voxel")
    assert adjoint_mismatch(p) > 1e-4


def analytic_chords(geometry, centre, semi_axes, angles):
    """Chord lengths of the ellipsoid through every pixel centre, in NumPy
    (DESIGN section 1: u = x cos t + y sin t, v = z, rays along
    (-sin t, cos t, 0))."""
    nu, nv = geometry.detector
    du, dv = geometry.pixel_size
    ou, ov = geometry.center_offset
    u = (np.arange(nu) - (nu - 1) / 2) * du + ou
    v = (np.arange(nv) - (nv - 1) / 2) * dv + ov
    vv, uu = np.meshgrid(v, u, indexing="ij")
    a = np.asarray(semi_axes)
    out = np.zeros((len(angles), nv, nu))
    for k, t in enumerate(angles):
        e_u = np.array([np.cos(t), np.sin(t), 0.0])
        e_d = np.array([-np.sin(t), np.cos(t), 0.0])
        p0 = uu[..., None] * e_u + np.stack([0 * vv, 0 * vv, vv], axis=-1) - centre
        qa = np.sum((e_d / a) ** 2)
        qb = 2 * np.sum(p0 * e_d / a**2, axis=-1)
        qc = np.sum((p0 / a) ** 2, axis=-1) - 1
        disc = qb**2 - 4 * qa * qc
        out[k] = np.where(disc > 0, np.sqrt(np.maximum(disc, 0)) / qa, 0)
    return out


def test_forward_projection_of_an_ellipsoid_follows_its_analytic_chords():
    angles = np.array([0.3, 1.2, 2.5, 4.0])
    g = vkem.Geometry(angles, detector=(64, 64))
    lat = vkem.Lattice.cc(geometry=g)
    centre = np.array([0.15, -0.1, 0.05])
    semi = np.array([0.5, 0.3, 0.4])
    pos = lat.positions()
    inside = np.sum(((pos - centre) / semi) ** 2, axis=-1) <= 1
    x = inside.astype(np.float32)
    p = vkem.Projector(g, lat)
    y = p.forward(x)
    truth = analytic_chords(g, centre, semi, angles)
    # The voxelised ellipsoid differs from the smooth one by about a cell
    # at its rim: a relative L1 error of a few per cent.
    error = np.abs(y - truth).sum() / truth.sum()
    assert error < 0.03, error
    # The same comparison with the angles mirrored fails: the test sees
    # the orientation, not only the chords' sizes.
    mirrored = analytic_chords(g, centre, semi, -angles)
    assert np.abs(y - mirrored).sum() / mirrored.sum() > 5 * error


def test_sensitivity_is_the_back_projection_of_ones():
    g = vkem.Geometry(8, detector=(12, 10))
    p = vkem.Projector(g, vkem.Lattice.bcc(geometry=g))
    ones = np.ones(p.projection_shape, dtype=np.float32)
    np.testing.assert_allclose(p.sensitivity(), p.back(ones), rtol=1e-6)


def test_linear_operator_solves_a_tiny_least_squares_problem_with_lsqr():
    scipy_linalg = pytest.importorskip("scipy.sparse.linalg")
    g = vkem.Geometry(10, detector=(6, 5))
    lat = vkem.Lattice.cc(shape=(3, 4, 4), spacing=2 / 6)
    p = vkem.Projector(g, lat)
    op = p.as_linear_operator()
    n = len(lat)
    assert op.shape == (np.prod(g.shape), n)
    # The dense matrix, one column per unit volume; its transpose is what
    # rmatvec gives.
    columns = []
    for j in range(n):
        e = np.zeros(n, dtype=np.float32)
        e[j] = 1
        columns.append(op.matvec(e))
    dense = np.stack(columns, axis=1).astype(np.float64)
    r = np.random.default_rng(3).random(dense.shape[0])
    np.testing.assert_allclose(op.rmatvec(r.astype(np.float32)), dense.T @ r, rtol=2e-5, atol=1e-6)
    truth = np.random.default_rng(4).random(n)
    b = dense @ truth
    solution = scipy_linalg.lsqr(op, b, atol=1e-10, btol=1e-10, iter_lim=500)[0]
    expected = np.linalg.lstsq(dense, b, rcond=None)[0]
    np.testing.assert_allclose(solution, expected, rtol=0, atol=1e-3 * np.abs(expected).max())


def test_devices_lists_the_default_device():
    listed = vkem.devices()
    assert listed, "no Vulkan device"
    assert sum(d["default"] for d in listed) == 1
    g = vkem.Geometry(4, detector=(4, 4))
    p = vkem.Projector(g, vkem.Lattice.cc(geometry=g))
    assert p.device == next(d["name"] for d in listed if d["default"])


@pytest.mark.parametrize("subsets", [1, 4])
def test_projections_after_a_reconstruction_are_those_of_a_fresh_projector(subsets):
    # Bit for bit: what ran before changes neither the matrix nor the
    # order of its sums.
    g = vkem.Geometry(12, detector=(16, 12))
    lat = vkem.Lattice.bcc(geometry=g)
    used, fresh = vkem.Projector(g, lat), vkem.Projector(g, lat)
    x, y = random_pair(used, 5)
    vkem.mlem(vkem.phantom_projections(g), used, iterations=1, subsets=subsets, truth=x)
    assert np.array_equal(used.forward(x), fresh.forward(x))
    assert np.array_equal(used.back(y), fresh.back(y))
    assert np.array_equal(used.sensitivity(), fresh.sensitivity())
