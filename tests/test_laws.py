"""Control laws as a layer (issue #18): the chordal baseline beside the paper's laws.

Each claim is checked against an independent reduction: on SO(3) with P = I, alpha = 1 and an
isotropic inertia the chordal law of objective I *is* the paper's (the gyroscopic term vanishes,
the chordal gradient at matched gains is the trace function's), two bodies turning about one
principal axis reduce to a scalar ODE solved by scipy, on R^n both laws are linear and are
checked against the matrix exponential, the energy never increases and its closed-form rate is
its derivative, a common left rotation rotates the whole run, batches equal their members.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import scipy.integrate
import scipy.linalg

from lcons import graphs
from lcons.ensemble import simulate_ensemble
from lcons.error_functions import TraceErrorSO3
from lcons.groups import SE2, SE3, SO2, SO3, Rn
from lcons.mechanics import Agents
from lcons.objectives import ChordalError, ChordalPosition, ChordalVelocity, Gains, PositionConsensus, law_class
from lcons.sampling import random_states
from lcons.scenario import load_scenario
from lcons.simulate import Problem, resolve_backend, simulate
from lcons.testing import check_error_function

ROOT = Path(__file__).resolve().parent.parent


def _law(Law, G, n, inertia, graph, Kp=1.0, KD=2.0, **options):
    return Law(Agents.build(G, n, inertia), graph, Law.potential(G), Gains.build(G.dim, Kp, KD), options=options)


#: the baselines, each with its settings, and the groups it runs on (quaternion: SO(3) only)
BASELINES = {"chordal": {}, "geodesic": {}, "geodesic-reshaped": {"reshape": {"rho_rad": 0.8}}, "quaternion": {},
             "quaternion-hysteresis": {"lifting": "hysteresis", "delta": 0.2}}


#: the baselines the fast path runs each test on (one smooth, one hybrid); the rest are marked slow
FAST = ("chordal", "quaternion-hysteresis")


def _baselines_by_objective():
    """(name, objective) pairs: the fast path keeps chordal for both and the hybrid law for objective I."""
    return [pytest.param(name, objective, id=f"{name}-{objective}",
                         marks=[] if name == "chordal" or (name in FAST and objective == 1) else [pytest.mark.slow])
            for name in BASELINES for objective in (1, 2)]


def _family(name: str) -> str:
    return name.split("-")[0]


@pytest.mark.parametrize("G", [SO3, SO2, SE3, SE2, Rn(3)], ids=lambda G: G.name)
def test_the_chordal_potential_passes_the_harness_and_is_the_groups_own_at_unit_weights(G):
    """The generic formulas (``closed_form=False``) against the group's own error function, which
    then evaluates it: the same function on every built-in group."""
    generic = ChordalError(G, closed_form=False)
    check_error_function(generic).raise_if_failed()
    g = G.exp(np.random.default_rng(1).normal(size=(50, G.dim)))
    w = np.random.default_rng(2).normal(size=(50, G.dim))
    own = G.error_function()  # unit weights
    assert np.allclose(generic.value(g), own.value(g), rtol=1e-12, atol=1e-15)
    assert np.allclose(generic.grad(g), own.grad(g), rtol=1e-12, atol=1e-14)
    assert np.allclose(generic.hessvec(g, w), own.hessvec(g, w), rtol=1e-12, atol=1e-14)
    psi = ChordalError(G)
    assert psi.tau_L == own.tau_L and np.array_equal(psi.grad(g), own.grad(g))
    check_error_function(psi).raise_if_failed()


def test_chordal_is_refused_where_it_is_not_symmetric():
    import sys

    sys.path.insert(0, str(ROOT / "docs" / "examples"))
    try:
        from heisenberg import Heisenberg
    finally:
        sys.path.remove(str(ROOT / "docs" / "examples"))
    with pytest.raises(ValueError, match="not symmetric on H3"):
        ChordalError(Heisenberg())


@pytest.mark.slow  # ~0.7 s: the fast path stays near a minute
def test_on_so3_with_isotropic_inertia_chordal_objective_i_is_the_papers_law():
    n = 5
    g0, v0 = random_states(SO3, n, seed=4, max_angle_deg=150, max_omega_deg_s=40)
    graph = graphs.random_tree(n, 2)
    runs = []
    for Law in (PositionConsensus, ChordalPosition):
        psi = ChordalError(SO3) if Law is ChordalPosition else TraceErrorSO3((1.0, 1.0, 1.0))
        law = Law(Agents.build(SO3, n, [0.7, 0.7, 0.7]), graph, psi, Gains.build(3, 1.5, 0.8))
        runs.append(simulate(Problem(law, g0, v0, method="rk4", dt=5e-3, t_final=4.0, record_every=40, backend="numpy")))
    paper, chordal = runs
    # the same torques up to round-off: the gradients agree to 1e-16 and no gyroscopic term acts (the
    # runs diverge from each other no faster than the closed loop's Lyapunov exponent allows: 1e-12 holds over 4 s)
    for key in ("agents/g", "agents/v", "agents/u", "metrics/lyapunov"):
        assert np.max(np.abs(paper[key] - chordal[key])) < 1e-12, key
    # and with a non-isotropic inertia they differ: the paper's law cancels w x J w, chordal does not
    law = ChordalPosition(Agents.build(SO3, n, [0.23, 0.28, 0.35]), graph, ChordalError(SO3), Gains.build(3, 1.5, 0.8))
    paper_law = PositionConsensus(Agents.build(SO3, n, [0.23, 0.28, 0.35]), graph, TraceErrorSO3(), Gains.build(3, 1.5, 0.8))
    from lcons.integrators.rkmk import State

    s = State(g0, v0)
    assert np.max(np.abs(law.acceleration(0.0, s) - paper_law.acceleration(0.0, s))) > 1e-3


def _about_z(angles, rates):
    g = SO3.exp(np.array([[0.0, 0.0, a] for a in angles]))
    return g, np.array([[0.0, 0.0, w] for w in rates])


def _coupling(name: str, phi: float) -> float:
    """The torque about z on body 1 per unit Kp, for a relative rotation by phi in (-pi, pi) about z."""
    if _family(name) == "chordal":
        return -np.sin(phi)
    if name == "geodesic":
        return -phi
    if name == "geodesic-reshaped":  # theta inside rho = 0.8; beyond, rho cos^2(pi/2 (theta - rho)/(pi - rho))
        a, rho = abs(phi), 0.8
        slope = a if a <= rho else rho * np.cos(0.5 * np.pi * (a - rho) / (np.pi - rho)) ** 2
        return -np.sign(phi) * slope
    return -2.0 * np.sin(phi / 2.0)  # the quaternion's vector part, matched (both liftings: no half-turn here)


@pytest.mark.parametrize("objective", [1, 2])
@pytest.mark.parametrize("name", [pytest.param(n, marks=[pytest.mark.slow] if "hysteresis" in n else [], id=n)
                                  for n in BASELINES])  # no half-turn is crossed: hysteresis is memoryless here
def test_two_bodies_about_a_principal_axis_reduce_to_a_scalar_ode(name, objective):
    """Rotations about a common principal axis z: R_12 is a rotation by phi = theta_1 - theta_2, each
    law's gradient is c(phi) e_z (chordal sin phi, geodesic phi or its reshaping, quaternion
    2 sin(phi/2)), the gyroscopic term vanishes (w x J w = 0 for w along a principal axis), and the
    relative velocity is w_1 - w_2:
    J theta_i'' = Kp c(theta_i - theta_j) - KD (theta_i' or theta_i' - theta_j')."""
    J, Kp, KD = 0.35, 1.3, 0.6
    Law = law_class(_family(name), objective)
    law = _law(Law, SO3, 2, [0.23, 0.28, J], graphs.path(2), Kp, KD, **BASELINES[name])
    # chordal is smooth: it may cross the half-turn; the others stay inside it (|phi| < 2.6 here)
    theta0, rate0 = ([2.5, -0.4], [0.3, -1.1]) if _family(name) == "chordal" else ([1.5, -0.4], [0.3, -0.5])
    g0, v0 = _about_z(theta0, rate0)
    T = 8.0
    out = simulate(Problem(law, g0, v0, method="dop853", rtol=1e-12, atol=1e-14, t_final=T, output_dt=0.5, backend="numpy"))

    def rhs(t, y):
        th1, th2, w1, w2 = y
        d1 = w1 if objective == 1 else w1 - w2
        d2 = w2 if objective == 1 else w2 - w1
        c = _coupling(name, th1 - th2)
        return [w1, w2, (Kp * c - KD * d1) / J, (-Kp * c - KD * d2) / J]

    ref = scipy.integrate.solve_ivp(rhs, (0, T), theta0 + rate0, method="DOP853", rtol=1e-13, atol=1e-14,
                                    t_eval=out["time"])
    if _family(name) != "chordal":
        assert np.max(np.abs(ref.y[0] - ref.y[1])) < 2.6
    theta = np.arctan2(out["agents/g"][:, :, 1, 0], out["agents/g"][:, :, 0, 0])
    wrapped = np.angle(np.exp(1j * (theta - ref.y[:2].T)))
    assert np.max(np.abs(wrapped)) < 1e-9
    assert np.max(np.abs(out["agents/v"][:, :, 2] - ref.y[2:].T)) < 1e-9
    assert np.max(np.abs(out["agents/v"][:, :, :2])) == 0.0  # nothing leaves the axis


@pytest.mark.parametrize("objective", [1, 2])
@pytest.mark.parametrize("family", ["chordal", "geodesic"])
def test_on_rn_the_baselines_are_linear_second_order_consensus(family, objective):
    """On R^n: M x'' = -Kp L x - KD x' (objective I) or -KD L x' (II), per coordinate; the run is the
    matrix exponential of that linear system to 1e-10 (|x|^2/2 is both the chordal and the geodesic
    potential there)."""
    n, G = 4, Rn(2)
    M = np.array([1.0, 2.0, 0.5, 1.5])
    graph = graphs.CommunicationGraph.undirected(n, [(0, 1), (1, 2), (2, 3), (3, 0)])
    Kp, KD = 1.2, 0.7
    law = _law(law_class(family, objective), G, n, M[:, None] * np.ones(2), graph, Kp, KD)
    rng = np.random.default_rng(3)
    x0, v0 = rng.normal(size=(n, 2)), rng.normal(size=(n, 2))
    T = 5.0
    out = simulate(Problem(law, G.exp(x0), v0, method="dop853", rtol=1e-12, atol=1e-14, t_final=T, output_dt=1.0,
                           backend="numpy"))
    L = np.diag(graph.degree) - _adjacency(graph)
    Minv = np.diag(1.0 / M)
    damping = KD * (np.eye(n) if objective == 1 else L)
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-Kp * Minv @ L, -Minv @ damping]])
    for k, t in enumerate(out["time"]):
        y = scipy.linalg.expm(A * t) @ np.concatenate([x0, v0])  # both coordinates at once: (2n, 2)
        assert np.max(np.abs(out["agents/g"][k][:, :-1, -1] - y[:n])) < 1e-10
        assert np.max(np.abs(out["agents/v"][k] - y[n:])) < 1e-10


