"""Small runs without Python per step or per record: the compiled fixed-step loop
(``FusedRKMK.advance``) takes every step ``FusedRKMK.step`` takes, and records evaluated many at a
time (``simulate._run_chunked``) are the law's evaluation of each record alone -- bit for bit."""

import os
import signal
from pathlib import Path

import numpy as np
import pytest

import lcons.simulate as simulate_module
from lcons.effort import Effort
from lcons.integrators.rkmk import Records, State, StepGrid, record_stride
from lcons.integrators.tableau import get_tableau
from lcons.scenario.build import load_scenario
from lcons.simulate import simulate, stepper_for

ROOT = Path(__file__).resolve().parent.parent
CONFIGS = ROOT / "configs"


FIXED = ["integrator.method=rkmk4", "integrator.dt=0.001", "integrator.rtol=null", "output.dt=null", "output.every=10"]


@pytest.mark.parametrize("config", ["obj1", "obj2", "obj3", "se3-obj2"])
def test_the_compiled_fixed_step_loop_takes_the_steps_of_the_stepper(config):
    problem = load_scenario(CONFIGS / f"{config}.yaml", [*FIXED, "integrator.t_final=0.2"]).problem
    stepper, rhs = stepper_for(problem.law, get_tableau(problem.method), "compiled")
    ref = problem.law.reference
    start = State(problem.g0, problem.v0, None if ref is None else np.asarray(ref.g0, dtype=float))
    grid = StepGrid(problem.t0, problem.t_final, problem.dt)
    assert np.array_equal(grid.span(0, len(grid) - 1), [grid[k] for k in range(len(grid))])
    one = start
    for k in range(len(grid) - 1):
        one = stepper.step(rhs, grid[k], grid[k + 1] - grid[k], one, None if ref is None else ref.velocity.value)
    fused = stepper.advance(rhs, grid.span(0, 80), start)
    fused = stepper.advance(rhs, grid.span(80, len(grid) - 1), fused)  # two calls: state carried between
    assert np.array_equal(fused.g, one.g) and np.array_equal(fused.v, one.v)
    if ref is not None:
        assert np.array_equal(fused.g_driven, one.g_driven) and not np.array_equal(fused.g_driven, start.g_driven)


#: ten agents on a complete graph: 90 edges, so that sums over the edges are numpy's pairwise ones
MANY_EDGES = ["agents.count=10", "agents.initial={random: {seed: 3, max_omega_deg_s: 20}}", "graph.kind=complete"]
CASES = [("obj1", []), ("obj2", []), ("so2-obj1", []), ("se3-obj2", FIXED), ("se3-obj2", ["integrator.t_final=1"]),
         ("obj1", MANY_EDGES), ("obj1", [*MANY_EDGES, "integrator.backend=numpy", "integrator.dt=0.01", "output.every=1"]),
         ("obj2", [*MANY_EDGES, "integrator.dt=0.01", "output.every=1"]), ("obj1", [*MANY_EDGES, "controller.law=chordal"]),
         ("obj1", ["controller.law=chordal"]), ("obj2", ["integrator.backend=numpy", "integrator.dt=0.01", "output.every=1"]),
         ("obj1", ["integrator.method=rkmk-dop853", "integrator.dt=null", "integrator.rtol=1e-8", "output.every=null",
                   "output.dt=0.05"])]
#: link failures on the path: up to 8 topologies, so that chunks end where they would span more than
#: KEPT_LAWS // 2 (switching); records at switch times take the next topology's law
FAILURES = ["graph.failures={rate_hz: 2.0, mean_outage_s: 0.3, seed: 2}"]
CASES += [("switching-obj2", ["integrator.t_final=5"]),
          ("switching-obj2", ["integrator.t_final=5", "integrator.dt=0.125", "output.every=1"]),
          ("obj1", [*FAILURES, "integrator.method=rkmk-dop853", "integrator.dt=null", "integrator.rtol=1e-8",
                    "output.every=null", "output.dt=0.05"]),
          pytest.param("obj2", [*FAILURES, "integrator.backend=numpy", "output.every=20"], marks=pytest.mark.slow),
          ("se3-obj2", [*FIXED, "graph.failures={rate_hz: 3.0, mean_outage_s: 0.3, seed: 1}"])]
#: objective III: the reference is read at each record's time (Reference.velocity_at), on each backend,
#: the tracking baseline's feedforward too
TRACKING = [("obj3", []),
            pytest.param("obj3", ["integrator.backend=numpy", "integrator.dt=0.01", "output.every=1"],
                         marks=pytest.mark.slow),
            ("obj3", ["controller.law=chordal", "integrator.dt=0.01", "output.every=1"]),
            pytest.param("se2-obj3", [], marks=pytest.mark.slow),
            pytest.param("obj3", ["integrator.method=rkmk-dop853", "integrator.dt=null", "integrator.rtol=1e-8",
                                  "output.every=null", "output.dt=0.05"], marks=pytest.mark.slow)]
