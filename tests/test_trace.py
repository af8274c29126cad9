"""Trace files: streamed writing equals whole-array writing, atomicity, exclusive placement, failed
writes, checked reading (foreign files, layouts), and netCDF dimensions that xarray opens."""

import errno
import fcntl
import os
from pathlib import Path

import h5py
import numpy as np
import pytest
from typer.testing import CliRunner

from lcons import graphs
from lcons.cli import app
from lcons.error_functions import TraceErrorSO3
from lcons.groups import SO3
from lcons.mechanics import Agents
from lcons.objectives import Gains, VelocityConsensus
from lcons.simulate import Problem, simulate, trace_coordinates, trace_units
from lcons.trace import (
    LAYOUT_VERSION,
    OutputConflict,
    TraceFormatError,
    TraceWriteError,
    TraceWriter,
    compare_traces,
    read_trace,
    write_trace,
)
from lcons.trace import hdf5 as hdf5_module
from lcons.trace import sink as sink_module


def small_problem(rng, **kw):
    law = VelocityConsensus(Agents.build(SO3, 3, [0.23, 0.28, 0.35]), graphs.path(3), TraceErrorSO3(), Gains.build(3, 1.0, 2.0))
    return Problem(law, SO3.exp(0.5 * rng.normal(size=(3, 3))), 0.1 * rng.normal(size=(3, 3)),
                   dt=0.01, t_final=1.0, record_every=2, **kw)


def record(result) -> dict:
    """The root attributes a reader requires (the runner writes many more)."""
    return {"status": result.status, "lcons_version": "test", "group": "SO3", "objective": 2, "config": "name: t"}


@pytest.mark.slow
def test_streamed_trace_equals_the_in_memory_arrays(tmp_path, rng, monkeypatch):
    monkeypatch.setattr(hdf5_module, "_BUFFER_BYTES", 2000)  # force many flushes and resizes
    problem = small_problem(rng)
    in_memory = simulate(problem)
    writer = TraceWriter(tmp_path / "stream.h5", trace_units(problem.law))
    streamed_result = simulate(problem, recorder=writer)
    writer.finish(record(streamed_result))
    write_trace(tmp_path / "whole.h5", in_memory.datasets, in_memory.units, record(in_memory))
    streamed, whole = read_trace(tmp_path / "stream.h5"), read_trace(tmp_path / "whole.h5")
    assert set(streamed.datasets) == set(whole.datasets) == set(in_memory.datasets)
    assert all(c.ok and c.max_abs == 0 for c in compare_traces(streamed, whole, 0.0, 0.0))
    assert streamed.units == whole.units
    # the streaming result keeps only the scalar series in memory
    assert "agents/g" not in streamed_result.datasets and "metrics/disagreement" in streamed_result.datasets
    with h5py.File(tmp_path / "stream.h5") as f:
        assert f["agents/g"].maxshape[0] is None and f["agents/g"].chunks[0] >= 1
        assert f["agents/g"].dims[0][0].name == "/agents/time"
        assert [d.label for d in f["graph/edges"].dims] == ["edge", "end"]  # no time axis


def test_an_aborted_writer_leaves_nothing(tmp_path):
    writer = TraceWriter(tmp_path / "t.h5", {"time": "s"})
    writer.append({"time": np.float64(0.0)})
    writer.abort()
    assert list(tmp_path.iterdir()) == []


def test_an_exception_inside_the_writer_context_leaves_nothing(tmp_path):
    with pytest.raises(RuntimeError):
        with TraceWriter(tmp_path / "t.h5", {"time": "s"}) as writer:
            writer.append({"time": np.float64(0.0)})
            raise RuntimeError("boom")
    assert list(tmp_path.iterdir()) == []


def test_a_signal_while_the_output_is_claimed_leaves_nothing(tmp_path, monkeypatch):
    """A stop signal arriving between claiming the output (its partial file and lock) and opening
    HDF5 is held until both are done, then raised where the writer cleans up after itself."""
    import signal

    from lcons.interrupts import Terminated, stop_handlers

    real = sink_module.FileSink.__init__

    def signalled(self, fd):
        os.kill(os.getpid(), signal.SIGTERM)  # as if it came now: the partial file exists
        real(self, fd)

    monkeypatch.setattr(sink_module.FileSink, "__init__", signalled)
    with stop_handlers(), pytest.raises(Terminated):
        TraceWriter(tmp_path / "t.h5", {"time": "s"})
    assert list(tmp_path.iterdir()) == []


