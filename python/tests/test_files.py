"""vkem.read and vkem.write in every format vkem knows; nothing is
overwritten unless asked."""

import numpy as np
import pytest

import vkem


@pytest.mark.parametrize("name", ["v", "v.tif", "v.slices", "v.exr", "v.nii", "v.nii.gz", "v.mha", "v.mhd"])
def test_a_cc_volume_round_trips(tmp_path, name):
    lat = vkem.Lattice.cc(shape=(5, 6, 7), spacing=0.25)
    x = np.random.default_rng(1).random(lat.shape, dtype=np.float32)
    written = vkem.write(tmp_path / name, x, {"lattice": lat})
    assert all(p.exists() for p in written)
    back, meta = vkem.read(tmp_path / name)
    assert meta["kind"] == "volume"
    assert meta["lattice"].shape == lat.shape and meta["lattice"].kind == "cc"
    assert meta["lattice"].spacing == pytest.approx(0.25)
    np.testing.assert_allclose(meta["lattice"].origin, lat.origin, atol=1e-6)
    assert np.array_equal(back, x)


def test_a_bcc_volume_and_projections_round_trip_in_vkem_files(tmp_path):
    g = vkem.Geometry(6, detector=(8, 4), center_offset=(0.1, 0.0))
    lat = vkem.Lattice.bcc(geometry=g)
    x = np.random.default_rng(2).random(lat.shape, dtype=np.float32)
    vkem.write(tmp_path / "b", x, lat)
    back, meta = vkem.read(tmp_path / "b.json")
    assert meta["lattice"].kind == "bcc" and np.array_equal(back, x)
    y = np.random.default_rng(3).random(g.shape, dtype=np.float32)
    vkem.write(tmp_path / "p.tif", y, {"geometry": g})
    yb, meta = vkem.read(tmp_path / "p.tif")
    assert meta["kind"] == "projections" and np.array_equal(yb, y)
    assert meta["geometry"].center_offset == (0.1, 0.0)
    np.testing.assert_array_equal(meta["geometry"].angles, g.angles)


def test_an_existing_file_is_kept_unless_overwrite(tmp_path):
    lat = vkem.Lattice.cc(shape=(2, 2, 2), spacing=1.0)
    x = np.ones(lat.shape, dtype=np.float32)
    vkem.write(tmp_path / "v", x, lat)
    with pytest.raises(FileExistsError, match="v.raw exists; pass overwrite=True"):
        vkem.write(tmp_path / "v", 2 * x, lat)
    assert np.array_equal(vkem.read(tmp_path / "v")[0], x)
    vkem.write(tmp_path / "v", 2 * x, lat, overwrite=True)
    assert np.array_equal(vkem.read(tmp_path / "v")[0], 2 * x)


def test_bad_files_and_metadata_raise_value_error(tmp_path):
    # The exception follows the failure's kind: a missing file is the file
    # system's (FileNotFoundError, an OSError), a bad one the input's.
    with pytest.raises(FileNotFoundError, match="cannot read"):
        vkem.read(tmp_path / "missing")
    (tmp_path / "bad.json").write_text("{")
    with pytest.raises(ValueError, match="not valid JSON"):
        vkem.read(tmp_path / "bad.json")
    with pytest.raises(ValueError, match="meta: expected a Lattice"):
        vkem.write(tmp_path / "x", np.ones((2, 2, 2), dtype=np.float32), {"spacing": 1})
    g = vkem.Geometry(2, detector=(2, 2))
    with pytest.raises(ValueError, match="viewer formats hold volumes"):
        vkem.write(tmp_path / "p.nii", np.ones(g.shape, dtype=np.float32), g)
