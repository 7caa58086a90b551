"""A peer cross-check of per-view geometry: RTK's parallel geometry
(source-to-detector distance 0) with a tilted axis (out-of-plane angle),
a rolled detector (in-plane angle) and per-view detector offsets, its
Joseph forward projector on a smooth volume, against vkem's forward pass
on the same views given as vectors (taken from RTK's own matrices, so
that the check is of the projectors, not of a hand-made convention)."""

import numpy as np
import pytest
import itk
from itk import RTK as rtk

import vkem

# ITK's SWIG wrappers warn on import about their own types.
pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")


def rtk_views(m, nu, nv, du, dv):
    geometry = rtk.ThreeDCircularProjectionGeometry.New()
    for k in range(m):
        # (SID, SDD = 0: parallel, gantry angle, detector offsets x and y,
        # out-of-plane angle, in-plane angle), angles in degrees.
        geometry.AddProjection(1000.0, 0.0, 360.0 * k / m, 1.5 * np.sin(k), 0.8, 12.0, 4.0)
    vectors = []
    for k in range(m):
        to_world = itk.array_from_matrix(geometry.GetProjectionCoordinatesToFixedSystemMatrix(k))
        rotation = itk.array_from_matrix(geometry.GetRotationMatrix(k))
        ray = -rotation[2, :3]
        u, v = to_world[:3, 0] * du, to_world[:3, 1] * dv
        # The projection image is centred on its origin (below): pixel
        # (nu-1)/2, (nv-1)/2 is at projection coordinates (0, 0).
        centre = to_world[:3, 3]
        assert abs(ray @ u) < 1e-9 and abs(ray @ v) < 1e-9
        vectors.append(np.concatenate([ray, centre, u, v]))
    return geometry, np.array(vectors)


def test_a_tilted_parallel_forward_projection_agrees_with_rtk():
    n, h = 32, 1.0
    m, nu, nv, du, dv = 10, 48, 44, 1.0, 1.0
    z, y, x = np.meshgrid(*([(np.arange(n) - (n - 1) / 2) * h] * 3), indexing="ij")
    volume = np.exp(-((x - 3) ** 2 + (y + 2) ** 2 + (z - 1.5) ** 2) / (2 * 4.0**2))
    volume += 0.6 * np.exp(-((x + 5) ** 2 + (y - 4) ** 2 + (z + 4) ** 2) / (2 * 2.5**2))
    volume = volume.astype(np.float32)
    geometry, vectors = rtk_views(m, nu, nv, du, dv)

    image = itk.image_from_array(volume)
    image.SetSpacing([h] * 3)
    image.SetOrigin([-(n - 1) / 2 * h] * 3)
    stack = itk.image_from_array(np.zeros((m, nv, nu), np.float32))
    stack.SetSpacing([du, dv, 1.0])
    stack.SetOrigin([-(nu - 1) / 2 * du, -(nv - 1) / 2 * dv, 0.0])
    joseph = rtk.JosephForwardProjectionImageFilter[type(stack), type(image)].New()
    joseph.SetInput(0, stack)
    joseph.SetInput(1, image)
    joseph.SetGeometry(geometry)
    joseph.Update()
    theirs = itk.array_from_image(joseph.GetOutput()).astype(np.float64)

    g = vkem.Geometry.from_vectors(vectors, (nu, nv))
    assert "per-view" in repr(g)
    lattice = vkem.Lattice.cc(shape=(n, n, n), spacing=h)
    ours = vkem.Projector(g, lattice, kernel="trilinear", step=0.25 * h).forward(volume)
    ours = ours.astype(np.float64)
    rel = np.linalg.norm(ours - theirs) / np.linalg.norm(theirs)
    # The views as a nominal circular orbit (tilt, roll and offsets
    # dropped) are far off: the check can tell the geometry.
    nominal = vkem.Geometry(list(g.angles), detector=(nu, nv), pixel_size=(du, dv))
    flat = vkem.Projector(nominal, lattice, kernel="trilinear", step=0.25 * h).forward(volume)
    control = np.linalg.norm(flat - theirs) / np.linalg.norm(theirs)
    print(f"relative L2 vkem vs RTK: {rel:.4f}; nominal orbit vs RTK: {control:.4f}")
    assert rel < 0.02, rel
    assert control > 5 * rel, control
    # The vectors come back as they went in.
    assert np.allclose(g.vectors(), vectors)