def _adjacency(graph) -> np.ndarray:
    A = np.zeros((graph.n_agents, graph.n_agents))
    A[graph.receiver, graph.sender] = 1.0
    return A


def _baseline_cases(groups=(SO3, SE3)):
    """(name, group) pairs: every baseline on SO(3), those that run there on SE(3) too (slow)."""
    cases = []
    for name in BASELINES:
        for G in groups:
            if G is not SO3 and (_family(name) == "quaternion" or "reshaped" in name):
                continue
            # the fast path keeps one smooth and one hybrid law (each ~0.5-0.8 s); the rest are slow
            marks = [pytest.mark.slow] if G is not SO3 or name not in ("chordal", "quaternion-hysteresis") else []
            cases.append(pytest.param(name, G, marks=marks, id=f"{name}-{G.name}"))
    return cases


@pytest.mark.parametrize("objective", [1, pytest.param(2, marks=pytest.mark.slow)])
@pytest.mark.parametrize("name, G", _baseline_cases())
def test_the_energy_never_increases_and_its_rate_is_its_derivative(name, G, objective):
    n = 4
    Law = law_class(_family(name), objective)
    inertia = [0.23, 0.28, 0.35] if G is SO3 else [1.0, 1.5, 2.0, 0.23, 0.28, 0.35]
    law = _law(Law, G, n, inertia, graphs.path(n), 1.0, 0.8, **BASELINES[name])
    g0, v0 = random_states(G, n, seed=9, max_angle_deg=170, max_omega_deg_s=60, max_position=2.0, max_velocity=0.5)
    out = simulate(Problem(law, g0, v0, method="dop853", rtol=1e-11, atol=1e-13, t_final=5.0, output_dt=0.01, backend="numpy"))
    V, rate, t = out["metrics/lyapunov"], out["metrics/lyapunov_rate"], out["time"]
    # objective I: dV/dt = -v.R v <= 0 exactly; objective II on SO(3): -1/2 sum |w_ij|^2 KD <= 0
    if objective == 1 or G is SO3:
        assert np.all(rate <= 1e-14) and np.all(np.diff(V) <= 1e-10 * V[0])
    assert V[-1] < V[0]
    # the closed-form rate against a fourth-order central difference of the recorded energy
    # (h = 0.01 s: truncation h^4/30 |V^(5)|, well below the tolerance here; a wrong rate is off by O(1)).
    # Where a non-smooth law crosses its half-turn (or a hysteretic one jumps) V is not differentiable:
    # the difference is taken where the four neighbours are in one smooth piece (|V'| bounded)
    h = t[1] - t[0]
    fd = (-V[4:] + 8 * V[3:-1] - 8 * V[1:-3] + V[:-4]) / (12 * h)
    err = np.abs(fd - rate[2:-2])
    smooth = err < 1e-4 * np.max(np.abs(rate))
    assert np.mean(smooth) >= (1.0 if _family(name) == "chordal" else 0.97), np.sort(err)[-10:]


