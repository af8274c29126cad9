"""Integration across graph switches (lcons.switching through lcons.simulate): a one-segment
schedule is the static run, a switch is a restart on the new graph, the linear loop on R^n
matches its piecewise closed form, objective II keeps its conserved sum across switches (a
disconnected segment included), objective III runs with agents cut off from the reference."""

import dataclasses

import numpy as np
import pytest
from scipy.linalg import expm

from lcons import graphs
from lcons.error_functions import QuadraticErrorRn, default_error_function
from lcons.graphs import CommunicationGraph
from lcons.groups import SE3, SO3, Rn
from lcons.mechanics import Agents
from lcons.objectives import Gains, PositionConsensus, ReferenceTracking, VelocityConsensus
from lcons.reference import Reference, sinusoid
from lcons.schedule import GraphSchedule
from lcons.simulate import Problem, simulate

DT = 1.0 / 128  # a power of two: grids from different starts share their times exactly
KEYS = ("agents/g", "agents/v", "agents/u", "metrics/lyapunov")


def law_on(cls, G, graph, n, rng, reference=None):
    inertia = rng.uniform(0.5, 2.0, (n, G.dim))[:, :, None] * np.eye(G.dim)  # (n, m, m): no n = m ambiguity
    agents = Agents.build(G, n, inertia, rng.uniform(0.5, 2.0, n))
    return cls(agents, graph, default_error_function(G), Gains.build(G.dim, 1.5, 1.2), reference)


def initial(G, n, rng, scale=0.8):
    return G.exp(scale * rng.normal(size=(n, G.dim))), 0.3 * rng.normal(size=(n, G.dim))


def broken_path(n, cut):
    return CommunicationGraph.undirected(n, [(i, i + 1) for i in range(n - 1) if i != cut])


def assert_same_run(a, b, keys=KEYS):
    np.testing.assert_array_equal(a["time"], b["time"])
    for k in keys:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)


@pytest.mark.parametrize("backend", ["numpy", "compiled"])
@pytest.mark.parametrize("adaptive", [False, True], ids=["rk4", "dop853"])
def test_a_one_segment_schedule_is_the_static_run(adaptive, backend, rng):
    n = 5
    law = law_on(VelocityConsensus, SO3, graphs.random_tree(n, 2), n, rng)
    g0, v0 = initial(SO3, n, rng)
    run = dict(method="dop853", rtol=1e-8, output_dt=0.05) if adaptive else dict(method="rk4", dt=DT, record_every=8)
    p = Problem(law, g0, v0, t_final=2.0, backend=backend, **run)
    static = simulate(p)
    switched = simulate(dataclasses.replace(p, schedule=GraphSchedule.static(law.graph)))
    assert_same_run(static, switched)
    np.testing.assert_array_equal(switched["metrics/active_edges"], n - 1)


@pytest.mark.slow
@pytest.mark.parametrize("objective", [1, 3])
def test_a_switch_is_a_restart_on_the_new_graph_fixed_steps(objective, rng):
    """Bit for bit: the switched run equals the first graph's run to t_s continued from its state
    on the second graph, with t_s on the step grid and, cut there, off it."""
    n = 6
    if objective == 1:
        A, B = graphs.path(n), graphs.star(n)
        ref = None
        cls = PositionConsensus
    else:
        A, B = graphs.path(n, directed=True), graphs.star(n, directed=True)
        ref = Reference(SO3.exp(rng.normal(size=3)), sinusoid([0.1, 0.2, 0.1], 0.2))
        cls = ReferenceTracking
    law = law_on(cls, SO3, A, n, rng, ref)
    g0, v0 = initial(SO3, n, rng)
    base = Problem(law, g0, v0, method="rk4", dt=DT, t_final=2.0, record_every=1)
    for t_s in (1.0, 1.0 + DT / 3):
        run = simulate(dataclasses.replace(base, schedule=GraphSchedule.piecewise([(0.0, A), (t_s, B)])))
        first = simulate(dataclasses.replace(base, t_final=1.0))
        state = (first["agents/g"][-1], first["agents/v"][-1], first["reference/g"][-1] if ref else None)
        law_b = law.on_graph(B)
        if t_s > 1.0:  # the step over the switch is cut at it: one step on A, one on B
            from lcons.integrators import RK4, RKMK, State

            stepper = RKMK(SO3, RK4)
            driven = None if ref is None else ref.velocity.value
            s = stepper.step(law.rhs, 1.0, t_s - 1.0, State(*state), driven)
            s = stepper.step(law_b.rhs, t_s, 1.0 + DT - t_s, s, driven)
            state, start = (s.g, s.v, s.g_driven), 1.0 + DT
        else:
            start = 1.0
        k = int(round(start / DT))
        rest = Problem(law_b, state[0], state[1], method="rk4", dt=DT, t0=start, t_final=2.0, record_every=1)
        if ref is not None:
            rest = dataclasses.replace(rest, law=ReferenceTracking(law_b.agents, B, law_b.psi, law_b.gains,
                                                                   Reference(state[2], ref.velocity)))
        second = simulate(rest)
        np.testing.assert_array_equal(run["agents/g"][k:], second["agents/g"])
        np.testing.assert_array_equal(run["agents/v"][k:], second["agents/v"])
        np.testing.assert_array_equal(run["agents/g"][: int(1.0 / DT) + 1], first["agents/g"])


