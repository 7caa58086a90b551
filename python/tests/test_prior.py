"""The device's prior pass (value and gradient, the one MAP reconstruction
runs) against an independent NumPy implementation: neighbours found by
brute force over every pair of lattice points from their world positions
(CC: within sqrt 3 h, BCC: within a), weights d_min / d, the potentials
written from their definitions (quadratic; the relative difference prior
of Nuyts et al. 2002), in float64."""

import numpy as np
import pytest

import vkem


def numpy_prior(positions, x, kind, gamma, epsilon, reach):
    p = positions.reshape(-1, 3)
    v = x.ravel().astype(np.float64)
    d = np.sqrt(((p[:, None, :] - p[None, :, :]) ** 2).sum(-1))
    near = (d > 0) & (d <= reach * (1 + 1e-9))
    d_min = d[near].min()
    w = np.where(near, d_min / np.where(near, d, 1.0), 0.0)
    a, b = v[:, None], v[None, :]
    diff = a - b
    if kind == "quadratic":
        phi = 0.5 * diff**2
        slope = diff
    else:
        den = a + b + gamma * np.abs(diff) + epsilon
        safe = np.where(den > 0, den, 1.0)
        phi = np.where((diff != 0) & (den > 0), diff**2 / safe, 0.0)
        # d/da of (a - b)^2 / (a + b + gamma |a - b| + epsilon).
        slope = np.where(
            (diff != 0) & (den > 0),
            (2 * diff * safe - diff**2 * (1 + gamma * np.sign(diff))) / safe**2,
            0.0,
        )
    value = 0.5 * (w * phi).sum()
    gradient = (w * slope).sum(axis=1)
    return value, gradient.reshape(x.shape)


@pytest.mark.parametrize("lattice", ["cc", "bcc"])
@pytest.mark.parametrize(
    "kind,gamma,epsilon", [("quadratic", 0.0, 0.0), ("rdp", 2.0, 0.0), ("rdp", 0.5, 0.05)]
)
def test_the_device_prior_equals_numpy(lattice, kind, gamma, epsilon):
    g = vkem.Geometry(4, detector=(6, 6))
    lat = (
        vkem.Lattice.cc(shape=(6, 6, 6), spacing=0.3)
        if lattice == "cc"
        else vkem.Lattice.bcc(shape=(10, 5, 5), spacing=0.4)
    )
    projector = vkem.Projector(g, lat)
    rng = np.random.default_rng(7)
    x = rng.random(projector.volume_shape).astype(np.float32)
    # Zeros and equal neighbours, where the relative difference's terms vanish.
    x.ravel()[::17] = 0.0
    x.ravel()[1::23] = x.ravel()[2::23][: len(x.ravel()[1::23])]
    value, gradient = projector.prior(x, kind=kind, gamma=gamma, epsilon=epsilon)
    reach = np.sqrt(3) * lat.spacing if lattice == "cc" else lat.spacing
    expect_value, expect_gradient = numpy_prior(
        lat.positions(), x, kind, gamma, epsilon, reach
    )
    assert abs(value - expect_value) <= 1e-5 * abs(expect_value)
    scale = np.abs(expect_gradient).max()
    assert np.abs(gradient - expect_gradient).max() <= 1e-5 * scale
    # Not a constant answer: the gradient varies over the volume.
    assert np.std(expect_gradient) > 0.1 * scale


def test_a_bad_prior_kind_is_refused():
    g = vkem.Geometry(4, detector=(6, 6))
    projector = vkem.Projector(g, vkem.Lattice.cc(shape=(4, 4, 4), spacing=0.5))
    x = np.ones(projector.volume_shape, dtype=np.float32)
    with pytest.raises(ValueError, match="prior kind"):
        projector.prior(x, kind="tv")
    with pytest.raises(ValueError, match="gamma"):
        projector.prior(x, kind="rdp", gamma=-1.0)