@pytest.mark.parametrize("name, objective", _baselines_by_objective())
def test_a_common_left_rotation_rotates_the_whole_run(name, objective):
    """The baselines use relative attitudes only: Q g_i(0) gives Q g_i(t), the same velocities."""
    n = 5
    law = _law(law_class(_family(name), objective), SO3, n, [0.23, 0.28, 0.35], graphs.star(n), 1.0, 1.0,
               **BASELINES[name])
    g0, v0 = random_states(SO3, n, seed=2, max_angle_deg=120, max_omega_deg_s=30)
    Q = SO3.exp([0.3, -2.0, 0.9])
    runs = [simulate(Problem(law, g, v0, method="rk4", dt=1e-2, t_final=2.0, record_every=20, backend="numpy"))
            for g in (g0, Q @ g0)]
    assert np.max(np.abs(Q @ runs[0]["agents/g"] - runs[1]["agents/g"])) < 1e-12
    assert np.max(np.abs(runs[0]["agents/v"] - runs[1]["agents/v"])) < 1e-12


@pytest.mark.parametrize("name, objective", _baselines_by_objective())
def test_batched_baseline_members_equal_their_solo_runs(name, objective):
    n, B = 4, 4
    law = _law(law_class(_family(name), objective), SO3, n, [0.23, 0.28, 0.35], graphs.path(n), 1.0, 2.0,
               **BASELINES[name])
    states = [random_states(SO3, n, seed=s, max_angle_deg=170 if "hysteresis" in name else 90) for s in range(B)]
    g0, v0 = np.stack([g for g, _ in states]), np.stack([v for _, v in states])
    problem = Problem(law, g0[0], v0[0], method="rk4", dt=1e-2, t_final=1.0, record_every=10, backend="numpy")
    batch = simulate_ensemble(problem, g0, v0, "numpy")
    for b in range(B):
        solo = simulate(dataclasses.replace(problem, g0=g0[b], v0=v0[b]))
        assert np.array_equal(batch.metrics["disagreement"][:, b], solo["metrics/disagreement"])
        assert np.array_equal(batch.metrics["lyapunov"][:, b], solo["metrics/lyapunov"])


