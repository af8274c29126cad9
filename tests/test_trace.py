"""Trace files: streamed writing equals whole-array writing, atomicity, interrupted runs."""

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
from lcons.simulate import Problem, simulate, trace_units
from lcons.trace import TraceWriter, compare_traces, read_trace, write_trace
from lcons.trace import hdf5 as hdf5_module


def small_problem(rng, **kw):
    law = VelocityConsensus(Agents.build(SO3, 3, [0.23, 0.28, 0.35]), graphs.path(3), TraceErrorSO3(), Gains.build(3, 1.0, 2.0))
    return Problem(law, SO3.exp(0.5 * rng.normal(size=(3, 3))), 0.1 * rng.normal(size=(3, 3)), dt=0.01, t_final=1.0, record_every=2, **kw)


def test_streamed_trace_equals_the_in_memory_arrays(tmp_path, rng, monkeypatch):
    monkeypatch.setattr(hdf5_module, "_BUFFER_BYTES", 2000)  # force many flushes and resizes
    problem = small_problem(rng)
    in_memory = simulate(problem)
    writer = TraceWriter(tmp_path / "stream.h5", trace_units(problem.law))
    streamed_result = simulate(problem, recorder=writer)
    writer.finish({"status": streamed_result.status})
    write_trace(tmp_path / "whole.h5", in_memory.datasets, in_memory.units, {"status": in_memory.status})
    streamed, whole = read_trace(tmp_path / "stream.h5"), read_trace(tmp_path / "whole.h5")
    assert set(streamed.datasets) == set(whole.datasets) == set(in_memory.datasets)
    assert all(c.ok and c.max_abs == 0 for c in compare_traces(streamed, whole, 0.0, 0.0))
    assert streamed.units == whole.units
    # the streaming result keeps only the scalar series in memory
    assert "agents/g" not in streamed_result.datasets and "metrics/disagreement" in streamed_result.datasets
    with h5py.File(tmp_path / "stream.h5") as f:
        assert f["agents/g"].maxshape[0] is None and f["agents/g"].chunks[0] >= 1
        assert f["agents/g"].dims[0][0].name == "/time"
        assert f["graph/edges"].dims[0].label == ""  # no time axis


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


def test_interrupted_simulation_keeps_complete_records(rng):
    calls = []

    def interrupt_after_three(t):
        calls.append(t)
        if len(calls) == 3:
            raise KeyboardInterrupt

    result = simulate(small_problem(rng), on_record=interrupt_after_three)
    assert result.status == "interrupted" and "interrupted after" in result.message
    lengths = {k: len(v) for k, v in result.datasets.items() if k != "graph/edges"}
    assert set(lengths.values()) == {3}


def test_interrupted_run_writes_a_trace_marked_interrupted_and_exits_130(tmp_path, monkeypatch):
    import lcons.simulate as sim

    original = sim._run

    def run_then_interrupt(law, trajectory, sink, summary, on_record):
        def stop(t):
            if len(summary["time"]) >= 4:
                raise KeyboardInterrupt

        return original(law, trajectory, sink, summary, stop)

    monkeypatch.setattr(sim, "_run", run_then_interrupt)
    cfg = tmp_path / "s.yaml"
    cfg.write_text(
        "name: int\ngroup: SO3\nobjective: 1\nagents: {inertia: [1, 1, 1], initial: [{euler_deg: [10, 0, 0]}, {euler_deg: [0, 0, 0]}]}\n"
        "graph: {kind: path}\ncontroller: {Kp: 1.0, KD: 2.0}\nintegrator: {dt: 0.01, t_final: 1.0}\noutput: {every: 1}\n"
    )
    result = CliRunner().invoke(app, ["run", str(cfg), "-o", str(tmp_path / "o")])
    assert result.exit_code == 130
    with h5py.File(tmp_path / "o" / "trace.h5") as f:
        assert f.attrs["status"] == "interrupted"
        assert f["time"].shape == (4,) and f["agents/g"].shape == (4, 2, 3, 3)
