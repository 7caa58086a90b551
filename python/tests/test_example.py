"""examples/python/compare_with_astra.py runs against ASTRA: both peers'
MLEM on the same data, RMSE falling and within a few per cent of each
other (the two projectors differ: chords of cells against ASTRA's linear
interpolation)."""

import csv
import os
import subprocess
import sys

import pytest

EXAMPLE = os.path.join(os.path.dirname(__file__), "..", "..", "examples", "python", "compare_with_astra.py")


def test_the_astra_comparison_runs_and_the_peers_agree(tmp_path):
    pytest.importorskip("astra", reason="astra-toolbox is not installed (python/test.sh installs it)")
    out = tmp_path / "cmp"
    run = subprocess.run(
        [sys.executable, EXAMPLE, "--size", "16", "--angles", "16", "--iterations", "8", "--out", str(out)],
        capture_output=True,
        text=True,
        env=dict(os.environ, MPLBACKEND="Agg"),
    )
    assert run.returncode == 0, run.stdout + run.stderr
    rows = list(csv.DictReader(open(out / "rmse.csv")))
    peers = sorted({r["peer"] for r in rows})
    assert len(peers) == 2 and any(p.startswith("vkem") for p in peers), peers
    final = {}
    for peer in peers:
        rmse = [float(r["rmse"]) for r in rows if r["peer"] == peer]
        assert len(rmse) == 8
        assert all(b < a for a, b in zip(rmse, rmse[1:])), (peer, rmse)
        final[peer] = rmse[-1]
    a, b = final.values()
    assert abs(a - b) / min(a, b) < 0.1, final