@pytest.mark.parametrize("objective", [1, 2])
@pytest.mark.parametrize("name", ["chordal", "geodesic-reshaped", "quaternion"])
def test_the_baselines_run_compiled_and_the_run_is_the_numpy_one(name, objective):
    """The compiled baseline loops against the numpy definition over a whole run (the accelerations
    themselves: tests/test_kernels.py)."""
    law = _law(law_class(_family(name), objective), SO3, 4, [0.23, 0.28, 0.35], graphs.path(4), **BASELINES[name])
    assert resolve_backend(law, "auto") == "compiled"
    g0, v0 = random_states(SO3, 4, seed=3, max_angle_deg=150, max_omega_deg_s=30)
    runs = [simulate(Problem(law, g0, v0, method="rk4", dt=1e-2, t_final=2.0, record_every=20, backend=b))
            for b in ("numpy", "compiled")]
    assert runs[1].attrs["backend"] == "compiled"
    assert np.max(np.abs(runs[0]["agents/g"] - runs[1]["agents/g"])) < 1e-12
    assert np.max(np.abs(runs[0]["metrics/lyapunov"] - runs[1]["metrics/lyapunov"])) < 1e-12


def test_the_hysteretic_lifting_runs_on_numpy_and_refuses_compiled_in_one_line():
    law = _law(law_class("quaternion", 1), SO3, 3, [1.0, 2.0, 3.0], graphs.path(3), **BASELINES["quaternion-hysteresis"])
    assert resolve_backend(law, "auto") == "numpy"
    with pytest.raises(ValueError, match="law quaternion keeps a memory .lifting: hysteresis., which runs on numpy"):
        resolve_backend(law, "compiled")