CASES += TRACKING


@pytest.mark.parametrize("config, changes", CASES)
def test_records_evaluated_together_equal_records_evaluated_one_by_one(config, changes, monkeypatch):
    """The whole result -- every dataset, the effort attributes, the status -- of a run whose records
    are evaluated together equals the record-by-record run's (the definition), bit for bit; small
    chunks (7 records) put chunk edges everywhere."""
    problem = load_scenario(CONFIGS / f"{config}.yaml", ["integrator.t_final=2", *changes]).problem
    monkeypatch.setattr(simulate_module, "chunkable", lambda *args: False)
    alone = simulate(problem)
    monkeypatch.undo()
    monkeypatch.setattr(simulate_module, "CHUNK_RECORDS", 7)
    together = simulate(problem)
    assert together.status == alone.status == "completed" and together.attrs["n_records"] > 20
    assert sorted(together.datasets) == sorted(alone.datasets)
    for key in alone.datasets:
        assert np.array_equal(together[key], alone[key]), key
    for key in ("peak_input", "control_effort", "path_length_deg", "n_records", "backend", "rhs_evaluations"):
        assert together.attrs.get(key) == alone.attrs.get(key), key


BLOCKS = [("obj1", ["integrator.method=rkmk-dop853", "integrator.dt=null", "integrator.rtol=1e-8", "output.every=null",
                    "output.dt=0.02"]),
          ("obj1", [*FAILURES, "integrator.method=rkmk-dop853", "integrator.dt=null", "integrator.rtol=1e-8",
                    "output.every=null", "output.dt=0.02"]),
          ("obj2", ["output.every=5"]),
          # many topologies, a record every accepted step: chunks end where they would hold a ninth law
          ("obj1", ["graph.kind=complete", "graph.failures={rate_hz: 3.0, mean_outage_s: 0.3, seed: 5}",
                    "integrator.method=rkmk-dop853", "integrator.dt=null", "integrator.rtol=1e-8", "output.every=1",
                    "output.dt=null"])]


@pytest.mark.parametrize("k", range(len(BLOCKS)))
@pytest.mark.parametrize("stop", ["none", "diverges", "interrupt"])
def test_records_taken_in_blocks_are_records_taken_one_by_one(k, stop, monkeypatch):
    """A compiled call's records taken as one block (Records) give what taking them one at a time
    gives, the stream the chunks read before blocks: every dataset, the status and its words, and the
    stepper's counters where the run stopped, also when it stops inside a block (a state off the group
    past a limit set from the run itself, found when a chunk of 7 is flushed, or one cut before a
    law more than KEPT_LAWS; a stop signal while the 45th record is stored), the block going on."""
    from lcons.integrators.rkmk import Records
    from lcons.interrupts import stop_handlers

    diverges = stop == "diverges"
    config, changes = BLOCKS[k]
    problem = load_scenario(CONFIGS / f"{config}.yaml", ["integrator.t_final=4", "integrator.backend=compiled",
                                                         *changes]).problem
    if k < 3:
        monkeypatch.setattr(simulate_module, "CHUNK_RECORDS", 7)
    if diverges:  # the largest constraint error of the first 40 records: a later record passes it
        monkeypatch.setattr(simulate_module, "CONSTRAINT_LIMIT", float(np.max(simulate(problem)["metrics/constraint"][:40])))

    def run():
        if stop != "interrupt":
            return simulate(problem)
        with stop_handlers():  # as lcons run installs them (a background process ignores SIGINT)
            return simulate(problem, recorder=_Interrupting(45, whole_chunks=True))

    blocks = run()
    real = simulate_module.trajectory

    def one_by_one(*args, blocks=False, **kwargs):
        stream = real(*args, **kwargs)
        return (Records.one(*item) for item in stream) if blocks else stream

    monkeypatch.setattr(simulate_module, "trajectory", one_by_one)
    alone = run()
    status = {"none": "completed", "diverges": "diverged", "interrupt": "interrupted"}[stop]
    assert blocks.status == alone.status == status and blocks.message == alone.message
    assert blocks.attrs["n_records"] > (140 if stop == "none" else 40)
    assert sorted(blocks.datasets) == sorted(alone.datasets)
    for key in alone.datasets:
        assert np.array_equal(blocks[key], alone[key]), key
    for key in ("steps_accepted", "steps_rejected", "rhs_evaluations", "dt", "n_records", "control_effort"):
        assert blocks.attrs.get(key) == alone.attrs.get(key), key


class _OneBuffer:
    """A user's reference profile that writes every value into one buffer it hands back (the
    VelocityProfile contract allows it): records read at many times must copy each value."""

    def __init__(self):
        self.buffer = np.empty(3)

    def value(self, t):
        self.buffer[:] = [0.1 * np.sin(t), 0.2 * np.cos(t), 0.05]
        return self.buffer

    def derivative(self, t):
        self.buffer[:] = [0.1 * np.cos(t), -0.2 * np.sin(t), 0.0]
        return self.buffer