def test_a_switch_is_a_restart_on_the_new_graph_adaptive(rng):
    n = 6
    A, B = graphs.path(n), broken_path(n, 2)
    law = law_on(VelocityConsensus, SO3, A, n, rng)
    g0, v0 = initial(SO3, n, rng)
    base = Problem(law, g0, v0, method="dop853", rtol=1e-9, t_final=2.0, output_dt=0.1)
    run = simulate(dataclasses.replace(base, schedule=GraphSchedule.piecewise([(0.0, A), (0.95, B)])))
    first = simulate(dataclasses.replace(base, t_final=0.95, output_dt=0.95))
    rest = simulate(Problem(law.on_graph(B), first["agents/g"][-1], first["agents/v"][-1], method="dop853", rtol=1e-9,
                            t0=0.95, t_final=2.0, output_dt=0.05))
    # records at 1.0, 1.1, ..., 2.0 of the switched run are the restarted run's at 0.95 + 0.05 (2k + 1)
    for key in ("agents/g", "agents/v"):
        np.testing.assert_allclose(run[key][10:], rest[key][1::2], rtol=0, atol=1e-13)
    np.testing.assert_array_equal(run["time"], np.round(np.linspace(0, 2, 21), 12))


def test_the_linear_loop_on_rn_matches_its_piecewise_closed_form(rng):
    """Objective I on R^2 is linear: z' = M_k z on segment k, z(t) = expm(M_k (t - t_k)) z(t_k)."""
    n, m = 5, 2
    G = Rn(m)
    P = np.array([0.7, 1.3])
    agents = Agents.build(G, n, rng.uniform(0.5, 2.0, (n, m)), rng.uniform(0.5, 2.0, n))
    R_diss = np.array([[1.2, 0.3], [0.3, 0.8]])
    Kp = 1.4
    schedule = GraphSchedule.piecewise([(0.0, graphs.path(n)), (0.7, broken_path(n, 1)), (1.9, graphs.star(n, 2)),
                                        (2.6, graphs.complete(n))])
    law = PositionConsensus(agents, schedule.graph_at(0.0), QuadraticErrorRn(G, P), Gains.build(m, Kp, 0.0, R_diss))
    x0, v0 = rng.normal(size=(n, m)), rng.normal(size=(n, m))
    p = Problem(law, G.exp(x0), v0, method="dop853", rtol=1e-12, atol=1e-14, t_final=3.5, output_dt=0.25,
                schedule=schedule, backend="numpy")
    result = simulate(p)
    Dinv = np.zeros((n * m, n * m))
    for i in range(n):
        Dinv[i * m:(i + 1) * m, i * m:(i + 1) * m] = np.linalg.inv(agents.alpha[i] * agents.inertia[i])

    def M(graph):
        L = np.diag(graph.degree) - np.zeros((n, n))
        L[graph.receiver, graph.sender] -= 1.0
        top = np.hstack([np.zeros((n * m, n * m)), np.eye(n * m)])
        bottom = np.hstack([-Kp * Dinv @ np.kron(L, np.diag(P)), -Dinv @ np.kron(np.eye(n), R_diss)])
        return np.vstack([top, bottom])

    z = np.concatenate([x0.reshape(-1), v0.reshape(-1)])
    t_prev, expected = 0.0, []
    bounds = list(schedule.segment_bounds(3.5))
    for t in result["time"]:
        while t > t_prev:
            k = schedule.segment_at(t_prev)
            t_next = min(t, bounds[k][1])
            z = expm(M(schedule.graph(schedule.topology_of[k])) * (t_next - t_prev)) @ z
            t_prev = t_next
        expected.append(z.copy())
    expected = np.array(expected)
    x = result["agents/g"][:, :, :m, m]
    np.testing.assert_allclose(x.reshape(len(expected), -1), expected[:, : n * m], rtol=0, atol=1e-10)
    np.testing.assert_allclose(result["agents/v"].reshape(len(expected), -1), expected[:, n * m:], rtol=0, atol=1e-10)