def test_a_scenario_selects_the_law_and_the_trace_says_which(tmp_path):
    from lcons.runner import run, validation_rows
    from lcons.trace import read_trace

    built = load_scenario(ROOT / "configs" / "obj2.yaml", ["controller.law=chordal", "integrator.t_final=0.5"])
    assert isinstance(built.problem.law, ChordalVelocity)
    rows = dict(validation_rows(built))
    assert rows["law"] == "chordal" and "neighbours' velocities" in rows["information"]
    assert rows["certified set"].startswith("none") and rows["theorem"].startswith("Sarlette, Sepulchre, Leonard 2009")
    run(built, tmp_path, "obj2.yaml")
    trace = read_trace(tmp_path / "trace.h5")
    assert trace.attrs["law"] == "chordal" and "metrics/coupling_residual" not in trace
    assert trace.units["metrics/lyapunov_rate"] == "W"
    paper = dict(validation_rows(load_scenario(ROOT / "configs" / "obj2.yaml")))
    assert "global Laplacian solve" in paper["information"]  # the paper's objective II is not distributed


@pytest.mark.parametrize("override, fragment", [
    (["controller.law=chordal", "controller.P=[1, 2, 3]"], "controller.P: the chordal potential has no weights"),
    (["controller.law=chordal", "agents.alpha=2"], "agents.alpha: alpha weights the paper's Lyapunov functions"),
    (["controller.law=nosuch"], "controller.law: input should be 'paper', 'chordal', 'geodesic' or 'quaternion'"),
])
def test_settings_a_law_cannot_take_are_one_line_at_their_key(override, fragment):
    from lcons.scenario import ScenarioError

    with pytest.raises(ScenarioError) as caught:
        load_scenario(ROOT / "configs" / "obj1.yaml", override)
    assert fragment in str(caught.value).lower() or fragment in str(caught.value), str(caught.value)