def test_a_profile_that_reuses_its_buffer_is_read_at_each_record_time(monkeypatch):
    from lcons.reference import Reference, VelocityProfile

    profile = type("OneBuffer", (_OneBuffer, VelocityProfile), {})()
    problem = load_scenario(CONFIGS / "obj3.yaml", ["integrator.t_final=1", "integrator.backend=numpy",
                                                    "integrator.dt=0.01", "output.every=1"]).problem
    problem.law.reference = Reference(problem.law.reference.g0, profile)
    with monkeypatch.context() as alone:
        alone.setattr(simulate_module, "chunkable", lambda *args: False)
        one_by_one = simulate(problem)
    together = simulate(problem)
    assert together.status == one_by_one.status == "completed"
    for key in one_by_one.datasets:
        assert np.array_equal(together[key], one_by_one[key]), key
    exact = _record_times(problem)
    assert np.array_equal(together["reference/v"], [np.array(profile.value(t)) for t in exact])


def _profiles():
    from lcons.reference import ConstantVelocity, SinusoidVelocity, StackedVelocity, sinusoid

    paper = sinusoid(np.deg2rad(10.0), 1 / 8, [0.0, np.pi / 2, 0.0])
    mixed = SinusoidVelocity(np.array(0.3), np.array([0.1, 2.0, 7.5]), np.array(0.25))  # scalar beside vectors
    members = SinusoidVelocity.stacked([paper, sinusoid([0.2, 0.1, 0.3], [1.0, 0.5, 3.0], [1.0, 2.0, 3.0])])
    twist = StackedVelocity((ConstantVelocity(np.array([0.1, -0.2, 0.3])), paper))
    scalar_part = StackedVelocity((SinusoidVelocity(np.array(0.5), np.array(2.0), np.array(0.1)),
                                   ConstantVelocity(np.array([1.0, 2.0]))))
    class Offset(SinusoidVelocity):  # a user's variation: its own value, read at each time
        def value(self, t):
            return super().value(t) + 0.5

    class Ramp(ConstantVelocity):
        def value(self, t):
            return self.velocity * t

        def derivative(self, t):
            return np.asarray(self.velocity, dtype=float)

    return {"paper": paper, "mixed": mixed, "members": members, "twist": twist, "scalar part": scalar_part,
            "constant": ConstantVelocity(np.array([0.0, 0.1, -0.4])), "sinusoid subclass": Offset(*paper.numbers()[1:]),
            "constant subclass": Ramp(np.array([0.2, 0.0, -0.1]))}


@pytest.mark.parametrize("name", list(_profiles()))
def test_a_profile_at_many_times_is_each_time_alone_bit_for_bit(name):
    """``values``/``derivatives`` (a chunk of records' reference at once) are ``value``/``derivative`` at each
    time alone, bit for bit, shape and all: times from 0 to past 10^6 s, where sin's argument is large."""
    profile = _profiles()[name]
    times = np.concatenate([[0.0], np.logspace(-9, 6.5, 157), 0.001 * np.arange(1, 40)])
    for many, one in ((profile.values, profile.value), (profile.derivatives, profile.derivative)):
        stacked = np.stack([np.array(one(float(t)), dtype=float) for t in times])
        got = many(times)
        assert got.shape == stacked.shape and got.dtype == np.float64
        assert np.array_equal(got, stacked), name


def _record_times(problem) -> np.ndarray:
    """A run's record times as it reached them: its output times, or every ``record_every``-th grid time
    and the last."""
    if problem.adaptive and problem.output_dt is not None:
        return problem.output_times()
    grid = StepGrid(problem.t0, problem.t_final, problem.dt)
    every = problem.record_every if problem.output_dt is None else record_stride(problem.output_dt, problem.dt)
    steps = list(range(0, len(grid) - 1, every))
    return np.array([grid[k] for k in steps + [len(grid) - 1]])