def test_a_signal_while_waiting_for_the_directory_lock_stops_the_wait(tmp_path):
    """Claiming waits (up to 30 s) for another process's directory lock with signals held; a stop
    signal must still end the wait at once, leaving nothing (the partial file is not made yet)."""
    import signal
    import threading
    import time

    from lcons.interrupts import Terminated, stop_handlers

    lock = tmp_path / ".t.h5.lock"
    fd = os.open(lock, os.O_RDWR | os.O_CREAT)
    fcntl.flock(fd, fcntl.LOCK_EX)  # as another run would hold it (another open file: it conflicts)
    try:
        timer = threading.Timer(0.3, os.kill, (os.getpid(), signal.SIGTERM))
        start = time.monotonic()
        with stop_handlers(), pytest.raises(Terminated):
            timer.start()
            TraceWriter(tmp_path / "t.h5", {"time": "s"})
        assert time.monotonic() - start < 5.0
    finally:
        os.close(fd)
    assert [p.name for p in tmp_path.iterdir()] == [".t.h5.lock"]  # the other run's lock, nothing of ours


def test_interrupted_simulation_keeps_complete_records(rng):
    calls = []

    def interrupt_after_three(t):
        calls.append(t)
        if len(calls) == 3:
            raise KeyboardInterrupt

    result = simulate(small_problem(rng), on_record=interrupt_after_three)
    assert result.status == "interrupted" and "interrupted (SIGINT) after" in result.message
    lengths = {k: len(v) for k, v in result.datasets.items() if k != "graph/edges"}
    assert set(lengths.values()) == {3}


def test_interrupted_run_writes_a_trace_marked_interrupted_and_exits_130(tmp_path, monkeypatch):
    import lcons.simulate as sim

    original = sim._run

    def run_then_interrupt(law, trajectory, sink, summary, on_record, *args, **kwargs):
        def stop(t):
            if len(summary["time"]) >= 4:
                raise KeyboardInterrupt

        return original(law, trajectory, sink, summary, stop, *args, **kwargs)

    monkeypatch.setattr(sim, "_run", run_then_interrupt)
    cfg = tmp_path / "s.yaml"
    cfg.write_text(
        "name: int\ngroup: SO3\nobjective: 1\n"
        "agents: {inertia: [1, 1, 1], initial: [{euler_deg: [10, 0, 0]}, {euler_deg: [0, 0, 0]}]}\n"
        "graph: {kind: path}\ncontroller: {Kp: 1.0, KD: 2.0}\nintegrator: {dt: 0.01, t_final: 1.0}\noutput: {every: 1}\n"
    )
    result = CliRunner().invoke(app, ["run", str(cfg), "-o", str(tmp_path / "o")])
    assert result.exit_code == 130
    with h5py.File(tmp_path / "o" / "trace.h5") as f:
        assert f.attrs["status"] == "interrupted"
        assert f["time"].shape == (4,) and f["agents/g"].shape == (4, 2, 3, 3)


# -- exclusive placement, stale partial files ------------------------------------------------------


def finished_trace(path, rng, **kw):
    problem = small_problem(rng)
    result = simulate(problem)
    return write_trace(path, result.datasets, result.units, record(result), trace_coordinates(problem.law), **kw)


def test_an_existing_trace_is_replaced_only_with_overwrite(tmp_path, rng):
    path = finished_trace(tmp_path / "t.h5", rng)
    before = path.read_bytes()
    with pytest.raises(OutputConflict, match="a trace is already there") as caught:
        TraceWriter(path, {"time": "s"})
    assert caught.value.other == path and path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["t.h5"]  # the refused writer left nothing
    finished_trace(path, rng, overwrite=True)
    assert path.read_bytes() != before


def test_stale_partial_files_are_removed_and_live_ones_kept(tmp_path):
    dead = tmp_path / ".t.h5.partial-otherhost-1-abc"  # no process holds its lock
    dead.write_bytes(b"half a trace")
    old_style = tmp_path / ".t.h5.partial-12345"  # the name lcons used before locks
    old_style.write_bytes(b"half a trace")
    live = tmp_path / ".t.h5.partial-otherhost-2-def"
    live.write_bytes(b"being written")
    fd = os.open(live, os.O_RDWR)
    fcntl.flock(fd, fcntl.LOCK_EX)  # a live run holds its partial file's lock
    try:
        with pytest.raises(OutputConflict, match="another run is writing it") as caught:
            TraceWriter(tmp_path / "t.h5", {"time": "s"})
        assert caught.value.other == live
        assert not dead.exists() and not old_style.exists() and live.read_bytes() == b"being written"
        writer = TraceWriter(tmp_path / "t.h5", {"time": "s"}, overwrite=True)  # allowed: the last to finish wins
        assert live.exists() and writer.partial.exists()
        writer.abort()
    finally:
        os.close(fd)
    TraceWriter(tmp_path / "t.h5", {"time": "s"}).abort()  # the lock released: the partial file is stale now
    assert list(tmp_path.iterdir()) == []