@pytest.mark.parametrize("topology", [pytest.param("link down", marks=pytest.mark.slow), "complete"])
@pytest.mark.parametrize("method", ["rk4", "dop853"])
def test_a_hysteretic_law_runs_on_a_switching_graph_as_the_memoryless_one_where_nothing_jumps(method, topology, tmp_path):
    """The link 2-3 of switching-obj2 goes down and comes back (or the graph becomes complete, new
    links appearing at a recorded switch); no pair nears a half-turn, so the carried quaternions keep
    p0 > 0 and the hysteretic run is the memoryless one, bit for bit (fixed steps: each switch cut;
    adaptive: each segment restarted and resumed)."""
    import yaml

    data = yaml.safe_load((ROOT / "configs" / "switching-obj2.yaml").read_text())
    if topology == "complete":
        data["graph"]["schedule"][1] = {"at": 0.5, "kind": "complete"}
    config = tmp_path / "s.yaml"
    config.write_text(yaml.safe_dump(data))
    sets = ["controller.law=quaternion", "integrator.t_final=4.5"]
    if method == "dop853":
        sets += ["integrator.method=dop853", "integrator.dt=null", "integrator.rtol=1e-8", "output.every=null",
                 "output.dt=0.05"]
    else:
        sets += ["integrator.dt=0.02", "output.every=5"]
    runs = [simulate(load_scenario(config, sets + extra).problem)
            for extra in ([], ["controller.lifting=hysteresis", "controller.delta=0.2"])]
    for key in ("agents/g", "agents/v", "metrics/lyapunov"):
        assert np.array_equal(runs[0][key], runs[1][key]), key


def _trapezoid(y, t):
    dt = np.diff(t).reshape((-1,) + (1,) * (np.ndim(y) - 1))
    return np.sum(0.5 * (y[1:] + y[:-1]) * dt, axis=0)


@pytest.mark.parametrize("G", [SO3, pytest.param(SE3, marks=pytest.mark.slow), Rn(2)], ids=lambda G: G.name)
def test_peak_input_effort_and_path_length_are_those_of_the_recorded_run(G):
    n = 4
    law = _law(PositionConsensus, G, n, np.ones(G.dim), graphs.path(n))
    g0, v0 = random_states(G, n, seed=5, max_angle_deg=120, max_omega_deg_s=30, max_position=1.0, max_velocity=0.3)
    out = simulate(Problem(law, g0, v0, method="rk4", dt=5e-3, t_final=3.0, record_every=4, backend="numpy"))
    u, v, t = out["agents/u"], out["agents/v"], out["time"]
    assert out.attrs["peak_input"] == np.max(np.linalg.norm(u, axis=-1))
    assert out.attrs["control_effort"] == pytest.approx(_trapezoid(np.sum(u * u, axis=(-2, -1)), t), rel=1e-13)
    k = G.dim - G.parts.angular
    if G.parts.angular:
        path = np.rad2deg(np.max(_trapezoid(np.linalg.norm(v[..., k:], axis=-1), t)))
        assert out.attrs["path_length_deg"] == pytest.approx(path, rel=1e-13)
    else:
        assert np.isnan(out.attrs["path_length_deg"])