@pytest.mark.parametrize("G", [SO3, pytest.param(SE3, marks=pytest.mark.slow)], ids=["SO3", "SE3"])
def test_objective_ii_conserves_the_sum_of_spatial_velocities_across_switches(G, rng):
    """sum_i Ad(g_i) v_i: L^+ returns spatial accelerations of zero sum on each component, so
    the sum is constant on every segment, connected or not, and switches do not move it."""
    n = 5
    schedule = GraphSchedule.periodic([graphs.path(n), broken_path(n, 2), graphs.star(n), broken_path(n, 0)], 0.4, 0.0, 3.0)
    law = law_on(VelocityConsensus, G, schedule.graph_at(0.0), n, rng)
    g0, v0 = initial(G, n, rng)
    r = simulate(Problem(law, g0, v0, method="dop853", rtol=1e-10, t_final=3.0, output_dt=0.05, schedule=schedule,
                         backend="numpy"))
    assert r.status == "completed" and schedule.n_segments == 8
    spatial = np.sum(G.act(r["agents/g"], r["agents/v"]), axis=1)
    drift = np.max(np.abs(spatial - spatial[0]))
    assert drift < 1e-9 * np.max(np.abs(spatial[0])), drift
    assert set(r["metrics/active_edges"]) == {n - 1, n - 2}


@pytest.mark.slow
def test_objective_iii_with_agents_cut_off_from_the_reference(rng):
    """In a segment where agent 3 (0-based 2) has no incoming link and 4 hears only from 3, the
    run goes on: 3 holds its body velocity (nothing to follow, v' = 0), 4 follows 3 alone."""
    n = 4
    tree = graphs.path(n, directed=True)  # r -> 0 -> 1 -> 2 -> 3
    cut = CommunicationGraph.directed_from_arcs(n, [(n, 0), (0, 1), (2, 3)])
    schedule = GraphSchedule.piecewise([(0.0, tree), (1.0, cut), (2.0, tree)])
    check = schedule.check(3.0)
    assert check.segments[1].unreached == (2, 3) and check.jointly_connected
    ref = Reference(SO3.exp(rng.normal(size=3)), sinusoid([0.1, 0.2, 0.1], 0.2))
    law = law_on(ReferenceTracking, SO3, tree, n, rng, ref)
    g0, v0 = initial(SO3, n, rng)
    for backend in ("numpy", "compiled"):
        r = simulate(Problem(law, g0, v0, method="rk4", dt=DT, t_final=3.0, record_every=1, schedule=schedule,
                             backend=backend))
        assert r.status == "completed"
        t = r["time"]
        inside = (t > 1.0) & (t <= 2.0)
        v2 = r["agents/v"][inside, 2]
        np.testing.assert_allclose(v2, np.broadcast_to(v2[0], v2.shape), rtol=0, atol=1e-14)
        assert np.ptp(r["agents/v"][inside, 3], axis=0).max() > 1e-3  # agent 4 still moves under 3's feedback
        cut_off = r["metrics/cut_off"]  # recorded: who had no path from the reference, when (right-continuous)
        during = (t >= 1.0) & (t < 2.0)
        np.testing.assert_array_equal(cut_off[during], np.broadcast_to([0, 0, 1, 1], (during.sum(), 4)))
        assert not cut_off[~during].any()