def test_a_trace_placed_during_the_run_is_not_replaced_and_this_one_is_kept(tmp_path, rng):
    path = tmp_path / "t.h5"
    problem = small_problem(rng)
    result = simulate(problem)
    writer = TraceWriter(path, result.units)
    writer.append_block({k: v for k, v in result.datasets.items() if k != "graph/edges"})
    writer.write_static("graph/edges", result["graph/edges"])
    finished_trace(path, rng, overwrite=True)  # another run, with --overwrite, finishes first
    theirs = path.read_bytes()
    with pytest.raises(OutputConflict, match="this run's complete trace is kept as") as caught:
        writer.finish(record(result))
    assert path.read_bytes() == theirs
    kept = caught.value.other
    assert kept.name.startswith("t.conflict-") and read_trace(kept).attrs["status"] == "completed"
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(["t.h5", kept.name])


# -- write failures ---------------------------------------------------------------------------------


def test_a_failed_write_raises_once_leaves_nothing_and_hdf5_stays_usable(tmp_path, rng, monkeypatch):
    real_pwrite, written = os.pwrite, [0]

    def pwrite_until_full(fd, data, offset):
        if written[0] > 20_000:
            raise OSError(errno.ENOSPC, "No space left on device")
        written[0] += len(data)
        return real_pwrite(fd, data, offset)

    problem = small_problem(rng)
    result = simulate(problem)
    monkeypatch.setattr(sink_module.os, "pwrite", pwrite_until_full)
    with pytest.raises(TraceWriteError) as caught:
        write_trace(tmp_path / "t.h5", result.datasets, result.units, record(result))
    assert str(caught.value) == f"{tmp_path / 't.h5'}: cannot write the trace: No space left on device"
    assert caught.value.errno == errno.ENOSPC
    assert list(tmp_path.iterdir()) == []
    monkeypatch.setattr(sink_module.os, "pwrite", real_pwrite)
    finished_trace(tmp_path / "again.h5", rng)  # the library is in a sane state afterwards
    assert read_trace(tmp_path / "again.h5").attrs["status"] == "completed"


def test_sink_serves_unwritten_bytes_back_and_zeros_for_gaps(tmp_path):
    fd = os.open(tmp_path / "f", os.O_RDWR | os.O_CREAT)
    sink = sink_module.FileSink(fd)
    sink.write(b"abcdef")
    sink.error = OSError(errno.ENOSPC, "full")  # from now on writes stay in memory
    sink.seek(4)
    sink.write(b"XY")
    sink.seek(10)
    sink.write(b"Z")
    sink.seek(0)
    assert sink.read(11) == b"abcdXY\0\0\0\0Z"
    sink.seek(8)
    assert sink.read(6) == b"\0\0Z\0\0\0"  # past the end: zeros, as HDF5's own driver reads
    assert sink.seek(0, os.SEEK_END) == 11 and (tmp_path / "f").read_bytes() == b"abcdef"
    os.close(fd)


# -- readers check what they read ----------------------------------------------------------------------


def test_foreign_files_are_refused_with_what_they_miss(tmp_path):
    other = tmp_path / "other.h5"
    with h5py.File(other, "w") as f:
        f["time"] = np.arange(3.0)
        f.attrs["group"] = "SO3"
    with pytest.raises(TraceFormatError) as caught:
        read_trace(other)
    assert str(caught.value) == (f"{other}: not an lcons trace: it has no root attribute 'lcons_version', root attribute "
                                 "'objective', root attribute 'status', root attribute 'config' and 8 more")
    text = tmp_path / "notes.h5"
    text.write_text("not hdf5")
    with pytest.raises(TraceFormatError, match="not an HDF5 file"):
        read_trace(text)


def test_layouts_newer_are_refused_older_are_read(tmp_path, rng):
    path = finished_trace(tmp_path / "t.h5", rng)
    assert read_trace(path).layout_version == LAYOUT_VERSION == 2
    with h5py.File(path, "a") as f:
        f.attrs["layout_version"] = LAYOUT_VERSION + 1
    with pytest.raises(TraceFormatError, match=r"trace layout 3 is newer than this lcons test reads \(up to 2\); upgrade lcons"):
        read_trace(path)
    # layout 1: traces written before the attribute existed, such as the shipped references
    ref = read_trace(Path(__file__).parent / "reference" / "obj3.h5")
    assert ref.layout_version == 1 and ref.coordinates == {} and ref["agents/g"].shape == (101, 4, 3, 3)