@pytest.mark.parametrize("config, changes", CASES[:3] + TRACKING[2:4])
def test_each_record_is_the_laws_evaluation_of_its_state(config, changes, monkeypatch):
    """Against the law itself: each recorded input, Lyapunov value, rate, residual and view is what the
    law evaluates at that record's state alone (and objective III's reference at that record's time)."""
    monkeypatch.setattr(simulate_module, "CHUNK_RECORDS", 7)
    problem = load_scenario(CONFIGS / f"{config}.yaml", ["integrator.t_final=2", *changes]).problem
    result = simulate(problem)
    law, G, ref = problem.law, problem.law.group, problem.law.reference
    g, v, times = np.asarray(result["agents/g"]), np.asarray(result["agents/v"]), np.asarray(result["time"])
    exact = _record_times(problem)  # the trace holds them rounded to 1 ps; the law reads them exact
    assert np.array_equal(times, np.round(exact, 12))
    for k in range(len(times)):
        t = float(exact[k])
        gd = None if ref is None else result["reference/g"][k]
        ev = law.evaluate(t, State(g[k], v[k], gd))
        if ref is not None:
            assert np.array_equal(result["reference/v"][k], ref.velocity.value(t))
        assert np.array_equal(result["agents/u"][k], ev.torque)
        assert result["metrics/lyapunov"][k] == ev.lyapunov and result["metrics/disagreement"][k] == ev.disagreement
        assert result["metrics/constraint"][k] == np.max(G.constraint_error(g[k]))
        for name, key in (("lyapunov_rate", "metrics/lyapunov_rate"), ("coupling_residual", "metrics/coupling_residual"),
                          ("lyapunov_agent", "metrics/lyapunov_agent")):
            if getattr(ev, name) is not None:
                assert np.array_equal(result[key][k], getattr(ev, name)), name
        for name, view in G.parts.derived(g[k]).items():
            assert np.array_equal(result[f"agents/{name}"][k], view), name


def test_effort_added_many_records_at_once_is_effort_added_one_by_one():
    rng = np.random.default_rng(1)
    from lcons.groups import SO3

    for members in [(), (3,)]:
        T = np.cumsum(rng.uniform(0.01, 0.2, size=50))
        u, v = rng.normal(size=(50, *members, 4, 3)), rng.normal(size=(50, *members, 4, 3))
        one, many = Effort(SO3, members), Effort(SO3, members)
        for k in range(50):
            one.add(float(T[k]), u[k], v[k])
        for lo, hi in ((0, 7), (7, 8), (8, 50)):
            many.add_records(T[lo:hi], u[lo:hi], v[lo:hi])
        for key, value in one.values().items():
            assert np.array_equal(many.values()[key], value), key


def test_a_run_that_leaves_the_group_inside_a_chunk_stops_at_the_record_before(monkeypatch):
    """RK4 at 50 ms with KD = 1e4 blows up; its trace ends where the record-by-record run's ends: at
    the last record whose state is finite and on the group, with the first bad record's words."""
    problem = load_scenario(CONFIGS / "obj1.yaml", ["controller.KD=10000", "integrator.dt=0.05", "output.every=1",
                                                    "integrator.t_final=5"]).problem
    result = simulate(problem)
    assert result.status == "diverged"
    times = np.asarray(result["time"])
    stepper, rhs = stepper_for(problem.law, get_tableau("rk4"), result.attrs["backend"])
    grid = StepGrid(problem.t0, problem.t_final, problem.dt)
    s, k = State(problem.g0, problem.v0), 0
    with np.errstate(over="ignore", invalid="ignore"):
        while True:  # the first bad record, found by stepping
            bad = not (np.isfinite(s.g).all() and np.isfinite(s.v).all()) or \
                np.max(problem.law.group.constraint_error(s.g)) > 1e-6
            if bad:
                break
            s, k = stepper.step(rhs, grid[k], grid[k + 1] - grid[k], s), k + 1
    assert len(times) == k and times[-1] == pytest.approx(grid[k - 1], abs=1e-12)
    assert f"at t = {grid[k]:.6g} s" in result.message
    assert 0 < k < len(grid) - 1 and k % simulate_module.CHUNK_RECORDS != 0  # inside a chunk


def test_records_go_chunked_only_where_no_time_is_read():
    """A loop, a user's law or a reference on a switching graph evaluate record by record; a switching
    graph's records go in chunks (each record by its topology's law), and so do objective III's on a
    fixed graph (the reference read at each record's time)."""
    calls = []
    real = simulate_module._run_chunked

    def spy(*args, **kwargs):
        calls.append(1)
        return real(*args, **kwargs)

    simulate_module._run_chunked = spy
    try:
        simulate(load_scenario(CONFIGS / "obj2.yaml", ["integrator.t_final=0.05"]).problem)
        assert calls == [1]
        simulate(load_scenario(CONFIGS / "obj3.yaml", ["integrator.t_final=0.05"]).problem)
        assert calls == [1, 1]
        failing = load_scenario(CONFIGS / "obj3.yaml", ["integrator.t_final=0.2", *FAILURES]).problem
        assert failing.schedule is not None
        simulate(failing)
        assert calls == [1, 1]
        simulate(load_scenario(CONFIGS / "switching-obj2.yaml", ["integrator.t_final=5", "integrator.dt=0.01"]).problem)
        assert calls == [1, 1, 1]
    finally:
        simulate_module._run_chunked = real