def test_numpy_and_compiled_agree_across_switches_and_topologies_are_built_once(rng):
    n = 6
    schedule = GraphSchedule.periodic([graphs.path(n), broken_path(n, 2)], 0.3, 0.0, 2.0)
    law = law_on(VelocityConsensus, SO3, schedule.graph_at(0.0), n, rng)
    g0, v0 = initial(SO3, n, rng)
    runs = {}
    for backend in ("numpy", "compiled"):
        p = Problem(law, g0, v0, method="dop853", rtol=1e-9, t_final=2.0, output_dt=0.1, schedule=schedule, backend=backend)
        runs[backend] = simulate(p)
        assert sorted(p.switched._laws) == [0, 1]  # 7 segments, 2 topologies, 2 laws (and 2 L^+)
    for key in ("agents/g", "agents/v"):
        np.testing.assert_allclose(runs["compiled"][key], runs["numpy"][key], rtol=0, atol=1e-10)


@pytest.mark.parametrize("backend", ["numpy", "compiled"])
def test_runs_on_one_base_law_share_its_segment_laws(backend, rng, monkeypatch):
    """A sweep's members of one point run on their point's law, each with its own link failures:
    the laws (and compiled layouts) of the topologies they meet are built once for all of them, and
    each run is the one it is with laws of its own, bit for bit."""
    from lcons.kernels.law import CompiledLaw

    n = 4
    base = graphs.path(n)
    law = law_on(PositionConsensus, SO3, base, n, rng)
    g0, v0 = initial(SO3, n, rng)
    laid_out = []
    init = CompiledLaw.__init__
    monkeypatch.setattr(CompiledLaw, "__init__", lambda self, each: laid_out.append(each) or init(self, each))
    runs, problems = [], []
    for seed in (1, 2):
        schedule = GraphSchedule.link_failures(base, 2.0, 0.5, seed=seed, t0=0.0, t_final=4.0)
        problems.append(Problem(law, g0, v0, method="rk4", dt=DT, t_final=4.0, record_every=8, schedule=schedule,
                                backend=backend))
        runs.append(simulate(problems[-1]))
    first, second = (p.switched for p in problems)
    keys = {first.schedule.topology_key(k): k for k in range(first.schedule.n_topologies)}
    common = [(keys[key], k) for k in range(second.schedule.n_topologies)
              if (key := second.schedule.topology_key(k)) in keys]
    assert len(common) >= 2
    for k1, k2 in common:
        assert first.law(k1) is second.law(k2)
    if backend == "compiled":  # each distinct graph laid out once over both runs (the base's included)
        met = {s.schedule.topology_key(k) for s in (first, second) for k in range(s.schedule.n_topologies)}
        met.add((n, False, first.schedule.links.tobytes()))  # every link up: the base law itself
        assert len(laid_out) == len(set(map(id, laid_out))) == len(met)
    own = law._remade(law.agents, law.graph, False)  # the same law, nothing built from it yet
    assert_same_run(runs[1], simulate(dataclasses.replace(problems[1], law=own)))


def test_a_large_or_hybrid_law_keeps_nothing_built_from_it(rng):
    """What is built from a law is kept with it only up to MEMO_MAX_AGENTS agents and without a
    memory of its own: a large law's builds are large and a small part of its run."""
    from lcons.objectives import base as law_module

    def made_times(law):
        made = []
        for _ in range(2):
            law.remembered("key", lambda: made.append(1))
        return len(made)

    small = law_on(PositionConsensus, SO3, graphs.path(4), 4, rng)
    n = law_module.MEMO_MAX_AGENTS + 1
    large = law_on(PositionConsensus, SO3, graphs.path(n), n, rng)
    assert made_times(small) == 1 and made_times(large) == 2
    small.hybrid = True
    assert made_times(small) == 2