@pytest.mark.slow  # ten solo runs beside two batches: about 1 s
def test_a_batch_reports_each_members_effort_as_its_solo_run_does():
    n, B = 4, 5
    for Law in (PositionConsensus, ChordalVelocity):
        law = _law(Law, SO3, n, [0.23, 0.28, 0.35], graphs.path(n))
        states = [random_states(SO3, n, seed=s, max_angle_deg=150, max_omega_deg_s=20) for s in range(B)]
        g0, v0 = np.stack([g for g, _ in states]), np.stack([v for _, v in states])
        problem = Problem(law, g0[0], v0[0], method="rk4", dt=5e-3, t_final=1.0, record_every=10, backend="numpy")
        batch = simulate_ensemble(problem, g0, v0, "numpy")
        for b in range(B):
            solo = simulate(dataclasses.replace(problem, g0=g0[b], v0=v0[b]))
            for key in ("peak_input", "control_effort", "path_length_deg"):
                assert batch.effort[key][b] == pytest.approx(solo.attrs[key], rel=1e-14, abs=0.0), (Law.law_name, key)


SWEEP_OVER_LAWS = """
name: laws-small
base: {base}
set: {{integrator.t_final: 1.0, integrator.dt: 5.0e-3, output.every: 10}}
grid:
  controller.law: [paper, chordal]
monte_carlo:
  count: 4
  seed: 3
  initial: {{distribution: haar, max_angle_deg: 150}}
"""


def test_a_sweep_over_the_law_batches_each_law_and_its_rows_equal_solo_runs(tmp_path):
    from lcons.sweep import load_plan
    from lcons.sweep.members import run_member, run_members

    path = tmp_path / "sweep.yaml"
    path.write_text(SWEEP_OVER_LAWS.format(base=ROOT / "configs" / "obj1.yaml"))
    plan = load_plan(path)
    rows = run_members(plan, list(range(len(plan))))
    assert [r["law"] for r in rows] == ["paper"] * 4 + ["chordal"] * 4
    assert all(r["batch"] == 4 for r in rows)  # each law's members integrated together
    for row in rows:
        solo = run_member(plan, plan.member(row["member"]))
        assert solo["batch"] == 1
        for column in ("final_disagreement", "lyapunov_initial", "peak_torque", "control_effort", "path_length_deg"):
            assert row[column] == pytest.approx(solo[column], rel=1e-12, abs=1e-300), column
    assert all(r["certified"] is False for r in rows[4:])  # a baseline certifies nothing
    # the laws differ where the inertia is not isotropic
    assert abs(rows[0]["control_effort"] - rows[4]["control_effort"]) > 1e-9 * rows[0]["control_effort"]


@pytest.mark.dask
@pytest.mark.slow  # a sweep through the session's cluster, then its figures: about 5 s
def test_lcons_plot_of_a_sweep_over_laws_draws_one_line_per_law(tmp_path, dask_scheduler):
    import pandas as pd
    from matplotlib.image import imread
    from typer.testing import CliRunner

    from lcons.cli import app

    path = tmp_path / "sweep.yaml"
    path.write_text(SWEEP_OVER_LAWS.format(base=ROOT / "configs" / "obj1.yaml").replace(
        "controller.law: [paper, chordal]", "controller.law: [paper, chordal]\n  monte_carlo.initial.max_angle_deg: [30, 150]"))
    out = tmp_path / "out"
    runner = CliRunner()
    result = runner.invoke(app, ["sweep", str(path), "-o", str(out), "--scheduler", dask_scheduler])
    assert result.exit_code == 0, result.stdout + result.stderr
    table = pd.read_parquet(out / "results")
    assert sorted(set(table["law"])) == ["chordal", "paper"] and table["peak_torque"].notna().all()
    result = runner.invoke(app, ["plot", str(out)])
    assert result.exit_code == 0, result.stderr
    figure = out / "sweep-controller.law-monte_carlo.initial.max_angle_deg.png"
    assert figure.exists() and imread(figure).shape[0] > 500


def test_sweep_comparisons_label_the_peak_input_with_its_unit_and_wide_axes_on_log_scales():
    from lcons.plot.sweep import _wide, input_unit

    assert input_unit(SO3) == "N m" and input_unit(SE3) == "N and N m mixed" and input_unit(Rn(2)) == "1"
    assert _wide([10, 30, 100, 1000]) and not _wide([10, 20, 180]) and not _wide([0.0, 1.0, 100.0])
