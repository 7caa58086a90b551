"""MLEM from Python: bit for bit the CLI's on the same file; its log; the
callback; Ctrl-C; the GIL released while the device works."""

import os
import shutil
import signal
import subprocess
import threading
import time

import numpy as np
import pytest

import vkem


def vkem_binary():
    """The CLI these tests compare with: $VKEM_BIN, else `vkem` on PATH.
    Missing, the tests fail: they are never skipped."""
    path = os.environ.get("VKEM_BIN") or shutil.which("vkem")
    assert path and os.path.exists(path), "set VKEM_BIN to the vkem binary (cargo build --release)"
    return path


def small_problem():
    g = vkem.Geometry(16, detector=(20, 16))
    return g, vkem.phantom_projections(g, rays_per_pixel=2)


@pytest.mark.parametrize(
    "lattice,extra",
    [
        ("cc", []),
        ("bcc", ["--subsets", "4", "--initial", "matched"]),
    ],
)
def test_mlem_equals_the_cli_on_the_same_file_bit_for_bit(tmp_path, lattice, extra):
    g, y = small_problem()
    data = tmp_path / "scan"
    vkem.write(data, y, g)
    out = tmp_path / "volume"
    subprocess.run(
        [vkem_binary(), "reconstruct", str(data), "-o", str(out), "--lattice", lattice,
         "--iterations", "6", "--validate"] + extra,
        check=True,
        capture_output=True,
    )
    cli, meta = vkem.read(out)
    assert meta["kind"] == "volume"
    y_read, _ = vkem.read(data)
    lat = vkem.Lattice.cc(geometry=g) if lattice == "cc" else vkem.Lattice.bcc(geometry=g)
    assert meta["lattice"].shape == lat.shape
    p = vkem.Projector(g, lat)
    subsets = int(extra[1]) if extra else 1
    initial = "matched" if extra else 1.0
    ours, log = vkem.mlem(y_read, p, iterations=6, subsets=subsets, initial=initial)
    assert ours.dtype == np.float32 and ours.shape == lat.shape
    assert np.array_equal(ours.view(np.uint32), cli.view(np.uint32))
    cli_log = np.genfromtxt(str(out) + ".log.csv", delimiter=",", names=True)
    ll = np.asarray(log["log_likelihood"])
    np.testing.assert_array_equal(ll[~np.isnan(ll)], cli_log["log_likelihood"][~np.isnan(ll)])


def test_osem_logs_the_log_likelihood_of_the_final_estimate_or_of_each_iteration():
    g, y = small_problem()
    p = vkem.Projector(g, vkem.Lattice.cc(geometry=g))
    final, log_final = vkem.mlem(y, p, iterations=3, subsets=4)
    each, log_each = vkem.mlem(y, p, iterations=3, subsets=4, log_likelihood="each")
    # The extra projections change nothing but the log.
    assert np.array_equal(final.view(np.uint32), each.view(np.uint32))
    ll_final = np.asarray(log_final["log_likelihood"])
    ll_each = np.asarray(log_each["log_likelihood"])
    ends = np.asarray(log_each["subset"]) == 4
    assert list(np.flatnonzero(~np.isnan(ll_final))) == [11]
    assert list(np.flatnonzero(~np.isnan(ll_each))) == list(np.flatnonzero(ends))
    assert ll_each[-1] == ll_final[-1]
    # A full iteration of OSEM on consistent data raises it here.
    assert np.all(np.diff(ll_each[ends]) > 0)
    with pytest.raises(ValueError, match="log_likelihood"):
        vkem.mlem(y, p, iterations=1, subsets=2, log_likelihood="every")


def test_the_log_has_the_cli_columns_and_the_truth_figures():
    g, y = small_problem()
    lat = vkem.Lattice.cc(geometry=g)
    truth = vkem.phantom_volume(lat)
    volume, log = vkem.mlem(y, vkem.Projector(g, lat), iterations=5, truth=truth,
                            region="shepp-logan-brain")
    log = {k: np.asarray(v) for k, v in dict(log).items()}
    assert list(log["iteration"]) == [1, 2, 3, 4, 5]
    rmse = np.sqrt(np.mean((volume.astype(np.float64) - truth) ** 2))
    assert log["rmse"][-1] == pytest.approx(rmse, rel=1e-4)
    assert np.all(np.diff(log["log_likelihood"]) > 0)
    assert np.isfinite(log["region_variance"]).all()


def test_the_callback_runs_after_every_submit_and_its_exception_stops_the_run():
    g, y = small_problem()
    p = vkem.Projector(g, vkem.Lattice.cc(geometry=g))
    calls = []
    vkem.mlem(y, p, iterations=7, iterations_per_submit=3, callback=lambda d, t: calls.append((d, t)))
    assert calls == [(3, 7), (6, 7), (7, 7)]

    class Stop(Exception):
        pass

    def stop(done, total):
        raise Stop(done)

    with pytest.raises(Stop):
        vkem.mlem(y, p, iterations=7, iterations_per_submit=3, callback=stop)
    # The next run goes ahead.
    vkem.mlem(y, p, iterations=2)


def test_ctrl_c_stops_between_submits_with_keyboard_interrupt():
    # Python's own Ctrl-C handler, also where the suite was started with
    # SIGINT ignored (a background job of a non-interactive shell), which
    # would otherwise let the run below go its full length.
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        ctrl_c_stops_between_submits()
    finally:
        signal.signal(signal.SIGINT, previous)


def ctrl_c_stops_between_submits():
    g = vkem.Geometry(64, detector=(48, 48))
    y = vkem.phantom_projections(g)
    p = vkem.Projector(g, vkem.Lattice.cc(geometry=g))
    started = time.monotonic()
    vkem.mlem(y, p, iterations=20, iterations_per_submit=1)
    whole_run = 100 * (time.monotonic() - started)  # of the 2000 below
    timer = threading.Timer(0.3, lambda: os.kill(os.getpid(), signal.SIGINT))
    timer.start()
    started = time.monotonic()
    with pytest.raises(KeyboardInterrupt):
        vkem.mlem(y, p, iterations=2000, iterations_per_submit=1)
    stopped_after = time.monotonic() - started
    timer.join()
    # Stopped at a submit soon after the signal, not at the end.
    assert stopped_after < 0.3 + whole_run / 10, (stopped_after, whole_run)
    # The stop request is withdrawn: the next reconstruction runs.
    volume, log = vkem.mlem(y, p, iterations=2)
    assert len(log["iteration"]) == 2


def test_the_gil_is_released_while_the_device_works():
    g = vkem.Geometry(64, detector=(48, 48))
    y = vkem.phantom_projections(g)
    p = vkem.Projector(g, vkem.Lattice.cc(geometry=g))
    p.sensitivity()  # the engine's set-up, before the timing starts
    done = threading.Event()
    ticks = 0

    def reconstruct():
        vkem.mlem(y, p, iterations=100)
        done.set()

    worker = threading.Thread(target=reconstruct)
    worker.start()
    while not done.is_set():
        ticks += 1
        time.sleep(0.001)
    worker.join()
    # With the GIL held for the whole reconstruction this loop would run
    # about once; released, about once a millisecond.
    assert ticks > 10, ticks