@pytest.mark.slow
def test_many_topologies_keep_a_bounded_number_of_laws(rng):
    """Random failures make a new graph at nearly every switch: laws are built as needed and only
    the last few are kept, while the run stays the same as one with every law kept."""
    from lcons import switching

    n = 8
    base = graphs.random_tree(n, 4)
    schedule = GraphSchedule.link_failures(base, 2.0, 0.3, seed=2, t0=0.0, t_final=3.0)
    assert schedule.n_topologies > 3 * switching.KEPT_LAWS
    law = law_on(VelocityConsensus, SO3, base, n, rng)
    g0, v0 = initial(SO3, n, rng)
    p = Problem(law, g0, v0, method="rk4", dt=DT, t_final=3.0, record_every=16, schedule=schedule, backend="numpy")
    bounded = simulate(p)
    assert len(p.switched._laws) <= switching.KEPT_LAWS
    keep_all = switching.KEPT_LAWS
    try:
        switching.KEPT_LAWS = 10**6
        q = dataclasses.replace(p)
        unbounded = simulate(q)
        assert len(q.switched._laws) == schedule.n_topologies
    finally:
        switching.KEPT_LAWS = keep_all
    assert_same_run(bounded, unbounded)


SEGMENT_CASES = {  # name: (law class, method, records: output_dt or every k accepted steps, first_step)
    "I dop853 output times": (PositionConsensus, "dop853", {"output_dt": 0.05}, None),
    "II dopri5 every 3 steps": (VelocityConsensus, "dopri5", {"record_every": 3}, None),
    "III dop853 output times": (ReferenceTracking, "dop853", {"output_dt": 0.05}, None),
    "I dopri5 first step given": (PositionConsensus, "dopri5", {"output_dt": 0.1}, 1e-3),
}


@pytest.mark.parametrize("small_calls", [False, True], ids=["whole", "calls of 3 steps, 2 records"])
@pytest.mark.parametrize("case", SEGMENT_CASES)
def test_compiled_segments_are_the_python_restarts_bit_for_bit(case, small_calls, monkeypatch, rng):
    """A switching graph's segments run in compiled stretches (loops.segments_run, more topologies than a
    stretch holds) give the run of Python restarting each segment on the compiled stepper (the
    definition): every dataset, the evaluation and step counts, bit for bit; also when every call is cut
    short by its step budget or its record buffer (small_calls), so that calls end inside segments."""
    from lcons import switching
    from lcons.kernels import stepper as stepper_module
    from lcons.kernels.stepper import FusedRKMK

    cls, method, records, first_step = SEGMENT_CASES[case]
    n = 5
    directed = cls is ReferenceTracking
    if directed:  # an out-tree from the reference (node n), and its links that fail
        base = CommunicationGraph.directed_from_arcs(n, [(n, 0), (0, 1), (1, 2), (0, 3), (3, 4), (n, 2), (2, 4)])
        reference = Reference(SO3.exp(np.array([0.2, -0.1, 0.3])), sinusoid([0.1, 0.2, 0.1], [0.5, 0.3, 0.2], [0, 1, 2]))
    else:
        base, reference = graphs.complete(n), None
    schedule = GraphSchedule.link_failures(base, 2.0, 0.3, seed=3, t0=0.0, t_final=3.0)
    assert schedule.n_topologies > switching.KEPT_LAWS and schedule.n_segments > 30
    law = law_on(cls, SO3, schedule.graph_at(0.0), n, rng, reference)
    g0, v0 = initial(SO3, n, rng)
    p = Problem(law, g0, v0, method=method, rtol=1e-8, t_final=3.0, schedule=schedule, backend="compiled", **records)
    if first_step is not None:
        from lcons import simulate as simulate_module

        real = simulate_module._adaptive_integrator

        def given(*args, **kwargs):
            integ = real(*args, **kwargs)
            integ.first_step = first_step
            return integ

        monkeypatch.setattr(simulate_module, "_adaptive_integrator", given)
    if small_calls:
        monkeypatch.setattr(stepper_module, "ADVANCE_AGENT_STEPS", 3 * n * 12 // 4)  # a budget of ~3 attempts
        monkeypatch.setattr(stepper_module, "RECORDS_PER_CALL", 2)
    compiled = simulate(dataclasses.replace(p))
    monkeypatch.setattr(FusedRKMK, "segments_loop", lambda *args, **kwargs: None)
    python = simulate(dataclasses.replace(p))
    assert compiled.status == python.status == "completed" and len(compiled["time"]) > 30
    assert sorted(compiled.datasets) == sorted(python.datasets)
    for key in python.datasets:
        np.testing.assert_array_equal(compiled[key], python[key], err_msg=key)
    for key in ("rhs_evaluations", "steps_accepted", "steps_rejected", "n_records"):
        assert compiled.attrs.get(key) == python.attrs.get(key), key