def test_a_trace_with_inconsistent_records_is_refused(tmp_path, rng):
    path = finished_trace(tmp_path / "t.h5", rng)
    with h5py.File(path, "a") as f:
        data = f["metrics/disagreement"][()]
        del f["metrics/disagreement"]
        f["metrics/disagreement"] = data[:-1]
    with pytest.raises(TraceFormatError, match=r"dataset 'metrics/disagreement' has \(\d+,\) records, 'time' has \d+"):
        read_trace(path)


# -- netCDF dimensions ------------------------------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize("objective", [2, 3])
def test_xarray_opens_every_group_with_coordinates_and_units(tmp_path, objective):
    import xarray as xr  # the test extra has xarray and h5netcdf: a missing one is a failure, not a skip
    from typer.testing import CliRunner

    from lcons.cli import app

    config = Path(__file__).parent.parent / "configs" / f"obj{objective}.yaml"
    result = CliRunner().invoke(app, ["run", str(config), "-o", str(tmp_path), "--set", "integrator.t_final=0.2"])
    assert result.exit_code == 0, result.stderr
    path = tmp_path / "trace.h5"
    trace = read_trace(path)
    T, n = trace["agents/v"].shape[:2]
    groups = {None: {"time"}, "agents": {"time", "agent", "row", "col", "component", "euler_angle"},
              "metrics": {"time", "agent"}, "graph": {"edge", "end"}}
    if objective == 3:
        groups["reference"] = {"time", "row", "col", "component", "euler_angle"}
    for group, coords in groups.items():
        with xr.open_dataset(path, engine="h5netcdf", group=group) as ds:
            assert set(ds.coords) == coords, group
            for name, var in ds.data_vars.items():
                key = f"{group}/{name}"
                np.testing.assert_array_equal(var.values, trace[key])
                assert var.attrs["units"] == trace.units[key]
                assert not any(d.startswith("phony_dim") for d in var.dims), (key, var.dims)
            if "time" in ds.coords:
                np.testing.assert_array_equal(ds["time"].values, trace["time"])
                assert ds["time"].attrs["units"] == "s"
    with xr.open_dataset(path, engine="h5netcdf", group="agents") as ds:
        assert ds["v"].dims == ("time", "agent", "component") and ds["g"].dims == ("time", "agent", "row", "col")
        assert list(ds["component"].values) == ["x", "y", "z"] and list(ds["euler_angle"].values) == ["phi", "theta", "psi"]
        assert list(ds["agent"].values) == list(range(n))
        # a selection by name, as a user would write it
        np.testing.assert_array_equal(ds["euler_deg"].sel(euler_angle="psi", agent=0).values, trace["agents/euler_deg"][:, 0, 2])
    with xr.open_dataset(path, engine="h5netcdf") as root:
        assert root.attrs["status"] == "completed" and root.attrs["layout_version"] == 2
    with xr.open_dataset(path, engine="h5netcdf", group="graph") as ds:
        assert list(ds["end"].values) == ["receiver", "sender"]
        np.testing.assert_array_equal(ds["edges"].values, trace["graph/edges"])


def test_a_malformed_layout_version_is_refused(tmp_path, rng):
    path = finished_trace(tmp_path / "t.h5", rng)
    for bad in ("two", 2.7, np.array([2, 2])):
        with h5py.File(path, "a") as f:
            f.attrs["layout_version"] = bad
        with pytest.raises(TraceFormatError, match="root attribute 'layout_version' is not a whole number"):
            read_trace(path)


def test_output_names_are_not_glob_patterns(tmp_path):
    path = tmp_path / "run[1].h5"
    dead = tmp_path / ".run[1].h5.partial-host-1-abc"
    dead.write_bytes(b"x")
    live = tmp_path / ".run[1].h5.partial-host-2-def"
    live.write_bytes(b"y")
    fd = os.open(live, os.O_RDWR)
    fcntl.flock(fd, fcntl.LOCK_EX)
    try:
        with pytest.raises(OutputConflict, match="another run is writing it"):
            TraceWriter(path, {"time": "s"})
        assert not dead.exists() and live.exists()
    finally:
        os.close(fd)