@pytest.mark.parametrize("agents", [100, pytest.param(10_000, marks=pytest.mark.slow)])
def test_chunks_are_bounded_in_the_values_an_evaluation_holds(monkeypatch, agents):
    """A chunk holds at most CHUNK_VALUES values of states and per-edge terms, (n + 4 E)(d^2 + m) a
    record: a random tree of 100 agents goes 24 records at a time, one of 10^4 one by one; no more
    states are ever held ahead of the records stored than a chunk and the compiled call's records
    (itself bounded in values: FusedRKMK.record_capacity)."""
    events, sizes = [], []
    real_chunked, real_store, real_evaluate = (simulate_module._run_chunked, simulate_module._store,
                                               simulate_module._evaluate_chunk)

    def chunked(law, trajectory, *args):
        def counted():
            for item in trajectory:
                events.append(len(item))
                yield item
        return real_chunked(law, counted(), *args)

    def store(*args):
        events.append(-1)
        return real_store(*args)

    def store_records(columns, *args):  # a chunk at once, when no caller hears of each record
        events.append(-len(columns["time"]))
        return real_store_records(columns, *args)

    def evaluate(law, record_laws, times, state):
        sizes.append(len(times))
        return real_evaluate(law, record_laws, times, state)

    real_store_records = simulate_module._store_records
    monkeypatch.setattr(simulate_module, "_run_chunked", chunked)
    monkeypatch.setattr(simulate_module, "_store", store)
    monkeypatch.setattr(simulate_module, "_store_records", store_records)
    monkeypatch.setattr(simulate_module, "_evaluate_chunk", evaluate)
    problem = load_scenario(CONFIGS / "obj1.yaml", [f"agents.count={agents}", "agents.initial={random: {seed: 1}}",
                                                    "graph.kind=random_tree", "graph.seed=0", "integrator.t_final=0.05",
                                                    "output.every=1", "integrator.dt=0.001",
                                                    "integrator.backend=compiled"]).problem
    assert simulate(problem).status == "completed"
    held = np.cumsum(events)
    assert held[-1] == 0 and sum(e for e in events if e > 0) == 51
    expected = max(1, simulate_module.CHUNK_VALUES // ((agents + 4 * 2 * (agents - 1)) * 12))
    assert expected == {100: 24, 10_000: 1}[agents]
    assert sizes == [expected] * (51 // expected) + ([51 % expected] if 51 % expected else [])
    assert max(events) > 1 and held.max() <= expected + max(events)  # the 100 agents' 50 records came as one block


def test_a_switching_graphs_chunks_are_bounded_by_its_largest_graph(monkeypatch):
    """A switching graph's chunk is sized by the union of its topologies' edges, not the first's: a path
    of 40 agents (78 edges) then the complete graph (1560) goes 3 records at a time, not 62."""
    sizes = []
    real_evaluate = simulate_module._evaluate_chunk

    def evaluate(law, record_laws, times, state):
        sizes.append(len(times))
        return real_evaluate(law, record_laws, times, state)

    monkeypatch.setattr(simulate_module, "_evaluate_chunk", evaluate)
    problem = load_scenario(CONFIGS / "obj1.yaml", [
        "agents.count=40", "agents.initial={random: {seed: 1}}", "graph={schedule: [{at: 0, kind: path}, "
        "{at: 0.01, kind: complete}]}", "integrator.t_final=0.03", "output.every=1", "integrator.dt=0.001"]).problem
    assert simulate(problem).status == "completed"
    expected = simulate_module.CHUNK_VALUES // ((40 + 4 * 1560) * 12)
    assert expected == 3 and max(sizes) == expected and sum(sizes) == 31


@pytest.mark.parametrize("backend", ["numpy", "compiled"])
def test_a_state_gone_non_finite_ends_the_run_within_a_few_records(monkeypatch, backend):
    """At most FINITE_EVERY - 1 records are taken past the first non-finite one (a chunk would
    otherwise integrate NaNs, up to CHUNK_RECORDS of them), or the rest of the compiled call's
    records that holds it (already integrated, in microseconds); the trace ends before it, with its words."""
    blocks = []
    real = simulate_module._run_chunked

    def counted(law, trajectory, *args):
        def each():
            for item in trajectory:
                blocks.append(item)
                yield item
        return real(law, each(), *args)

    monkeypatch.setattr(simulate_module, "_run_chunked", counted)
    problem = load_scenario(CONFIGS / "obj1.yaml", ["controller.KD=10000", "integrator.dt=0.05", "output.every=1",
                                                    "integrator.t_final=50", f"integrator.backend={backend}"]).problem
    result = simulate(problem)
    assert result.status == "diverged" and "non-finite" in result.message
    times = [t for block in blocks for t in block.times]
    bad = len(result["time"])  # the first non-finite record's index: the trace holds those before it
    assert f"t = {times[bad]:.6g} s" in result.message
    if backend == "numpy":
        assert {len(block) for block in blocks} == {1}
        assert bad + 1 <= len(times) <= bad + simulate_module.FINITE_EVERY < simulate_module.CHUNK_RECORDS
    else:  # taken a call at a time: the last block taken holds the first non-finite record
        assert len(times) - len(blocks[-1]) <= bad < len(times)


class _Interrupting:
    """A memory recorder to which a stop signal (a real SIGINT) arrives while its write that reaches
    ``n`` records is under way; records one at a time only, or a chunk at once too (``whole_chunks``)."""

    def __init__(self, n, whole_chunks=False):
        from lcons.simulate import MemoryRecorder

        self.inner, self.n, self.count = MemoryRecorder(), n, 0
        if not whole_chunks:
            self.append_records = None  # a recorder of append alone (the Recorder protocol's least)

    def __getattr__(self, name):
        return getattr(self.inner, name)

    def _signal_if_reached(self, count):
        before, self.count = self.count, self.count + count
        if before < self.n <= self.count:
            os.kill(os.getpid(), signal.SIGINT)  # before the write: it must still land whole, in both

    def append(self, record):
        self._signal_if_reached(1)
        self.inner.append(record)

    def append_records(self, columns):
        self._signal_if_reached(len(columns["time"]))
        self.inner.append_records(columns)


@pytest.mark.parametrize("whole_chunks", [False, True])
def test_an_interrupt_while_a_chunk_is_stored_stores_no_record_twice(whole_chunks):
    """A stop signal while records are stored is held until they are in the summary and the recorder
    both (lcons.interrupts.deferred): the run ends there, every record once, the two agreeing."""
    from lcons.interrupts import stop_handlers

    problem = load_scenario(CONFIGS / "obj1.yaml", ["integrator.t_final=6"]).problem
    recorder = _Interrupting(5, whole_chunks)
    # the gate installed as lcons run installs it: a process started in the background (CI's) ignores
    # SIGINT from its start, and deferred() leaves a handler it did not put there alone
    with stop_handlers():
        result = simulate(problem, recorder=recorder)
    assert result.status == "interrupted" and "SIGINT" in result.message
    times = np.asarray(result["time"])
    assert len(times) == len(recorder.inner.rows["time"]) == recorder.count
    assert recorder.count == 5 if not whole_chunks else recorder.count > 5
    assert np.all(np.diff(times) > 0)
    stored = recorder.inner.arrays()
    effort = Effort(problem.law.group)
    effort.add_records(np.asarray(stored["time"]), stored["agents/u"], stored["agents/v"])  # the records kept
    assert result.attrs["control_effort"] == pytest.approx(float(effort.values()["control_effort"]), rel=1e-12)


def test_compiled_steps_go_in_calls_of_bounded_work_with_the_same_numbers(monkeypatch):
    """A call of the compiled fixed-step loop holds the main thread (where signals are handled), so
    it is at most ADVANCE_AGENT_STEPS agent-steps, and it holds at most the stepper's record capacity;
    splitting the steps or the records differently changes no number."""
    import lcons.integrators.rkmk as rkmk
    from lcons.kernels.stepper import FusedRKMK

    problem = load_scenario(CONFIGS / "obj1.yaml", ["integrator.t_final=0.1", "output.every=50",
                                                    "integrator.backend=compiled"]).problem
    whole = simulate(problem)
    calls = []
    real = FusedRKMK.advance_recording

    def counted(self, rhs, times, state, marks):
        calls.append((len(times) - 1, list(marks)))
        return real(self, rhs, times, state, marks)

    monkeypatch.setattr(FusedRKMK, "advance_recording", counted)  # (1, []) below: loading the kernels
    with monkeypatch.context() as short:
        short.setattr(rkmk, "ADVANCE_AGENT_STEPS", 40)  # 10 steps of 4 agents a call
        split = simulate(problem)
    assert [c for c in calls if c != (1, [])] == [(10, [])] * 4 + [(10, [10])] + [(10, [])] * 4 + [(10, [10])]
    for key in whole.datasets:
        assert np.array_equal(whole[key], split[key]), key
    calls.clear()
    monkeypatch.setattr(FusedRKMK, "record_capacity", lambda self, state: 3)
    every_step = load_scenario(CONFIGS / "obj1.yaml", ["integrator.t_final=0.01", "output.every=1",
                                                       "integrator.backend=compiled"]).problem
    few = simulate(every_step)
    assert [c for c in calls if c != (1, [])] == [(3, [1, 2, 3])] * 3 + [(1, [1])] and few.attrs["n_records"] == 11
    monkeypatch.setattr(FusedRKMK, "record_capacity", lambda self, state: 256)
    many = simulate(every_step)
    for key in few.datasets:
        assert np.array_equal(few[key], many[key]), key


@pytest.mark.parametrize("config", ["obj2", "obj3"])
def test_the_states_recorded_on_the_way_are_the_stepper_s_states_at_those_steps(config):
    """``advance_recording`` copies the state after each marked step out of the compiled loop: each is
    the state ``step`` reaches there, bit for bit (objective III's driven reference too)."""
    problem = load_scenario(CONFIGS / f"{config}.yaml", [*FIXED, "integrator.t_final=0.05"]).problem
    stepper, rhs = stepper_for(problem.law, get_tableau(problem.method), "compiled")
    ref = problem.law.reference
    start = State(problem.g0, problem.v0, None if ref is None else np.asarray(ref.g0, dtype=float))
    grid = StepGrid(problem.t0, problem.t_final, problem.dt)
    marks = [1, 2, 7, 20, len(grid) - 1]
    stacked, end = stepper.advance_recording(rhs, grid.span(0, len(grid) - 1), start, np.array(marks))
    recorded = [state for _, _, state in Records(marks, [0.0] * len(marks), stacked).each()]
    one, seen = start, {}
    for k in range(len(grid) - 1):
        one = stepper.step(rhs, grid[k], grid[k + 1] - grid[k], one, None if ref is None else ref.velocity.value)
        seen[k + 1] = one
    assert len(recorded) == len(marks)
    for mark, state in zip(marks, recorded):
        assert np.array_equal(state.g, seen[mark].g) and np.array_equal(state.v, seen[mark].v), mark
        if ref is not None:
            assert np.array_equal(state.g_driven, seen[mark].g_driven) and state.g_driven.shape == (3, 3)
    assert np.array_equal(end.g, one.g) and np.array_equal(end.v, one.v)
    assert not np.shares_memory(recorded[-1].g, end.g)  # a record is not the state the run carries on from


ADAPTIVE = ["integrator.method=rkmk-dop853", "integrator.dt=null", "integrator.rtol=1e-8", "output.every=null",
            "output.dt=0.05", "integrator.backend=compiled", "integrator.t_final=6"]
ADAPTIVE_CASES = [
    ("obj1", []), ("obj2", []), ("obj3", []), ("se3-obj2", []), ("switching-obj2", []),
    ("obj1", ["integrator.method=dopri5"]), ("obj3", ["integrator.method=dopri5"]),
    ("obj1", ["output.dt=null", "output.every=3"]),  # every k-th accepted step
    ("obj1", ["output.dt=0.002", "integrator.rtol=1e-5"]),  # many records inside one step
    ("obj1", ["output.dt=1.5", "integrator.max_step=0.01"]),  # many steps between records
    ("obj1", ["controller.Kp=1e30"]),  # diverges: the same message, at the same step
]


def _python_steps(monkeypatch):
    """The compiled stepper under AdaptiveRKMK's own Python loop (the definition)."""
    from lcons.kernels.stepper import FusedRKMK

    monkeypatch.setattr(FusedRKMK, "adaptive_loop", lambda *args, **kwargs: None)


@pytest.mark.parametrize("config, changes", ADAPTIVE_CASES)
def test_the_compiled_adaptive_loop_takes_the_steps_of_the_python_loop(config, changes, monkeypatch):
    """Step sizes, rejections, dense output at records, breaks at switches, the counters and a
    divergence's message: all the Python loop's, bit for bit. Small buffers and step budgets put
    call boundaries everywhere (a full buffer retakes the step that did not fit)."""
    import lcons.kernels.stepper as stepper_module

    problem = load_scenario(CONFIGS / f"{config}.yaml", [*ADAPTIVE, *changes]).problem
    with monkeypatch.context() as python:
        _python_steps(python)
        alone = simulate(problem)
    fused = simulate(problem)
    monkeypatch.setattr(stepper_module, "RECORDS_PER_CALL", 3)
    monkeypatch.setattr(stepper_module, "ADVANCE_AGENT_STEPS", 1)  # one step a call
    small = simulate(problem)
    assert alone.attrs["backend"] == "compiled"
    if alone.status == "completed":
        assert alone.attrs["n_records"] > 3 and alone.attrs["steps_rejected"] + alone.attrs["steps_accepted"] > 10
    else:
        assert alone.status == "diverged" and "below round-off" in alone.message
    for result in (fused, small):
        assert (result.status, result.message) == (alone.status, alone.message)
        assert sorted(result.datasets) == sorted(alone.datasets)
        for key in alone.datasets:
            assert np.array_equal(result[key], alone[key]), key
        for key in ("steps_accepted", "steps_rejected", "rhs_evaluations", "n_records", "dt"):
            assert result.attrs[key] == alone.attrs[key], key


@pytest.mark.parametrize("config", ["obj3", "switching-obj2"])
def test_a_run_stopped_at_a_record_counts_the_steps_the_python_loop_counts(config, monkeypatch):
    """An interrupt at a record (here raised by the progress callback at the tenth) stops the run
    there: its step and evaluation counts, and so its mean step, are the Python loop's then, not those
    of the compiled call's later steps (records are handed on after the call)."""
    import lcons.kernels.stepper as stepper_module

    def stop_at_tenth():
        seen = []

        def on_record(t):
            seen.append(t)
            if len(seen) == 10:
                raise KeyboardInterrupt

        return on_record

    problem = load_scenario(CONFIGS / f"{config}.yaml", ADAPTIVE).problem
    with monkeypatch.context() as python:
        _python_steps(python)
        alone = simulate(problem, on_record=stop_at_tenth())
    monkeypatch.setattr(stepper_module, "RECORDS_PER_CALL", 64)
    fused = simulate(problem, on_record=stop_at_tenth())
    assert alone.status == fused.status == "interrupted" and alone.attrs["n_records"] == 10
    for key in ("steps_accepted", "steps_rejected", "rhs_evaluations", "n_records", "dt"):
        assert fused.attrs[key] == alone.attrs[key], key


def test_the_compiled_adaptive_loop_reads_its_arguments_as_the_python_loop(monkeypatch):
    """Called directly: output times win over ``every``; a tableau without dense output refuses
    records inside steps; a vector field other than the compiled law's is refused."""
    import dataclasses

    from lcons.integrators import AdaptiveRKMK
    from lcons.integrators.tableau import DOPRI5
    from lcons.kernels.law import CompiledLaw
    from lcons.kernels.stepper import FusedRKMK

    problem = load_scenario(CONFIGS / "obj1.yaml").problem
    law = CompiledLaw(problem.law)
    start = State(problem.g0, problem.v0)
    outs = np.linspace(0.0, 2.0, 41)

    def records(tableau, python: bool, **kwargs):
        with monkeypatch.context() as m:
            if python:
                _python_steps(m)
            integ = AdaptiveRKMK(law.group, tableau, rtol=1e-8, atol=1e-11, stepper=FusedRKMK(law, tableau))
            return [(n, t, s.g, s.v) for n, t, s in integ.iterate(law.rhs, start, 0.0, 2.0, **kwargs)]

    both = [records(DOPRI5, python, output_times=outs, every=4) for python in (True, False)]
    assert len(both[0]) == 41 and len(both[1]) == 41
    for (n, t, g, v), (n2, t2, g2, v2) in zip(*both):
        assert (n, t) == (n2, t2) and np.array_equal(g, g2) and np.array_equal(v, v2)
    no_dense = dataclasses.replace(DOPRI5, dense=None)
    for python in (True, False):
        with pytest.raises(ValueError, match="no dense output"):
            records(no_dense, python, output_times=outs)
    numpy_field = problem.law.rhs
    with pytest.raises(TypeError, match="its own compiled law"):
        list(AdaptiveRKMK(law.group, DOPRI5, stepper=FusedRKMK(law, DOPRI5)).iterate(numpy_field, start, 0.0, 1.0, outs[:5]))


#: adaptive steps on a switching graph: the compiled segments hand a call's records on at once
ADAPTIVE_SWITCHING = ["integrator.method=rkmk-dop853", "integrator.dt=null", "integrator.rtol=1e-8", "output.every=null",
                      "output.dt=0.005"]


@pytest.mark.parametrize("backend, steps", [pytest.param("numpy", [], marks=pytest.mark.slow, id="numpy"),
                                            pytest.param("compiled", [], id="compiled"),
                                            pytest.param("compiled", ADAPTIVE_SWITCHING, id="compiled-adaptive")])
def test_records_of_a_switching_graph_evaluated_together_build_no_law_again(backend, steps, monkeypatch):
    """Records are evaluated by the laws the integration just used: with more topologies than a run
    keeps built (switching.KEPT_LAWS), evaluating them together builds exactly the laws and steppers
    that evaluating them one by one does, and a chunk holds at most KEPT_LAWS of them (adaptive: the
    compiled segments' records come a call at a time)."""
    import lcons.switching as switching_module

    def scenario():  # afresh each time: a problem keeps its switching graph's laws built
        return load_scenario(CONFIGS / "obj1.yaml", [
            "integrator.t_final=3", "graph.kind=complete", "graph.failures={rate_hz: 3.0, mean_outage_s: 0.3, seed: 5}",
            f"integrator.backend={backend}", "output.every=5", *steps]).problem

    assert scenario().schedule.n_topologies > 2 * switching_module.KEPT_LAWS
    kept = switching_module._kept
    real_evaluate = simulate_module._evaluate_chunk
    held = []

    def evaluate(law, record_laws, times, state):
        held.append(len(set(map(id, record_laws))))
        return real_evaluate(law, record_laws, times, state)

    monkeypatch.setattr(simulate_module, "_evaluate_chunk", evaluate)

    def builds(chunked: bool) -> int:
        made = []
        problem = scenario()

        def counting(cache, key, make, most=None):  # a run's own caches and its base law's shared one
            return kept(cache, key, lambda: made.append(key) or make(), most)

        with monkeypatch.context() as m:
            m.setattr(switching_module, "_kept", counting)
            if not chunked:
                m.setattr(simulate_module, "chunkable", lambda *args: False)
            assert simulate(problem).status == "completed"
        return made

    assert builds(True) == builds(False)  # the same laws and steppers, in the same order
    assert max(held) == switching_module.KEPT_LAWS
