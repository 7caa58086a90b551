"""vkem.reconstruct: the CLI's request from Python's keywords, writing the
CLI's files bit for bit; bad keywords and existing outputs as the CLI
refuses them."""

import subprocess

import numpy as np
import pytest

import vkem
from test_mlem import small_problem, vkem_binary


def scan(tmp_path):
    g, y = small_problem()
    data = tmp_path / "scan"
    vkem.write(data, y, g)
    return data


def test_reconstruct_writes_the_clis_volume_and_viewer_file_bit_for_bit(tmp_path):
    data = scan(tmp_path)
    cli = tmp_path / "cli.nii"
    subprocess.run(
        [vkem_binary(), "reconstruct", str(data), "-o", str(cli), "--lattice", "bcc",
         "--iterations", "3", "--subsets", "2", "--initial", "matched",
         "--pixel-size", "1", "--validate"],
        check=True,
        capture_output=True,
    )
    ours = tmp_path / "ours.nii"
    result = vkem.reconstruct(data, ours, lattice="bcc", iterations=3, subsets=2,
                              initial="matched", pixel_size=1.0)
    assert result["iterations"] == 3 and np.isfinite(result["log_likelihood"])
    for suffix in (".raw", ".nii"):
        a = (tmp_path / ("cli" + suffix)).read_bytes()
        b = (tmp_path / ("ours" + suffix)).read_bytes()
        assert a == b, suffix
    assert (tmp_path / "ours.log.csv").exists()
    volume, meta = vkem.read(ours.with_suffix(".json"))
    assert meta["lattice"].kind == "bcc" and volume.shape == meta["lattice"].shape


def test_slabs_give_the_whole_problems_volume_bit_for_bit(tmp_path):
    data = scan(tmp_path)
    whole = vkem.reconstruct(data, tmp_path / "whole", lattice="bcc", iterations=2,
                             pixel_size=1.0, slabs=1)
    split = vkem.reconstruct(data, tmp_path / "split", lattice="bcc", iterations=2,
                             pixel_size=1.0, slabs=2)
    assert whole["iterations"] == split["iterations"] == 2
    a = (tmp_path / "whole.raw").read_bytes()
    b = (tmp_path / "split.raw").read_bytes()
    assert a == b
    with pytest.raises(ValueError, match="slabs"):
        vkem.reconstruct(data, tmp_path / "bad", slabs=0)


def test_bad_keywords_and_existing_outputs_are_refused_naming_them(tmp_path):
    data = scan(tmp_path)
    out = tmp_path / "v"
    with pytest.raises(ValueError, match='unknown option "iteratons"'):
        vkem.reconstruct(data, out, iteratons=3)
    with pytest.raises(ValueError, match='option "iterations"'):
        vkem.reconstruct(data, out, iterations=2.5)
    with pytest.raises(ValueError, match='"validate" is not an option here'):
        vkem.reconstruct(data, out, validate=True)
    assert not list(tmp_path.glob("v*")), "nothing written for a refused request"
    vkem.reconstruct(data, out, iterations=1)
    first = (tmp_path / "v.raw").read_bytes()
    with pytest.raises(FileExistsError, match="pass overwrite=True"):
        vkem.reconstruct(data, out, iterations=2)
    assert (tmp_path / "v.raw").read_bytes() == first
    vkem.reconstruct(data, out, iterations=2, overwrite=True)
    assert (tmp_path / "v.raw").read_bytes() != first


def test_plan_lists_the_resources_and_refuses_a_small_budget(tmp_path):
    data = scan(tmp_path)
    p = vkem.plan(data, lattice="cc", pixel_size=1)
    assert p["fits"] and p["error"] is None
    assert p["total_bytes"] == sum(r["device_bytes"] for r in p["resources"])
    volume = next(r for r in p["resources"] if r["name"] == "Volume")
    assert volume["kind"] == "image" and volume["device_bytes"] >= volume["bytes"]
    assert "# Memory plan" in p["markdown"]
    assert p["slabs"] is None
    # One byte short: split into slabs (the default), or refused whole.
    split = vkem.plan(data, lattice="cc", pixel_size=1,
                      max_device_memory=p["total_bytes"] - 1)
    assert split["fits"] and split["slabs"]["slabs"] >= 2
    assert split["total_bytes"] < p["total_bytes"]
    assert split["slabs"]["window_slices"] < split["slabs"]["slices"]
    small = vkem.plan(data, lattice="cc", pixel_size=1, slabs=1,
                      max_device_memory=p["total_bytes"] - 1)
    assert not small["fits"] and "beyond --max-device-memory" in small["error"]
    assert small["slabs"] is None
    with pytest.raises(ValueError, match='"plan": a plan is one run.s'):
        vkem.reconstruct(data, tmp_path / "v", plan=True)
    assert not list(tmp_path.glob("v*"))


def test_map_keywords_run_bsrem_with_its_stopping_rule(tmp_path):
    data = scan(tmp_path)
    out = tmp_path / "map"
    result = vkem.reconstruct(data, out, iterations=30, subsets=2, pixel_size=1.0,
                              prior="rdp", beta=0.02, rdp_epsilon=0.01, algorithm="bsrem",
                              relaxation=0.5, stop_when="objective:1e-3")
    _, meta = vkem.read(out.with_suffix(".json"))
    sidecar = (tmp_path / "map.json").read_text()
    assert '"name": "bsrem"' in sidecar and '"stopped": "stopped after' in sidecar
    assert result["iterations"] < 30
    log = (tmp_path / "map.log.csv").read_text().splitlines()
    header = log[0].split(",")
    objectives = [float(r.split(",")[header.index("objective")]) for r in log[1:]
                  if r.split(",")[header.index("objective")]]
    assert objectives and all(np.isfinite(objectives))
    with pytest.raises(ValueError, match="beta"):
        vkem.reconstruct(data, tmp_path / "bad", prior="rdp", beta=-1.0, pixel_size=1.0)


def test_the_change_rule_and_the_post_filter_from_python(tmp_path):
    data = scan(tmp_path)
    plain = tmp_path / "plain"
    vkem.reconstruct(data, plain, iterations=4, pixel_size=1.0)
    filtered = tmp_path / "filtered"
    vkem.reconstruct(data, filtered, iterations=4, pixel_size=1.0, post_filter=3.0)
    raw, _ = vkem.read(plain.with_suffix(".json"))
    smooth, meta = vkem.read(filtered.with_suffix(".json"))
    # Smoother: the sum of squared neighbour differences along x falls;
    # the total activity inside stays about the same.
    rough = lambda v: float(np.sum(np.diff(np.asarray(v, dtype=np.float64), axis=-1) ** 2))
    assert rough(smooth) < 0.5 * rough(raw)
    assert '"post_filter_fwhm": 3.0' in filtered.with_suffix(".json").read_text()
    stopped = tmp_path / "stopped"
    result = vkem.reconstruct(data, stopped, iterations=200, pixel_size=1.0,
                              stop_when="change:0.02")
    assert result["iterations"] < 200
    assert "the estimate changed by" in stopped.with_suffix(".json").read_text()
