"""Interfile as STIR reads it: SPECT projections (.hs) written by vkem give
the reconstruction vkem's own files give (to float rounding: the angles
pass through degrees), and a volume written as .hv reads back as the
native one."""

import os
import subprocess

import numpy as np
import pytest

import vkem


def run_vkem(*args):
    done = subprocess.run(
        [os.environ.get("VKEM_BIN", "vkem"), *map(str, args)], capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr
    return done


def test_stir_projections_and_volumes_round_trip(tmp_path):
    run_vkem("simulate", "-o", tmp_path / "proj", "--detector", "12,8", "--angles", "10")
    y, meta = vkem.read(str(tmp_path / "proj"))
    written = vkem.write(str(tmp_path / "proj.hs"), y, meta)
    assert [os.path.basename(p) for p in written] == ["proj.hs", "proj.s"]
    assert "radii" not in meta
    y2, meta2 = vkem.read(str(tmp_path / "proj.hs"))
    assert np.array_equal(y, y2)
    assert np.allclose(meta2["geometry"].angles, meta["geometry"].angles, atol=1e-12)
    for source, out in ((tmp_path / "proj", "a"), (tmp_path / "proj.hs", "b")):
        run_vkem("reconstruct", source, "-o", tmp_path / f"{out}.hv", "--iterations", "3",
                 "--validate")
    a, _ = vkem.read(str(tmp_path / "a"))
    b, _ = vkem.read(str(tmp_path / "b"))
    # The angles pass through degrees in the header: equal to 1e-12 rad,
    # so the volumes agree to float rounding.
    assert np.allclose(a, b, rtol=1e-5, atol=1e-6)
    hv, m = vkem.read(str(tmp_path / "a.hv"))
    assert np.array_equal(hv, a)
    assert "name of data file := a.raw" in (tmp_path / "a.hv").read_text()


def test_geometry_from_vectors_is_the_geometry_and_astras_convention_is_taken():
    g = vkem.Geometry(9, detector=(10, 6), pixel_size=(0.2, 0.3), center_offset=(0.04, -0.1))
    v = g.vectors()
    assert v.shape == (9, 12)
    back = vkem.Geometry.from_vectors(v, detector=(10, 6))
    assert np.allclose(back.angles, g.angles, atol=1e-14)
    assert np.allclose(back.pixel_size, g.pixel_size) and np.allclose(back.center_offset, g.center_offset)
    # ASTRA's parallel3d -> parallel3d_vec: ray (sin t, -cos t, 0), u (cos t, sin t, 0) du,
    # v (0, 0, dv), centre 0: taken at ASTRA's t.
    t = np.linspace(0, np.pi, 7, endpoint=False)
    astra = np.stack([np.sin(t), -np.cos(t), 0 * t, 0 * t, 0 * t, 0 * t,
                      0.5 * np.cos(t), 0.5 * np.sin(t), 0 * t, 0 * t, 0 * t, 0.5 + 0 * t], axis=1)
    a = vkem.Geometry.from_vectors(astra, detector=(8, 8))
    assert np.allclose(a.angles, t, atol=1e-14) and a.pixel_size == (0.5, 0.5)
    shifted = astra.copy()
    shifted[2, 3:6] += 0.25 * shifted[2, 6:9]
    # A per-view shift keeps its views: the projector runs them as they are.
    per_view = vkem.Geometry.from_vectors(shifted, detector=(8, 8))
    assert "per-view" in repr(per_view)
    assert np.allclose(per_view.vectors(), shifted)
    lat = vkem.Lattice.cc(geometry=per_view)
    ones = np.ones(lat.shape, np.float32)
    z, y, x = np.meshgrid(*(np.arange(n) - (n - 1) / 2 for n in lat.shape), indexing="ij")
    blob = np.exp(-(x**2 + (y - 1) ** 2 + z**2) / 4).astype(np.float32)
    kind = dict(kernel="trilinear", step=0.05)
    moved = vkem.Projector(per_view, lat, **kind).forward(blob)
    still = vkem.Projector(a, lat, **kind).forward(blob)
    # View 2 moved by half a pixel; the others are the orbit's rays (on
    # another sample grid along them: the per-view grid covers the box
    # seen from any direction).
    peak = still.max()
    assert np.abs(moved[2] - still[2]).max() > 0.1 * peak
    assert np.abs(np.delete(moved, 2, 0) - np.delete(still, 2, 0)).max() < 0.01 * peak
    with pytest.raises(ValueError, match=r"per-view geometry runs without attenuation"):
        vkem.Projector(per_view, lat, attenuation=ones).forward(ones)
    with pytest.raises(ValueError, match=r"chord model"):
        vkem.Projector(per_view, lat, model="chord")
    with pytest.raises(ValueError, match=r"vectors\[0\]: 3 numbers"):
        vkem.Geometry.from_vectors([[1, 2, 3]], detector=(8, 8))


def test_read_gives_the_orbits_radii_where_the_file_has_them(tmp_path):
    run_vkem("simulate", "-o", tmp_path / "spect", "--detector", "8,4", "--angles", "6",
             "--collimator", "0.01,0.02", "--radius", "1.5")
    _, meta = vkem.read(str(tmp_path / "spect"))
    assert meta["radii"] == [1.5] * 6