#: a stop signal sent from inside HDF5's write callback the first time it writes after ``ARMED``
SIGNAL_IN_A_WRITE = """
import os, signal, sys
import numpy as np
from lcons.interrupts import Terminated, stop_handlers
from lcons.trace import TraceWriter
from lcons.trace import sink

write = sink.FileSink.write

def signalling(self, data):
    sink.FileSink.write = write  # once
    os.kill(os.getpid(), signal.SIGTERM)
    return write(self, data)

with stop_handlers():
    writer = TraceWriter(sys.argv[1], {"time": "s", "x": "1"})
    writer.append({"time": 0.0, "x": np.zeros(64)})
    writer.flush()
    sink.FileSink.write = signalling  # ARMED: the chunk is written when its dataset is closed
    try:
        writer.append({"time": 1.0, "x": np.ones(64)})
        writer.flush()
        writer.finish({})
    except Terminated:
        print("stopped cleanly")
        writer.abort()
"""


@pytest.mark.subprocess
def test_a_signal_inside_hdf5s_write_callback_is_held_until_its_block_ends(tmp_path):
    """Closing a dataset writes its cached (compressed) chunks through HDF5's callbacks into Python
    (lcons.trace.sink.FileSink); a dataset released after its deferred block took a stop signal there,
    inside h5py's deallocator: "Exception ignored", the stop lost, and a segmentation fault later (a
    sweep stopped with SIGTERM, seen in 1 of 6 tries). Every HDF5 object now closes inside its block:
    the signal is raised when the block ends, a Python exception like any other stop."""
    import subprocess
    import sys

    script = tmp_path / "write.py"
    script.write_text(SIGNAL_IN_A_WRITE)
    out = subprocess.run([sys.executable, str(script), str(tmp_path / "trace.h5")], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0 and "stopped cleanly" in out.stdout, (out.returncode, out.stdout, out.stderr)
    assert "Exception ignored" not in out.stderr and "SystemError" not in out.stderr, out.stderr
    assert not list(tmp_path.glob("*.h5")) and not list(tmp_path.glob(".*"))


def test_deferred_holds_signals_until_the_outermost_block_ends():
    import signal as sig

    from lcons.interrupts import Terminated, deferred, stop_handlers

    with stop_handlers():
        reached = []
        with pytest.raises(Terminated) as caught:
            with deferred():
                with deferred():
                    os.kill(os.getpid(), sig.SIGTERM)
                    os.kill(os.getpid(), sig.SIGINT)  # only the first signal is raised
                    reached.append("inner")
                reached.append("outer")
        assert reached == ["inner", "outer"] and caught.value.signum == sig.SIGTERM
        with pytest.raises(KeyboardInterrupt):  # outside a block a signal raises at once again
            os.kill(os.getpid(), sig.SIGINT)
            for _ in range(1000):
                pass
    assert sig.getsignal(sig.SIGTERM) is not None and sig.getsignal(sig.SIGINT) is not None


@pytest.mark.slow
@pytest.mark.parametrize("config", ["obj2", "obj3"])
def test_a_trace_written_a_chunk_at_a_time_is_the_trace_written_record_by_record(tmp_path, monkeypatch, config):
    """Without a progress callback a chunk's records go into the trace at once
    (``TraceWriter.append_records``); the file holds the same datasets, values, shapes and attributes
    (the wall time aside) as records appended one by one, across the writer's buffer flushes."""
    from lcons.runner import run
    from lcons.scenario.build import load_scenario

    monkeypatch.setattr(hdf5_module, "_BUFFER_BYTES", 1 << 14)  # flushes inside chunks
    root = Path(__file__).resolve().parent.parent
    built = load_scenario(root / "configs" / f"{config}.yaml", ["integrator.t_final=1", "integrator.dt=0.01",
                                                                 "output.every=1"])
    run(built, tmp_path / "whole", "s.yaml")
    heard = []
    run(built, tmp_path / "each", "s.yaml", on_record=heard.append)
    assert len(heard) == 101
    with h5py.File(tmp_path / "whole" / "trace.h5") as a, h5py.File(tmp_path / "each" / "trace.h5") as b:
        names = []
        a.visititems(lambda name, obj: names.append(name) if isinstance(obj, h5py.Dataset) else None)
        assert "agents/u" in names and (config != "obj3" or "reference/v" in names)
        for name in names:
            assert a[name].shape == b[name].shape and np.array_equal(a[name][()], b[name][()]), name
            assert dict(a[name].attrs).keys() == dict(b[name].attrs).keys(), name
        assert a.attrs["n_records"] == b.attrs["n_records"] == 101
