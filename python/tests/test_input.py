"""Bad arrays and bad values are refused with ValueError naming the
argument and the problem; float64 is converted with a warning."""

import numpy as np
import pytest

import vkem


@pytest.fixture(scope="module")
def problem():
    g = vkem.Geometry(8, detector=(10, 8))
    return g, vkem.Projector(g, vkem.Lattice.cc(geometry=g))


def test_float64_is_converted_with_a_warning_and_gives_the_float32_result(problem):
    _, p = problem
    x = np.random.default_rng(0).random(p.volume_shape)
    with pytest.warns(UserWarning, match="x: float64 converted to float32"):
        y64 = p.forward(x)
    assert np.array_equal(y64, p.forward(x.astype(np.float32)))


@pytest.mark.parametrize("dtype", [np.int32, np.float16, np.complex64, bool])
def test_other_dtypes_are_refused(problem, dtype):
    _, p = problem
    with pytest.raises(ValueError, match="x: dtype .*expected float32"):
        p.forward(np.ones(p.volume_shape, dtype=dtype))


def test_a_strided_view_is_refused(problem):
    _, p = problem
    big = np.ones((p.volume_shape[0] * 2,) + p.volume_shape[1:], dtype=np.float32)
    with pytest.raises(ValueError, match="not C-contiguous"):
        p.forward(big[::2])
    with pytest.raises(ValueError, match="not C-contiguous"):
        p.back(np.ones(p.projection_shape[::-1], dtype=np.float32).T)


def test_a_wrong_shape_is_refused(problem):
    _, p = problem
    with pytest.raises(ValueError, match=r"x: shape \(3, 3, 3\), expected"):
        p.forward(np.ones((3, 3, 3), dtype=np.float32))
    with pytest.raises(ValueError, match="y: shape"):
        p.back(np.ones(p.volume_shape, dtype=np.float32).ravel())
    with pytest.raises(ValueError, match="expected a NumPy array"):
        p.forward([[1.0]])


def test_nan_and_infinity_are_refused(problem):
    g, p = problem
    x = np.ones(p.volume_shape, dtype=np.float32)
    x[1, 2, 3] = np.nan
    with pytest.raises(ValueError, match="x: 1 values are NaN or infinite"):
        p.forward(x)
    y = np.ones(g.shape, dtype=np.float32)
    y[0, 0, 1] = np.inf
    with pytest.raises(ValueError, match="y: 1 values are NaN or infinite; the first is inf at index 1"):
        vkem.mlem(y, p, iterations=1)


def test_negative_data_are_refused_with_the_cli_message(problem):
    g, p = problem
    y = np.ones(g.shape, dtype=np.float32)
    y[2, 3, 4] = -0.5
    with pytest.raises(ValueError, match=r"negative \(emission data are counts\); the first is -0.5 "
                                         r"at index 194 \(pixel 4, row 3, angle 2\)"):
        vkem.mlem(y, p, iterations=1)
    # A linear operator takes negative vectors: forward and back do.
    assert np.isfinite(p.back(-y)).all()


def test_bad_settings_and_starts_are_refused(problem):
    g, p = problem
    y = np.ones(g.shape, dtype=np.float32)
    with pytest.raises(ValueError, match="iterations = 0"):
        vkem.mlem(y, p, iterations=0)
    with pytest.raises(ValueError, match=r"subsets = 9: must be 1 to the number of angles \(8\)"):
        vkem.mlem(y, p, subsets=9)
    with pytest.raises(ValueError, match="a start value must be positive"):
        vkem.mlem(y, p, initial=-1.0)
    with pytest.raises(ValueError, match="zero everywhere"):
        vkem.mlem(y, p, initial=np.zeros(p.volume_shape, dtype=np.float32))
    with pytest.raises(ValueError, match="no count-matched start"):
        vkem.mlem(0 * y, p, initial="matched")
    with pytest.raises(ValueError, match="region: needs truth"):
        vkem.mlem(y, p, region="shepp-logan-brain")


def test_bad_geometry_and_lattice_values_are_refused():
    with pytest.raises(ValueError, match="a count must be at least 1"):
        vkem.Geometry(0)
    with pytest.raises(ValueError, match="detector"):
        vkem.Geometry(4, detector=(0, 4))
    with pytest.raises(ValueError):
        vkem.Geometry([0.0, float("nan")])
    with pytest.raises(ValueError, match="pixel"):
        vkem.Geometry(4, pixel_size=(-1.0, 1.0))
    with pytest.raises(ValueError, match="give spacing="):
        vkem.Lattice.cc(shape=(4, 4, 4))
    with pytest.raises(ValueError, match="spacing = -1"):
        vkem.Lattice.bcc(shape=(4, 4, 4), spacing=-1.0)
    g = vkem.Geometry(4, detector=(8, 8))
    with pytest.raises(ValueError, match="kernel"):
        vkem.Projector(g, vkem.Lattice.bcc(geometry=g), kernel="trilinear")
    with pytest.raises(ValueError, match="chord model has no step"):
        vkem.Projector(g, vkem.Lattice.cc(geometry=g), model="chord", step=0.01)
