"""Real communication and actuation (lcons.plant): the theory that exists, as tests.

Delays: the exact delay margin of x'' = -Kp L x(t - tau) - KD x' on R^1, and an independent
method-of-steps solution (scipy, chunk by chunk) of the relative, received and per-link models.
Sampled data: first order in the period; with noise, the stationary covariance of the exact ZOH
discretisation. Saturation bounds, model mismatch and disturbances against closed forms.
"""

from __future__ import annotations

import dataclasses
import textwrap
from pathlib import Path

import numpy as np
import pytest
import scipy.integrate
import scipy.linalg

from lcons import graphs
from lcons.groups import SO3, Rn
from lcons.mechanics import Agents
from lcons.objectives import Gains, PositionConsensus
from lcons.plant import Actuation, Communication, Loop, Noise, RandomDisturbance, Saturation
from lcons.plant.history import hermite_weights
from lcons.scenario import load_scenario
from lcons.simulate import Problem, simulate

ROOT = Path(__file__).resolve().parent.parent


def _law(graph, G=None, Kp=1.0, KD=2.0, inertia=None):
    G = Rn(1) if G is None else G
    n = graph.n_agents
    agents = Agents.build(G, n, np.ones((n, G.dim)) if inertia is None else inertia)
    return PositionConsensus(agents, graph, PositionConsensus.potential(G), Gains.build(G.dim, Kp, KD))


def _laplacian(graph) -> np.ndarray:
    A = np.zeros((graph.n_agents, graph.n_agents))
    A[graph.receiver, graph.sender] = 1.0
    return np.diag(A.sum(1)) - A


def delay_margin(graph, Kp: float, KD: float) -> float:
    """The smallest ``tau* = phi / w`` over the nonzero Laplacian eigenvalues (the issue's formula):
    ``s = i w`` solves ``s^2 + KD s + Kp lambda e^{-s tau} = 0`` there."""
    lam = np.linalg.eigvalsh(_laplacian(graph))
    lam = lam[lam > 1e-9]
    w = np.sqrt((-KD**2 + np.sqrt(KD**4 + 4 * Kp**2 * lam**2)) / 2)
    return float(np.min(np.arctan2(KD * w, w**2) / w))


X0 = np.array([1.0, -0.5, 0.3, -0.8, 0.6])


def _problem_of(law, x0, t_final, loop=None, **integ):
    G = law.group
    n = law.agents.n
    settings = dict(method="dop853", rtol=1e-9, output_dt=0.5) if not integ else integ
    return Problem(law, G.exp(x0[:n, None] * np.ones(G.dim)), np.zeros((n, G.dim)), t_final=t_final, loop=loop,
                   backend="numpy", **settings)


def _run(law, loop, x0, t_final, **integ):
    out = simulate(_problem_of(law, x0, t_final, loop, **integ))
    assert out.status == "completed" and abs(out["time"][-1] - t_final) < 1e-9, out.message  # whole runs only
    return out


@pytest.mark.slow
@pytest.mark.parametrize("graph", [graphs.path(4), graphs.star(5)], ids=["path4", "star5"])
def test_the_delay_margin_is_exact_on_r1(graph):
    """At 0.9 of the margin the disagreement dies out; at 1.1 it grows: the rightmost mode crosses the
    imaginary axis at tau* (path of 4: 0.687 s, star of 5: 0.392 s at Kp = 1, KD = 2)."""
    Kp, KD = 1.0, 2.0
    tau = delay_margin(graph, Kp, KD)
    law = _law(graph, Kp=Kp, KD=KD)
    finals = {}
    for factor in (0.9, 1.1):
        loop = Loop(law, communication=Communication(delays=np.full(graph.n_edges, factor * tau)))
        out = _run(law, loop, X0, 100 * tau)
        d, t = out["metrics/disagreement"], out["time"]
        early, late = d[t <= 10 * tau].max(), d[t >= 85 * tau].max()
        finals[factor] = late / early
    assert finals[0.9] < 0.1, finals  # measured 0.02 (path), 0.03 (star)
    assert finals[1.1] > 5.0, finals  # measured 13.5 (path), 15 (star)


def test_the_delay_margin_formula_matches_the_characteristic_equation():
    """At tau*, ``s = i w`` is a root of ``s^2 + KD s + Kp lambda e^{-s tau}`` for the critical eigenvalue."""
    graph, Kp, KD = graphs.path(4), 1.3, 0.7
    tau = delay_margin(graph, Kp, KD)
    lam = np.linalg.eigvalsh(_laplacian(graph))
    lam = lam[lam > 1e-9]
    residuals = []
    for lm in lam:
        w = np.sqrt((-KD**2 + np.sqrt(KD**4 + 4 * Kp**2 * lm**2)) / 2)
        s = 1j * w
        residuals.append(abs(s**2 + KD * s + Kp * lm * np.exp(-s * np.arctan2(KD * w, w**2) / w)))
    assert max(residuals) < 1e-12
    assert tau == pytest.approx(min(np.arctan2(KD * w, w**2) / w for w in
                                    np.sqrt((-KD**2 + np.sqrt(KD**4 + 4 * Kp**2 * lam**2)) / 2)), rel=1e-15)


def _reference_dde(graph, Kp, KD, tau, model, x0, t_final, relative_damping=False):
    """An independent solution of the delayed R^1 consensus by the method of steps with scipy: each
    chunk of the shortest delay integrated by DOP853 at rtol 1e-12 from the earlier chunks' dense
    output (constant history before 0), edge by edge. ``relative_damping``: ``-KD sum_j (v_i - v_j)``
    over the delayed link (the chordal objective II law), else ``-KD v_i``."""
    n = graph.n_agents
    r, s = graph.receiver, graph.sender
    tau = np.broadcast_to(tau, r.shape)
    chunks = []

    def past(t):
        if t <= 0:
            return np.concatenate([x0, np.zeros(n)])
        for sol in chunks:
            if sol.t_min <= t <= sol.t_max * (1 + 1e-14):  # (t + step) - tau may pass a chunk's end by an ulp
                return sol(t)
        raise AssertionError(t)

    def f(t, y):
        v = y[n:]
        grad, w = np.zeros(n), np.zeros(n)
        for e in range(r.size):
            then = past(t - tau[e])
            own = then if model == "relative" else y
            grad[r[e]] += own[r[e]] - then[s[e]]
            w[r[e]] += own[n + r[e]] - then[n + s[e]]
        return np.concatenate([v, -Kp * grad - KD * (w if relative_damping else v)])

    step, t, y = float(np.min(tau)), 0.0, np.concatenate([x0, np.zeros(n)])
    while t < t_final - 1e-12:
        end = min(t + step, t_final)
        sol = scipy.integrate.solve_ivp(f, (t, end), y, method="DOP853", rtol=1e-12, atol=1e-14, dense_output=True)
        chunks.append(sol.sol)
        t, y = end, sol.y[:, -1]
    return past


@pytest.mark.parametrize("model", ["relative", pytest.param("received", marks=pytest.mark.slow)])
def test_delayed_runs_match_an_independent_method_of_steps(model):
    """Relative and received models, one delay per link (uniform over [0.2, 0.5] s), adaptive and fixed
    steps, against scipy chunk by chunk: 1e-8 (adaptive, rtol 1e-10), 1e-6 (RK4, dt = 0.01)."""
    graph, Kp, KD = graphs.cycle(4), 1.0, 1.5
    tau = np.random.default_rng(5).uniform(0.2, 0.5, graph.n_edges)
    x0 = X0[:4]
    T = 4.0
    ref = _reference_dde(graph, Kp, KD, tau, model, x0, T)
    law = _law(graph, Kp=Kp, KD=KD)
    for settings, tol in ((dict(method="dop853", rtol=1e-10, atol=1e-12, output_dt=0.25), 1e-8),
                          (dict(method="rk4", dt=0.01, record_every=25), 1e-6)):
        loop = Loop(law, communication=Communication(model=model, delays=tau))
        out = _run(law, loop, x0, T, **settings)
        for k, t in enumerate(out["time"]):
            want = ref(t)
            assert np.max(np.abs(out["agents/g"][k][:, 0, -1] - want[:4])) < tol, (settings["method"], t)
            assert np.max(np.abs(out["agents/v"][k][:, 0] - want[4:])) < tol, (settings["method"], t)


@pytest.mark.parametrize("model", ["relative", "received"])
def test_delayed_velocities_match_the_method_of_steps(model):
    """The chordal objective II law (u = -Kp sum grad - KD sum w_ij, on R^1 linear) uses the neighbours'
    delayed velocities: the history's velocity interpolant, checked as the positions are."""
    from lcons.objectives import law_class

    graph, Kp, KD = graphs.path(4), 1.0, 1.0
    tau = np.full(graph.n_edges, 0.3)
    Law = law_class("chordal", 2)
    law = Law(Agents.build(Rn(1), 4, np.ones((4, 1))), graph, Law.potential(Rn(1)), Gains.build(1, Kp, KD))
    x0 = X0[:4]
    ref = _reference_dde(graph, Kp, KD, tau, model, x0, 3.0, relative_damping=True)
    for settings, tol in ((dict(method="dop853", rtol=1e-10, atol=1e-12, output_dt=0.5), 1e-8),
                          (dict(method="rk4", dt=0.01, record_every=50), 1e-6)):
        out = _run(law, Loop(law, communication=Communication(model=model, delays=tau)), x0, 3.0, **settings)
        for k, t in enumerate(out["time"]):
            assert np.max(np.abs(out["agents/v"][k][:, 0] - ref(t)[4:])) < tol, (settings["method"], t)


@pytest.mark.slow
def test_adaptive_steps_never_outrun_a_short_delay():
    """A 50 ms delay on a slow, smooth run where rtol 1e-6 would take steps of seconds: steps stay within
    the delay (every stage's delayed state is then in the history), matching scipy's method of steps to 1e-5."""
    graph, Kp, KD = graphs.path(3), 0.2, 1.0
    tau = np.full(graph.n_edges, 0.05)
    law = _law(graph, Kp=Kp, KD=KD)
    ref = _reference_dde(graph, Kp, KD, tau, "relative", X0[:3], 10.0)
    out = _run(law, Loop(law, communication=Communication(delays=tau)), X0[:3], 10.0, method="dopri5", rtol=1e-6,
               output_dt=2.0)
    assert out.attrs["steps_accepted"] >= 10.0 / 0.05  # no step longer than the delay
    for k, t in enumerate(out["time"]):
        assert np.max(np.abs(out["agents/g"][k][:, 0, -1] - ref(t)[:3])) < 1e-5, t


@pytest.mark.parametrize("comm, disturbance", [
    (dict(sample_period=0.1, delays=0.2), False),  # a delivery at a sample instant, reached as 3 x 0.1 and 0.1 + 0.2
    (dict(delays=(0.1, 0.3)), False),  # per link: 3 x 0.1 and 0.3
    (dict(delays=0.3), True),  # a delay's multiples and a random disturbance's jumps every 0.1 s
], ids=["sample-delay", "two-delays", "delay-disturbance"])
def test_an_instant_reached_two_ways_is_one_break(comm, disturbance):
    """Breaks from different sources that are one instant in exact arithmetic (round-off apart) are
    merged: adaptive runs complete (they had stopped with a step below round-off)."""
    graph = graphs.path(3)
    law = _law(graph)
    tau = np.resize(np.asarray(comm.pop("delays"), dtype=float), graph.n_edges)
    act = Actuation(None, ((np.ones(1, dtype=bool), RandomDisturbance(np.array([0.1]), 1.0, 0.1, 3, 3, 0.0, 2.0)),)) \
        if disturbance else None
    loop = Loop(law, communication=Communication(delays=tau, **comm), actuation=act)
    for method in ("dopri5", "dop853"):
        _run(law, loop, X0, 2.0, method=method, rtol=1e-8, output_dt=0.5)
    _run(law, loop, X0, 2.0, method="rk4", dt=0.01)


def test_fixed_steps_longer_than_a_delay_are_refused():
    law = _law(graphs.path(3))
    loop = Loop(law, communication=Communication(delays=np.full(4, 0.03)))
    with pytest.raises(ValueError, match="exceeds the shortest delay"):
        simulate(_problem_of(law, X0, 1.0, loop, method="rk4", dt=0.04))


def test_fixed_steps_keep_their_order_across_the_delays_breaking_points():
    """RK4 with the Hermite history, a delay (0.37 s) no multiple of dt: errors fall 16x per halving
    (slope 4 from three dt), because steps are cut at t0 + j tau where the solution loses smoothness."""
    graph = graphs.path(3)
    _assert_rk4_keeps_its_order(graph, np.full(graph.n_edges, 0.37))


def _assert_rk4_keeps_its_order(graph, delays) -> None:
    """RK4 through links of ``delays`` on ``graph`` (objective I, Kp = 2, KD = 1, 2 s): errors against
    DOP853 at rtol 1e-12 fall with slope 4 over dt = 0.04, 0.02, 0.01."""
    law = _law(graph, Kp=2.0, KD=1.0)
    comm = Communication(delays=delays)
    x0, T = X0[:3], 2.0
    exact = _run(law, Loop(law, communication=comm), x0, T, method="dop853", rtol=1e-12, atol=1e-14, output_dt=1.0)
    errors = []
    dts = (0.04, 0.02, 0.01)
    for dt in dts:
        out = _run(law, Loop(law, communication=comm), x0, T, method="rk4", dt=dt, record_every=int(round(1.0 / dt)))
        errors.append(np.max(np.abs(out["agents/v"][-1] - exact["agents/v"][-1])))
    slope = np.polyfit(np.log(dts), np.log(errors), 1)[0]
    assert 3.6 < slope < 4.6, (errors, slope)


def test_links_without_delay_beside_delayed_ones_keep_the_order():
    """One link delayed (0.37 s), the other instant: the instant link sees the nodes at the stage's
    time, so RK4 keeps slope 4. It was looked up in the history at ``t - 0``, past the history's end:
    the step's start, a first-order scheme (slope 1: found by review)."""
    graph = graphs.path(3)
    delays = np.where(graph.receiver + graph.sender == 1, 0.37, 0.0)  # the link 0-1 delayed, 1-2 instant
    assert 0 < np.count_nonzero(delays) < graph.n_edges
    _assert_rk4_keeps_its_order(graph, delays)


def test_a_delayed_run_on_so3_stays_on_the_group():
    """Objective I on SO(3), 0.3 s delays, RK4: every record's ||R^T R - I|| at round-off (1e-14)."""
    G = SO3
    graph = graphs.path(4)
    law = _law(graph, G=G, inertia=np.array([1.0, 2.0, 3.0]) * np.ones((4, 3)))
    rng = np.random.default_rng(2)
    g0 = G.exp(0.5 * rng.normal(size=(4, 3)))
    loop = Loop(law, communication=Communication(delays=np.full(graph.n_edges, 0.3)))
    out = simulate(Problem(law, g0, rng.normal(size=(4, 3)) * 0.3, method="rk4", dt=0.02, t_final=15.0, loop=loop,
                           backend="numpy"))
    assert out.status == "completed"
    assert np.max(out["metrics/constraint"]) < 1e-13
    assert out["metrics/disagreement"][-1] < 0.1 * out["metrics/disagreement"][0]


def _zoh_reference(graph, Kp, KD, h, tau, x0, times):
    """Exactly, by matrix exponentials between events: x'' = -Kp L x(t_k) - KD x' on
    [t_k + tau, t_{k+1} + tau), the sample of t_k delivered tau later (before the first delivery,
    the initial state's, as a constant history)."""
    n = graph.n_agents
    L = _laplacian(graph)
    A = np.block([[np.zeros((n, n)), np.eye(n)], [np.zeros((n, n)), -KD * np.eye(n)]])
    B = np.vstack([np.zeros((n, n)), np.eye(n)])
    big = np.block([[A, B], [np.zeros((n, 3 * n))]])
    T = float(np.max(times))
    samples = h * np.arange(int(T / h) + 2)
    events = np.unique(np.concatenate([samples, samples + tau, times]))
    events = events[events <= T]
    z = np.concatenate([x0, np.zeros(n)])
    taken, held, out = {0: x0.copy()}, x0.copy(), {}
    for a, b in zip(events[:-1], events[1:]):
        if np.any(np.isclose(a, samples)):
            taken[int(round(a / h))] = z[:n].copy()
        delivered = [k for k in taken if k * h + tau <= a + 1e-12]
        held = taken[max(delivered)] if delivered else x0
        if np.any(np.isclose(a, times)):
            out[round(a, 9)] = z.copy()
        M = scipy.linalg.expm(big * (b - a))
        z = M[: 2 * n, : 2 * n] @ z + M[: 2 * n, 2 * n:] @ (-Kp * L @ held)
    out[round(events[-1], 9)] = z.copy()
    return out


@pytest.mark.parametrize("tau", [0.0, 0.03, 0.05])
def test_sampled_and_delayed_data_is_the_exact_zoh_solution(tau):
    """Samples every 50 ms delivered tau later and held: the run is the piecewise exact solution
    (matrix exponentials between samples and deliveries) to 1e-9, for no delay, a delay that is
    no multiple of the period and one that is (a delivery at a sample instant)."""
    graph, Kp, KD, h = graphs.path(4), 1.0, 2.0, 0.05
    law = _law(graph, Kp=Kp, KD=KD)
    comm = Communication(sample_period=h, delays=np.full(graph.n_edges, tau))
    for settings, tol in ((dict(method="dop853", rtol=1e-12, atol=1e-14, output_dt=0.25), 1e-9),
                          (dict(method="rk4", dt=0.01, record_every=25), 1e-8)):
        out = _run(law, Loop(law, communication=comm), X0[:4], 2.0, **settings)
        ref = _zoh_reference(graph, Kp, KD, h, tau, X0[:4], out["time"])
        for k, t in enumerate(out["time"]):
            z = ref[round(float(t), 9)]
            assert np.max(np.abs(out["agents/g"][k][:, 0, -1] - z[:4])) < tol, (settings["method"], t)
            assert np.max(np.abs(out["agents/v"][k][:, 0] - z[4:])) < tol, (settings["method"], t)


@pytest.mark.slow
def test_sampled_data_converges_to_the_continuous_run_at_first_order():
    """ZOH of the neighbour information with periods h = 40, 20, 10 ms: the error against the continuous
    run halves with h (slope 1.0 from three h, measured 0.99)."""
    graph = graphs.path(4)
    law = _law(graph, Kp=1.0, KD=2.0)
    T, settings = 3.0, dict(method="dop853", rtol=1e-11, atol=1e-13, output_dt=1.0)
    exact = _run(law, None, X0, T, **settings)
    errors, periods = [], (0.04, 0.02, 0.01)
    for h in periods:
        out = _run(law, Loop(law, communication=Communication(sample_period=h)), X0, T, **settings)
        errors.append(np.max(np.abs(out["agents/g"][-1] - exact["agents/g"][-1])))
    slope = np.polyfit(np.log(periods), np.log(errors), 1)[0]
    assert 0.9 < slope < 1.1, (errors, slope)


@pytest.mark.slow
def test_sampled_noise_has_the_covariance_of_the_exact_zoh_discretisation():
    """R^1, objective I, 4 agents on a path, noise sigma on each link's measured relative position
    held over h: at the samples z_{k+1} = F z_k - Kp Gamma S xi_k exactly (Phi = e^{A h}, Gamma its
    integral), so the stationary covariance of the disagreement (coordinates U^T x, U^T v with U an
    orthonormal basis of 1-perp) solves the discrete Lyapunov equation. Monte Carlo: 2000 independent
    members (disjoint copies, each link its own noise) at t = 25 s (RK4 at the sample period: its error
    on the continuous part, ~1e-6 relative, is far below the statistical bound). The estimate of E|U^T x|^2 has
    standard deviation sqrt(2 tr(Sigma_xx^2) / N) for Gaussian states: the test allows 4 of them."""
    graph, Kp, KD, h, sigma = graphs.path(4), 1.0, 2.0, 0.1, 0.05
    n, N = graph.n_agents, 2000
    # the exact discretisation
    L = _laplacian(graph)
    S = np.zeros((n, graph.n_edges))
    S[graph.receiver, np.arange(graph.n_edges)] = 1.0  # sum of each receiver's links
    A = np.block([[np.zeros((n, n)), np.eye(n)], [np.zeros((n, n)), -KD * np.eye(n)]])
    B = np.vstack([np.zeros((n, n)), np.eye(n)])
    big = scipy.linalg.expm(np.block([[A, B], [np.zeros((n, 3 * n))]]) * h)
    Phi, Gamma = big[: 2 * n, : 2 * n], big[: 2 * n, 2 * n:]
    F = Phi - Kp * Gamma @ L @ np.hstack([np.eye(n), np.zeros((n, n))])
    U = scipy.linalg.null_space(np.ones((1, n)))
    P = scipy.linalg.block_diag(U.T, U.T)
    Fy = P @ F @ P.T
    Qy = P @ (Kp**2 * sigma**2 * Gamma @ S @ S.T @ Gamma.T) @ P.T
    Sigma = scipy.linalg.solve_discrete_lyapunov(Fy, Qy)
    Sxx = Sigma[: n - 1, : n - 1]
    truth = np.trace(Sxx)
    # Monte Carlo: N copies in one problem, from consensus at rest
    law = _law(graph, Kp=Kp, KD=KD).copies(N)
    noise = Noise(element_std=np.array([sigma]), velocity_std=np.zeros(1), seed=11)
    loop = Loop(law, communication=Communication(sample_period=h, noise=noise))
    # from rest at consensus the covariance settles as e^{-0.71 t} (twice the slowest mode's rate): by 25 s, 2e-8
    out = simulate(Problem(law, Rn(1).exp(np.zeros((N * n, 1))), np.zeros((N * n, 1)), method="rk4", dt=h,
                           t_final=25.0, output_dt=12.5, loop=loop, backend="numpy"))
    x = out["agents/g"][-1][:, 0, -1].reshape(N, n)
    estimate = np.mean(np.sum((x - x.mean(axis=1, keepdims=True)) ** 2, axis=1))
    sd = np.sqrt(2 * np.trace(Sxx @ Sxx) / N)
    assert abs(estimate - truth) < 4 * sd, (estimate, truth, sd)
    assert sd / truth < 0.05  # the bound is tight: 4 sd is under 20 % of the value


def test_noise_is_reproducible_from_its_seed_and_differs_between_seeds():
    graph = graphs.path(4)
    law = _law(graph)

    def run(seed):
        noise = Noise(element_std=np.array([0.01]), velocity_std=np.array([0.02]), seed=seed)
        loop = Loop(law, communication=Communication(sample_period=0.05, noise=noise, jitter=0.01, jitter_seed=seed))
        return _run(law, loop, X0, 2.0, method="rk4", dt=0.01)

    a, b, c = run(3), run(3), run(4)
    assert np.array_equal(a["agents/g"], b["agents/g"])
    assert not np.array_equal(a["agents/g"], c["agents/g"])
    # one problem run twice (a benchmark, a sweep worker's members of one point): each run its own loop
    problem = dataclasses.replace(_problem_of(law, X0, 2.0), loop=Loop(law, communication=Communication(
        sample_period=0.05, delays=np.full(graph.n_edges, 0.1),
        noise=Noise(element_std=np.array([0.01]), velocity_std=np.zeros(1), seed=1))))
    first, second = simulate(problem), simulate(problem)
    assert np.array_equal(first["agents/g"], second["agents/g"])


@pytest.mark.slow  # ~0.7 s: the fast path stays near a minute
def test_saturation_bounds_the_applied_input_at_every_record():
    """SO(3), objective I from 60-120 deg apart with Kp = 4: the commanded torque reaches ~5 N m, the
    applied one never exceeds 0.5 N m (norm) or 0.3 N m per axis; saturated agents are counted."""
    G = SO3
    graph = graphs.path(3)
    law = _law(graph, G=G, Kp=4.0, KD=2.0, inertia=np.ones(3))
    g0 = G.exp(np.array([[0.0, 0.0, 0.0], [1.2, 0.0, 0.0], [0.0, 2.0, 0.5]]))
    for mode, bound in (("norm", 0.5), ("axis", 0.3)):
        sat = Saturation(G.parts.angular_components(3), torque=bound, mode=mode)
        loop = Loop(law, actuation=Actuation(sat))
        out = simulate(Problem(law, g0, np.zeros((3, 3)), method="dopri5", rtol=1e-6, t_final=30.0, output_dt=0.1,
                               loop=loop, backend="numpy"))
        u, u_c = out["agents/u"], out["agents/u_commanded"]
        size = np.linalg.norm(u, axis=-1) if mode == "norm" else np.max(np.abs(u), axis=-1)
        size_c = np.linalg.norm(u_c, axis=-1) if mode == "norm" else np.max(np.abs(u_c), axis=-1)
        assert np.max(size) <= bound
        assert np.max(size_c) > 4 * bound
        assert np.array_equal(out["metrics/saturated"], np.mean(size_c > bound, axis=-1))
        assert out["metrics/saturated"][0] > 0 and out["metrics/saturated"][-1] == 0
        assert out["metrics/disagreement"][-1] < 1e-3  # bounded torque still meets, later


def test_model_mismatch_is_the_plants_linear_system_on_r1():
    """On R^1 the paper's objective I commands u = -Kp L x - KD v whatever inertia it believes; the bodies
    of mass m obey m x'' = u: the run is expm of that system to 1e-10 (masses 1, 2, 0.5, 1.5; the law
    believes 1)."""
    graph, Kp, KD = graphs.cycle(4), 1.2, 0.7
    m = np.array([1.0, 2.0, 0.5, 1.5])
    law = _law(graph, Kp=Kp, KD=KD)
    plant = Agents.build(Rn(1), 4, m[:, None])
    x0 = X0[:4]
    out = _run(law, Loop(law, plant=plant), x0, 5.0, method="dop853", rtol=1e-12, atol=1e-14, output_dt=1.0)
    M = np.diag(1 / m)
    A = np.block([[np.zeros((4, 4)), np.eye(4)], [-Kp * M @ _laplacian(graph), -KD * M]])
    for k, t in enumerate(out["time"]):
        y = scipy.linalg.expm(A * t) @ np.concatenate([x0, np.zeros(4)])
        assert np.max(np.abs(out["agents/g"][k][:, 0, -1] - y[:4])) < 1e-10
    # the law's believed inertia enters where it uses it: a law that cancels the gyroscopic term with its own
    # inertia (the paper's objective I on SO(3)) commands through it; the scenario wires the two apart
    assert np.array_equal(out["agents/u"], out["agents/u_commanded"])  # no actuators: applied = commanded


def test_a_scenario_with_controller_inertia_builds_the_law_on_it_and_the_bodies_on_agents_inertia(tmp_path):
    """controller.inertia is the law's, agents.inertia the plant's; on SO(3) the paper's objective I law then
    commands u = I_law v'_law - ad*_v(I_law v): the bodies' acceleration is I^-1 (ad*_v(I v) + u), checked at t = 0
    with a rate, where the gyroscopic terms differ."""
    path = _scenario(tmp_path, "controller: {Kp: 1.0, KD: 2.0, inertia: [2.0, 2.0, 2.0]}\n"
                               "agents:\n  inertia: [1.0, 2.0, 3.0]\n  initial:\n"
                               "    - {euler_deg: [30, 0, 0], omega_deg_s: [20, -10, 30]}\n"
                               "    - {euler_deg: [0, 40, 0]}\n    - {euler_deg: [0, 0, 50]}\n")
    problem = load_scenario(path).problem
    law, loop = problem.law, problem.loop
    assert np.array_equal(law.agents.inertia[0], np.diag([2.0, 2.0, 2.0]))
    assert np.array_equal(loop.plant.inertia[0], np.diag([1.0, 2.0, 3.0]))
    from lcons.integrators.rkmk import State

    state = State(problem.g0, problem.v0)
    run = loop.for_run()
    run.prepare(state, 0.0, 1.0)
    _, acc = run.rhs(0.0, state)
    u = law.agents.torque(state.v, law.acceleration(0.0, state))
    assert np.allclose(acc, loop.plant.acceleration(state.v, u), rtol=0, atol=1e-14)
    assert not np.allclose(acc, law.acceleration(0.0, state), atol=1e-3)  # the mismatch shows


def test_a_constant_and_a_sinusoidal_disturbance_add_to_the_linear_system():
    """x'' = -Kp L x - KD v + d(t) on R^1 with d = c + a sin(2 pi f t): against scipy to 1e-9."""
    from lcons.plant import ConstantDisturbance, SinusoidDisturbance

    graph, Kp, KD = graphs.path(3), 1.0, 1.0
    law = _law(graph, Kp=Kp, KD=KD)
    c = np.array([[0.1], [-0.2], [0.05]])
    a, f = np.array([[0.3], [0.0], [0.1]]), np.full((3, 1), 0.4)
    mask = np.ones(1, dtype=bool)
    act = Actuation(None, ((mask, ConstantDisturbance(c)), (mask, SinusoidDisturbance(a, f, np.zeros((3, 1))))))
    x0 = X0[:3]
    out = _run(law, Loop(law, actuation=act), x0, 6.0, method="dop853", rtol=1e-12, atol=1e-14, output_dt=1.0)
    L = _laplacian(graph)

    def rhs(t, y):
        d = c[:, 0] + a[:, 0] * np.sin(2 * np.pi * f[:, 0] * t)
        return np.concatenate([y[3:], -Kp * L @ y[:3] - KD * y[3:] + d])

    ref = scipy.integrate.solve_ivp(rhs, (0, 6), np.concatenate([x0, np.zeros(3)]), method="DOP853", rtol=1e-13,
                                    atol=1e-14, t_eval=out["time"])
    assert np.max(np.abs(out["agents/g"][:, :, 0, -1] - ref.y[:3].T)) < 1e-9
    assert np.allclose(out["agents/disturbance"][:, :, 0], c[:, 0] + a[:, 0] * np.sin(2 * np.pi * f[:, 0] * out["time"][:, None]))


def test_the_random_disturbance_is_the_exact_ou_discretisation():
    """Stationary standard deviation ``std`` and lag-one correlation ``e^{-hold/c}`` over 2000 agents x 500
    jumps (1e6 values: both estimates within 4 standard errors, ~0.003)."""
    d = RandomDisturbance(np.array([0.5]), correlation_s=0.2, hold_s=0.05, seed=[1, 2], n=2000, t0=0.0, t_final=25.0)
    x = np.stack([d.value(t, t) for t in 0.05 * np.arange(500) + 0.01])[..., 0]  # (500, 2000)
    assert np.std(x) == pytest.approx(0.5, abs=4 * 0.5 / np.sqrt(2 * x.size / 10))
    rho = np.mean(x[1:] * x[:-1]) / np.mean(x * x)
    assert rho == pytest.approx(np.exp(-0.25), abs=0.01)
    assert np.array_equal(d.jumps(0.0, 25.0)[:2], [0.05, 0.1])


def test_hermite_weights_interpolate_the_ends():
    w = hermite_weights(np.array([0.0, 1.0]))
    assert np.array_equal(w, [[0.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    # derivative at the ends: H10'(0) = 1, H11'(1) = 1
    e = 1e-6
    d0 = (hermite_weights(np.array([e])) - hermite_weights(np.array([0.0]))) / e
    d1 = (hermite_weights(np.array([1.0])) - hermite_weights(np.array([1 - e]))) / e
    assert np.allclose(d0, [1, 0, 0], atol=1e-5) and np.allclose(d1, [0, 0, 1], atol=1e-5)


# -- scenarios -------------------------------------------------------------------------------------

BASE = """
name: plant
group: SO3
objective: 1
agents:
  inertia: [1.0, 2.0, 3.0]
  initial:
    - {euler_deg: [30, 0, 0]}
    - {euler_deg: [0, 40, 0]}
    - {euler_deg: [0, 0, 50]}
graph: {kind: path}
controller: {Kp: 1.0, KD: 2.0}
integrator: {dt: 0.01, t_final: 3.0}
"""


def _scenario(tmp_path, extra: str = "", name="s.yaml") -> Path:
    """BASE with ``extra``'s sections added (a section BASE has is replaced)."""
    extra = textwrap.dedent(extra)
    heads = {line.split(":")[0] for line in extra.splitlines() if line and not line[0].isspace()}
    kept, dropping = [], False
    for line in BASE.splitlines():
        if line and not line[0].isspace():
            dropping = line.split(":")[0] in heads
        if not dropping:
            kept.append(line)
    path = tmp_path / name
    path.write_text("\n".join(kept) + "\n" + extra)
    return path


@pytest.mark.parametrize("extra", [
    "communication: {delay: {seconds: 0}}\n",
    "actuation: {saturation: {torque: 1.0e+9}}\n",
    "controller: {Kp: 1.0, KD: 2.0, inertia: [1.0, 2.0, 3.0]}\n",
])
@pytest.mark.parametrize("adaptive", [False, True], ids=["rk4", "dopri5"])
def test_zero_delay_unbounded_saturation_and_equal_inertia_are_todays_run_bit_for_bit(tmp_path, extra, adaptive):
    """Zero delay and equal inertia build no loop; an unbounded saturation builds one that clips nothing:
    each is today's run, bit for bit, on fixed steps and through the adaptive loop's breaks and watch."""
    sets = ["integrator.method=dopri5", "integrator.dt=null", "integrator.rtol=1e-8", "output.every=null",
            "output.dt=0.1"] if adaptive else []
    base = load_scenario(_scenario(tmp_path), sets)
    other = load_scenario(_scenario(tmp_path, extra, "t.yaml"), sets)
    assert (other.problem.loop is not None) == ("saturation" in extra)
    a, b = simulate(base.problem), simulate(dataclasses.replace(other.problem, backend=base.problem.backend))
    for key in ("agents/g", "agents/v", "agents/u", "metrics/lyapunov", "metrics/disagreement"):
        assert np.array_equal(a[key], b[key]), key


def test_zero_noise_is_the_sampled_run_without_noise_bit_for_bit(tmp_path):
    sampled = "communication: {sample_period_s: 0.05}\n"
    quiet = "communication: {sample_period_s: 0.05, noise: {attitude_deg: 0, seed: 3}}\n"
    a = simulate(load_scenario(_scenario(tmp_path, sampled)).problem)
    b = simulate(load_scenario(_scenario(tmp_path, quiet, "t.yaml")).problem)
    assert np.array_equal(a["agents/g"], b["agents/g"])


def test_a_scenario_with_every_model_runs_and_records_them(tmp_path):
    extra = """
    communication:
      delay: {seconds: {uniform: [0.05, 0.2], seed: 4}, model: received}
      sample_period_s: 0.02
      jitter_s: 0.005
      noise: {attitude_deg: 0.2, rate_deg_s: 0.5, seed: 9}
    actuation: {saturation: {torque: 0.3, mode: axis}}
    disturbance: {torque: {random: {std: 0.01, correlation_s: 0.5, seed: 2}}}
    """
    built = load_scenario(_scenario(tmp_path, extra.replace("controller", "controller")))
    out = simulate(built.problem)
    assert out.status == "completed"
    assert out.attrs["theorem"] == "none" and out.attrs["delay_model"] == "received"
    for key in ("agents/u_commanded", "agents/disturbance", "metrics/saturated", "graph/delay"):
        assert key in out.datasets
    assert "metrics/lyapunov_rate" not in out.datasets  # an identity of the ideal loop only
    assert np.max(np.abs(out["agents/u"])) <= 0.3
    delays = out["graph/delay"]
    edges = out["graph/edges"]
    for (i, j), tau in zip(edges, delays):  # an undirected link: one delay both ways
        assert tau == delays[(edges[:, 0] == j) & (edges[:, 1] == i)][0]
    assert any("no theorem covers this loop" in w for w in built.warnings)


@pytest.mark.parametrize("extra, key, words", [
    ("communication: {delay: {seconds: -0.1}}\n", "communication.delay.seconds", "finite number of seconds >= 0"),
    ("communication: {delay: {seconds: .nan}}\n", "communication.delay.seconds", "finite number of seconds >= 0"),
    ("communication: {delay: {seconds: {links: [[1, 2, true]]}}}\n", "communication.delay.seconds.links[0][2]",
     "finite number"),
    ("communication: {delay: {seconds: {links: [[1, 2, 0.1], [2, 1, 0.3]]}}}\n", "communication.delay.seconds.links[1]",
     "given twice"),
    ("communication: {delay: {seconds: {uniform: [0.1, 0.2]}}}\n", "communication.delay.seconds", "need a seed"),
    ("disturbance: {torque: {constant: [true, false, 1]}}\n", "disturbance.torque.constant", "must be numbers"),
    ("communication: {delay: {seconds: 0.005}}\n", "communication.delay.seconds", "below integrator.dt"),
    ("communication: {sample_period_s: 0.001}\n", "communication.sample_period_s", "below integrator.dt"),
    ("communication: {sample_period_s: -1.0}\n", "communication.sample_period_s", "greater than 0"),
    ("communication: {noise: {attitude_deg: 1.0, seed: 1}}\n", "communication.noise", "give communication.sample_period_s"),
    ("communication: {sample_period_s: 0.05, noise: {position_m: 1.0, seed: 1}}\n", "communication.noise.position_m",
     "no translation"),
    ("communication: {sample_period_s: 0.05, jitter_s: 0.05}\n", "communication.jitter_s", "below the sample period"),
    ("communication: {delay: {seconds: {uniform: [0.3, 0.1], seed: 1}}}\n", "communication.delay.seconds.uniform", "lo <= hi"),
    ("communication: {delay: {seconds: {links: [[1, 3, 0.1]]}}}\n", "communication.delay.seconds.links[0]", "not a link"),
    ("actuation: {saturation: {force: 1.0}}\n", "actuation.saturation.force", "torques only"),
    ("actuation: {saturation: {torque: 0}}\n", "actuation.saturation.torque", "greater than 0"),
    ("actuation: {saturation: {mode: norm}}\n", "actuation.saturation", "give a torque bound"),
    ("disturbance: {torque: {constant: [1, 2]}}\n", "disturbance.torque.constant", "needs one number, 3"),
    ("disturbance: {force: {constant: 1.0}}\n", "disturbance.force", "no linear input"),
    ("disturbance: {torque: {constant: 1.0, random: {std: 1, correlation_s: 1, seed: 1}}}\n", "disturbance.torque",
     "give one of"),
    ("controller: {Kp: 1.0, KD: 2.0, inertia: [1.0, -2.0, 3.0]}\n", "controller.inertia", "not positive definite"),
    ("integrator: {dt: 0.01, t_final: 3.0, backend: compiled}\nactuation: {saturation: {torque: 1.0}}\n",
     "integrator.backend", "run on numpy"),
    ("controller: {Kp: 1.0, KD: 2.0, law: quaternion, lifting: hysteresis, delta: 0.2}\n"
     "graph: {kind: path, failures: {rate_hz: 0.5, mean_outage_s: 1.0, seed: 1}}\ncommunication: {delay: {seconds: 0.1}}\n",
     "communication", "fixed graph only"),
])
def test_bad_settings_are_one_line_with_the_key(tmp_path, extra, key, words):
    from lcons.scenario.source import ScenarioError

    with pytest.raises(ScenarioError) as err:
        load_scenario(_scenario(tmp_path, extra, "bad.yaml"))
    message = str(err.value)
    assert f": {key}: " in message and words in message and "\n" not in message, message


def test_a_delay_longer_than_the_run_is_a_warning(tmp_path):
    built = load_scenario(_scenario(tmp_path, "communication: {delay: {seconds: 5.0}}\n"))
    assert any("not shorter than the run" in w for w in built.warnings)


# -- sweeps ----------------------------------------------------------------------------------------

def test_sweep_members_draw_their_own_noise_and_lcons_run_of_a_member_reproduces_it(tmp_path):
    """Monte Carlo members of a noisy, delayed point: each member's noise seed is (the scenario's, its own),
    written into its resolved scenario; building that scenario again gives the member's run bit for bit.
    They batch (one sample grid); with sample jitter, each member its own instants, they run alone."""
    from lcons.scenario.build import build
    from lcons.scenario.source import Source
    from lcons.sweep import load_plan
    from lcons.sweep.members import batching, run_member

    _scenario(tmp_path, "communication: {delay: {seconds: 0.05}, sample_period_s: 0.05, "
                        "noise: {attitude_deg: 1.0, seed: 7}}\n", "base.yaml")
    (tmp_path / "sweep.yaml").write_text(textwrap.dedent("""
        name: noisy
        base: base.yaml
        set: {integrator.t_final: 1.0}
        grid:
          controller.Kp: [1.0, 2.0]
        monte_carlo: {count: 2, seed: 0, initial: {max_angle_deg: 30}}
        converged: {disagreement_deg: 0.5}
        """))
    plan = load_plan(tmp_path / "sweep.yaml")
    assert batching(plan)
    assert not batching(load_plan(tmp_path / "sweep.yaml", ["set.communication.jitter_s=0.01"]))
    members = list(plan.members())
    built = plan.build_point(0)
    seeds = [plan.member_scenario(m, built)["communication"]["noise"]["seed"] for m in members[:2]]
    assert seeds[0][0] == 7 and seeds[0] != seeds[1]
    rows = [run_member(plan, m) for m in members[:2]]
    assert rows[0]["final_disagreement"] != rows[1]["final_disagreement"]
    again = build(Source(file=str(tmp_path / "x.yaml"), data=plan.member_scenario(members[1], built), lines={}))
    solo = simulate(again.problem)
    assert solo["metrics/disagreement"][-1] == rows[1]["final_disagreement"]
    assert plan.uid(members[0], built) != plan.uid(members[1], built)


@pytest.mark.slow
def test_lcons_run_and_plot_a_saturated_run(tmp_path):
    """Through the command line: exit 0, the trace opens in xarray with the loop's datasets and units,
    and the input figure draws the commanded input (dashed) under each applied one."""
    import xarray as xr
    from typer.testing import CliRunner

    from lcons.cli import app
    from lcons.plot.figures import input_figure
    from lcons.trace import read_trace

    path = _scenario(tmp_path, "actuation: {saturation: {torque: 0.05}}\ncommunication: {delay: {seconds: 0.1}}\n")
    out = tmp_path / "out"
    result = CliRunner().invoke(app, ["run", str(path), "-o", str(out)])
    assert result.exit_code == 0, result.output
    with xr.open_dataset(out / "trace.h5", group="agents", engine="h5netcdf") as agents:
        assert agents["u_commanded"].attrs["units"] == "N m" and agents["u_commanded"].dims == ("time", "agent", "component")
    with xr.open_dataset(out / "trace.h5", group="metrics", engine="h5netcdf") as metrics:
        assert float(metrics["saturated"][0]) > 0
    trace = read_trace(out / "trace.h5")
    assert trace.attrs["theorem"] == "none" and trace.attrs["delay_max_s"] == 0.1
    fig = input_figure(trace)
    assert all(len(ax.lines) == 2 * 3 for ax in fig.axes)
    result = CliRunner().invoke(app, ["plot", str(out / "trace.h5")])
    assert result.exit_code == 0 and (out / "input.png").exists(), result.output


# -- switching graphs ------------------------------------------------------------------------------

def test_a_switching_graph_that_never_changes_is_the_fixed_graph_bit_for_bit():
    """Delays and saturation on a schedule of one path repeated (switches on the step grid): the same
    steps, the same numbers as on the fixed path."""
    from lcons.schedule import GraphSchedule

    graph = graphs.path(4)
    law = _law(graph, Kp=2.0)
    sat = Saturation(np.zeros(1, dtype=bool), force=0.3)
    comm = Communication(delays=np.full(graph.n_edges, 0.15))
    loop = Loop(law, communication=comm, actuation=Actuation(sat))
    schedule = GraphSchedule.piecewise([(0.0, graph), (0.5, graph), (1.2, graph)])
    fixed = _run(law, loop, X0, 3.0, method="rk4", dt=0.01)
    switching = simulate(dataclasses.replace(_problem_of(law, X0, 3.0, loop, method="rk4", dt=0.01), schedule=schedule))
    for key in ("agents/g", "agents/v", "agents/u", "agents/u_commanded"):
        assert np.array_equal(fixed[key], switching[key]), key


def test_delays_on_a_switching_graph_match_the_method_of_steps():
    """Every 0.4 s the path 1-2-3-4 and the star around 2 take turns, each link delaying 0.25 s
    (relative model; a link that comes up sees its ends' states 0.25 s old at once): against scipy
    chunk by chunk with the edge set of each segment, 1e-8 adaptive."""
    from lcons.schedule import GraphSchedule

    a, b = graphs.path(4), graphs.star(4, center=1)
    T, period, tau = 3.0, 0.4, 0.25
    schedule = GraphSchedule.periodic([a, b], period, 0.0, T)
    union = schedule.union()
    law = _law(a, Kp=1.0, KD=1.0)
    x0 = X0[:4]
    loop = Loop(law, communication=Communication(delays=np.full(union.n_edges, tau)))
    out = simulate(dataclasses.replace(_problem_of(law, x0, T, loop, method="dop853", rtol=1e-10, atol=1e-12,
                                                   output_dt=0.5), schedule=schedule))
    n, chunks = 4, []

    def past(t):
        if t <= 0:
            return np.concatenate([x0, np.zeros(n)])
        for sol in chunks:
            if sol.t_min <= t <= sol.t_max * (1 + 1e-14):
                return sol(t)
        raise AssertionError(t)

    def field(edges):
        def f(t, y):
            then = past(t - tau)
            grad = np.zeros(n)
            for r, s in edges:
                grad[r] += then[r] - then[s]
            return np.concatenate([y[n:], -grad - y[n:]])
        return f

    cuts = np.unique(np.concatenate([np.arange(0, T + 1e-9, period), np.arange(0, T + 1e-9, tau), [T]]))
    y = np.concatenate([x0, np.zeros(n)])
    for lo, hi in zip(cuts[:-1], cuts[1:]):
        g = schedule.graph(schedule.topology_of[schedule.segment_at(lo)])
        sol = scipy.integrate.solve_ivp(field(list(zip(g.receiver, g.sender))), (lo, hi), y, method="DOP853",
                                        rtol=1e-12, atol=1e-14, dense_output=True)
        chunks.append(sol.sol)
        y = sol.y[:, -1]
    for k, t in enumerate(out["time"]):
        assert np.max(np.abs(out["agents/g"][k][:, 0, -1] - past(t)[:n])) < 1e-8, t
    assert np.array_equal(out["graph/delay"], np.full(union.n_edges, tau))


@pytest.mark.parametrize("model", ["relative", "received"])
def test_a_delayed_reference_matches_the_method_of_steps(model):
    """Objective III (the chordal tracking law, linear on R^1: u_i = -Kp sum (x_i - x_j) - KD sum (v_i - v_j)
    over parents, plus the reference's acceleration now at informed agents) on the out-tree r -> 1 -> 2,
    r -> 3, the reference moving at 0.5 sin(2 pi 0.3 t): the informed agents see the reference 0.2 s old
    (its element from the history, its velocity the known profile then), against scipy to 1e-8."""
    from lcons.objectives import law_class
    from lcons.reference import Reference, sinusoid

    G, n, tau, Kp, KD = Rn(1), 3, 0.2, 2.0, 1.5
    graph = graphs.CommunicationGraph.directed_from_arcs(n, [(3, 0), (0, 1), (3, 2)])
    profile = sinusoid([0.5], [0.3])
    ref = Reference(G.exp(np.array([0.4])), profile)
    Law = law_class("chordal", 3)
    law = Law(Agents.build(G, n, np.ones((n, 1))), graph, Law.potential(G), Gains.build(1, Kp, KD), ref)
    x0 = np.array([0.0, -0.3, 0.8])
    loop = Loop(law, communication=Communication(model=model, delays=np.full(graph.n_edges, tau)))
    T = 3.0
    out = simulate(Problem(law, G.exp(x0[:, None]), np.zeros((n, 1)), method="dop853", rtol=1e-10, atol=1e-12,
                           t_final=T, output_dt=0.5, loop=loop, backend="numpy"))
    w = 2 * np.pi * 0.3

    def reference(t):  # x_r, v_r; before 0: held at the start, with the velocity at 0 (constant history)
        t = max(t, 0.0)
        return 0.4 + 0.5 * (1 - np.cos(w * t)) / w, 0.5 * np.sin(w * t)

    chunks = []

    def past(t):
        if t <= 0:
            return np.concatenate([x0, np.zeros(n)])
        for sol in chunks:
            if sol.t_min <= t <= sol.t_max * (1 + 1e-14):
                return sol(t)
        raise AssertionError(t)

    def f(t, y):
        then = past(t - tau)
        acc = np.zeros(n)
        for r, s in zip(graph.receiver, graph.sender):
            own = (then[r], then[n + r]) if model == "relative" else (y[r], y[n + r])
            other = reference(t - tau) if s == n else (then[s], then[n + s])
            acc[r] += -Kp * (own[0] - other[0]) - KD * (own[1] - other[1])
            if s == n:
                acc[r] += 0.5 * w * np.cos(w * t)  # the feedforward: the reference's acceleration now
        return np.concatenate([y[n:], acc])

    y, t = np.concatenate([x0, np.zeros(n)]), 0.0
    while t < T - 1e-12:
        sol = scipy.integrate.solve_ivp(f, (t, min(t + tau, T)), y, method="DOP853", rtol=1e-12, atol=1e-14,
                                        dense_output=True)
        chunks.append(sol.sol)
        t, y = sol.t[-1], sol.y[:, -1]
    for k, t in enumerate(out["time"]):
        assert np.max(np.abs(out["agents/g"][k][:, 0, -1] - past(t)[:n])) < 1e-8, (model, t)


@pytest.mark.parametrize("mode, monte_carlo", [pytest.param("norm", True, marks=pytest.mark.slow),
                                               pytest.param("axis", True, marks=pytest.mark.slow), ("norm", False)])
def test_points_that_differ_in_a_real_loops_numbers_run_as_one_batch_with_their_solo_rows(tmp_path, mode, monte_carlo):
    """Grid points that differ in gains, saturation bounds and noise levels (lcons.plant.Loop.union), with
    Monte Carlo members drawing their own noise and disturbance or without (each point's own seeds), are
    one batch; each row is the member's solo row bit for bit (fixed steps; a model mismatch and delays
    in every member)."""
    from lcons.sweep import load_plan
    from lcons.sweep.members import batches, run_member, run_members

    _scenario(tmp_path, "integrator: {dt: 0.01, t_final: 1.0}\n"
                        "communication: {delay: {seconds: 0.1}, sample_period_s: 0.05, "
                        "noise: {attitude_deg: 1.0, rate_deg_s: 1.0, seed: 7}}\n"
                        f"actuation: {{saturation: {{torque: 0.05, mode: {mode}}}}}\n"
                        "disturbance: {torque: {random: {std: 0.01, correlation_s: 0.5, seed: 3}}}\n"
                        "controller: {Kp: 1.0, KD: 2.0, inertia: [1.5, 2.0, 2.5]}\n", "base.yaml")
    (tmp_path / "sweep.yaml").write_text(textwrap.dedent("""
        name: union
        base: base.yaml
        grid:
          actuation.saturation.torque: [0.02, 0.08, 1.0e+3]
          communication.noise.attitude_deg: [0.5, 3.0]
          controller.Kp: [1.0, 2.5]
        monte_carlo: {count: 2, seed: 0, initial: {max_angle_deg: 60}}
        converged: {disagreement_deg: 5.0}
        """).replace("monte_carlo", "monte_carlo" if monte_carlo else "# monte_carlo"))
    plan = load_plan(tmp_path / "sweep.yaml")
    everyone = list(range(24 if monte_carlo else 12))
    assert batches(plan, everyone) == [everyone]
    batched = run_members(plan, everyone)
    assert {row["batch"] for row in batched} == {len(everyone)}
    for row in batched:
        solo = run_member(plan, plan.member(row["member"]))
        assert solo["batch"] == 1 and solo["status"] == row["status"] == "completed"
        for key in ("final_disagreement", "settle_time_s", "peak_torque", "control_effort", "lyapunov_final"):
            assert solo[key] == row[key] or (solo[key] != solo[key] and row[key] != row[key]), (key, row["member"])
    # each member its own bound (on each of 3 components in axis mode; 1000 N m never binds), its own draws
    for row in batched:
        bound = row["actuation.saturation.torque"] * (np.sqrt(3) if mode == "axis" else 1.0)
        assert row["peak_torque"] <= bound * (1 + 1e-12) and (bound < 1.0 or row["peak_torque"] > 0.08), row
    assert len({row["final_disagreement"] for row in batched}) >= 2 * len(everyone) // 3


@pytest.mark.parametrize("sampled", [False, pytest.param(True, marks=pytest.mark.slow)], ids=["continuous", "sampled"])
def test_points_that_differ_in_delays_on_the_grid_run_as_one_batch_with_their_solo_rows(tmp_path, sampled):
    """Fixed steps: points whose delays differ but whose breaks (t0 + j tau, or each sample's delivery)
    all fall on grid points share a batch, each link with its member's delay (Loop.union), and each row
    is the member's solo row bit for bit; a delay whose breaks cut a step (0.055 s on 0.01 s steps) runs
    with none of them, and a point without a delay apart too (another loop shape)."""
    from lcons.sweep import load_plan
    from lcons.sweep.members import batches, run_member, run_members

    comm = ("communication: {delay: {seconds: 0.1}, sample_period_s: 0.05}\n" if sampled
            else "communication: {delay: {seconds: 0.1}}\n")
    _scenario(tmp_path, "integrator: {dt: 0.01, t_final: 1.0, backend: numpy}\n" + comm +
                        "controller: {Kp: 1.0, KD: 2.0}\n", "base.yaml")
    (tmp_path / "sweep.yaml").write_text(textwrap.dedent("""
        name: delays
        base: base.yaml
        grid:
          communication.delay.seconds: [0.03, 0.1, 0.25, 0.055, 0.0]
          controller.Kp: [1.0, 3.0]
        monte_carlo: {count: 2, seed: 0, initial: {max_angle_deg: 60}}
        converged: {disagreement_deg: 5.0}
        """))
    plan = load_plan(tmp_path / "sweep.yaml")
    everyone = list(range(20))
    on_grid, cut, undelayed = list(range(12)), [12, 13, 14, 15], [16, 17, 18, 19]
    assert sorted(batches(plan, everyone)) == sorted([on_grid, cut, undelayed])
    batched = run_members(plan, everyone)
    assert [row["batch"] for row in batched] == [12] * 12 + [4] * 8
    for row in batched:
        solo = run_member(plan, plan.member(row["member"]))
        assert solo["batch"] == 1 and solo["status"] == row["status"] == "completed"
        for key in ("final_disagreement", "settle_time_s", "peak_torque", "control_effort", "lyapunov_final"):
            assert solo[key] == row[key] or (solo[key] != solo[key] and row[key] != row[key]), (key, row["member"])
    assert len({row["final_disagreement"] for row in batched}) == 20


NOISY = ", delay: {seconds: 0.04}, noise: {attitude_deg: 1.0, rate_deg_s: 1.0, seed: 7}"


@pytest.mark.parametrize("extra", ["", pytest.param(NOISY, marks=pytest.mark.slow)], ids=["held", "delayed-noisy"])
def test_points_that_differ_in_sample_periods_run_as_one_batch_with_their_solo_rows(tmp_path, extra):
    """Fixed steps: points whose sample periods differ (every instant on a grid point) share a batch, each
    link holding its own member's samples (Communication.member_periods), each member drawing its noise
    at its own samples only, and each row is the member's solo row bit for bit; a period whose samples
    cut grid steps (0.055 s on 0.01 s steps) runs with none of them."""
    from lcons.sweep import load_plan
    from lcons.sweep.members import batches, run_member, run_members

    _scenario(tmp_path, "integrator: {dt: 0.01, t_final: 0.5, backend: numpy}\n"
                        f"communication: {{sample_period_s: 0.05{extra}}}\ncontroller: {{Kp: 1.0, KD: 2.0}}\n", "base.yaml")
    (tmp_path / "sweep.yaml").write_text(textwrap.dedent("""
        name: periods
        base: base.yaml
        grid:
          communication.sample_period_s: [0.02, 0.05, 0.1, 0.03, 0.055]
        monte_carlo: {count: 2, seed: 0, initial: {max_angle_deg: 60}}
        converged: {disagreement_deg: 5.0}
        """))
    plan = load_plan(tmp_path / "sweep.yaml")
    everyone = list(range(10))
    assert sorted(batches(plan, everyone)) == [list(range(8)), [8, 9]]
    batched = run_members(plan, everyone)
    assert [row["batch"] for row in batched] == [8] * 8 + [2] * 2
    for row in batched:
        solo = run_member(plan, plan.member(row["member"]))
        assert solo["batch"] == 1 and solo["status"] == row["status"] == "completed", (solo["message"], row["message"])
        for key in ("final_disagreement", "settle_time_s", "peak_torque", "control_effort", "lyapunov_final"):
            assert solo[key] == row[key] or (solo[key] != solo[key] and row[key] != row[key]), (key, row["member"])
    assert len({row["final_disagreement"] for row in batched}) == 10


@pytest.mark.slow
def test_adaptive_points_that_differ_in_sample_periods_run_as_one_batch_within_the_tolerance(tmp_path):
    """Adaptive steps: points of any sample periods share a batch, which lands on every member's samples
    (each more finely integrated than alone): within 1e-7 relative (1e-9 absolute) of the solo numbers at
    rtol 1e-9 (observed: ~1e-14)."""
    from lcons.sweep import load_plan
    from lcons.sweep.members import batches, run_member, run_members

    _scenario(tmp_path, "integrator: {method: rkmk-dop853, rtol: 1.0e-9, t_final: 2.0}\noutput: {dt: 0.1}\n"
                        "communication: {sample_period_s: 0.05, delay: {seconds: 0.04}}\ncontroller: {Kp: 1.0, KD: 2.0}\n",
              "base.yaml")
    (tmp_path / "sweep.yaml").write_text(textwrap.dedent("""
        name: periods
        base: base.yaml
        grid:
          communication.sample_period_s: [0.02, 0.05, 0.13]
        monte_carlo: {count: 2, seed: 0, initial: {max_angle_deg: 60}}
        converged: {disagreement_deg: 5.0}
        """))
    plan = load_plan(tmp_path / "sweep.yaml")
    assert batches(plan, list(range(6))) == [list(range(6))]
    batched = run_members(plan, list(range(6)))
    assert [row["batch"] for row in batched] == [6] * 6
    for row in batched:
        solo = run_member(plan, plan.member(row["member"]))
        assert solo["status"] == row["status"] == "completed"
        for key in ("final_disagreement", "lyapunov_final", "control_effort"):
            assert row[key] == pytest.approx(solo[key], rel=1e-7, abs=1e-9), (key, row["member"])


def test_members_own_sample_instants_meet_as_one_and_each_link_holds_its_members():
    """The union's instants are every member's, one where they meet within BREAK_TOLERANCE (3 x 0.1 s and
    0.3 s differ in the last bit); each says whose instant it is; a link delivered nothing of its own
    yet holds the first sample (t0, every member's)."""
    from lcons.plant.communication import Communication, Links

    comm = Communication(delays=np.zeros(4), sample_period=0.1, member_periods=(0.1, 0.3))
    times = comm.sample_times(0.0, 0.65)
    np.testing.assert_allclose(times, [0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6])
    owners = comm.sample_owners(times, 0.0, 0.65)
    assert owners[:, 0].all() and owners[:, 1].tolist() == [True, False, False, True, False, False, True]
    np.testing.assert_allclose(comm.breaks(0.0, 0.65, 4), times[1:])
    links = Links(comm, SO3, np.array([0, 1, 2, 3]), np.array([1, 0, 3, 2]))
    for k, t in enumerate(times[:5]):  # member 0's links: edges 0, 1; member 1's: 2, 3
        links.sample(t, np.broadcast_to(np.eye(3), (4, 3, 3)), np.full((4, 3), float(k)), owners[k])
    held = links._held(0.45, np.zeros(4), np.arange(4))
    assert links._stacked[0][held].tolist() == pytest.approx([0.4, 0.4, 0.3, 0.3])
    assert links._stacked[2][held, 0, 0].tolist() == [4.0, 4.0, 3.0, 3.0]  # the velocities sampled then
    # member 1's links 0.5 s late: none of its samples delivered by 0.45 s, they hold the first
    late = Links(Communication(delays=np.array([0.0, 0.0, 0.5, 0.5]), sample_period=0.1, member_periods=(0.1, 0.3)),
                 SO3, np.array([0, 1, 2, 3]), np.array([1, 0, 3, 2]))
    for k, t in enumerate(times[:5]):
        late.sample(t, np.broadcast_to(np.eye(3), (4, 3, 3)), np.full((4, 3), float(k)), owners[k])
    assert late._stacked[0][late._held(0.45, late.tau, np.arange(4))].tolist() == pytest.approx([0.4, 0.4, 0.0, 0.0])


def test_members_own_breaks_are_their_samples_delivered_by_their_own_links():
    """Each member's samples plus its own delays, not every sample plus every delay: member 0's samples
    (every 0.1 s) delivered 0.05 s late would be breaks no member has (0.15 s), which on fixed steps
    could cut a grid step that neither member cuts alone."""
    from lcons.plant.communication import Communication, _instants

    comm = Communication(delays=np.array([0.03, 0.03, 0.05, 0.05]), sample_period=0.1, member_periods=(0.1, 0.3))
    own = np.concatenate([Communication(delays=np.full(2, 0.03), sample_period=0.1).breaks(0.0, 0.65, 4),
                          Communication(delays=np.full(2, 0.05), sample_period=0.3).breaks(0.0, 0.65, 4)])
    np.testing.assert_array_equal(comm.breaks(0.0, 0.65, 4), _instants(own))  # 3 x 0.1 s and 0.3 s: one
    assert not np.any(np.isclose(comm.breaks(0.0, 0.65, 4), 0.15))


def test_kept_samples_are_pruned_by_each_members_slowest_link():
    """A sample may go once every link of every member that owns it holds a later one of its own: with
    per-link delays (0.05 s and 0.02 s) the slowest decides; pruning by the fastest would drop the
    sample the slow link still holds."""
    from lcons.plant.communication import Communication, Links

    comm = Communication(delays=np.array([0.05, 0.02, 0.02, 0.02]), sample_period=0.02, member_periods=(0.02, 0.04))
    times = comm.sample_times(0.0, 0.3)
    owners = comm.sample_owners(times, 0.0, 0.3)
    links = Links(comm, SO3, np.array([0, 1, 2, 3]), np.array([1, 0, 3, 2]))
    for k, t in enumerate(times[:8]):  # up to 0.14 s
        links.sample(t, np.broadcast_to(np.eye(3), (4, 3, 3)), np.full((4, 3), float(k)), owners[k])
        held = links._held(t, links.tau, np.arange(4))
        expected = [max(0.0, np.floor(round((t - tau) / T, 9)) * T) for tau, T in zip(links.tau, (0.02, 0.02, 0.04, 0.04))]
        assert links._stacked[0][held].tolist() == pytest.approx(expected), t


@pytest.mark.slow
def test_adaptive_points_that_differ_in_delays_run_as_one_batch_within_the_tolerance(tmp_path):
    """Adaptive steps: points of any delays share a batch, which lands on every member's breaks and
    steps no longer than the shortest delay, so each member is integrated at least as finely as alone:
    within 1e-6 deg of its solo run at rtol 1e-9 (as a batch of copies, above)."""
    from lcons.sweep import load_plan
    from lcons.sweep.members import batches, run_member, run_members

    _scenario(tmp_path, "integrator: {method: rkmk-dop853, rtol: 1.0e-9, t_final: 3.0}\noutput: {dt: 0.1}\n"
                        "communication: {delay: {seconds: 0.1}}\ncontroller: {Kp: 1.0, KD: 2.0}\n", "base.yaml")
    (tmp_path / "sweep.yaml").write_text(textwrap.dedent("""
        name: delays
        base: base.yaml
        grid:
          communication.delay.seconds: [0.13, 0.4, 1.1]
        monte_carlo: {count: 2, seed: 0, initial: {max_angle_deg: 60}}
        converged: {disagreement_deg: 5.0}
        """))
    plan = load_plan(tmp_path / "sweep.yaml")
    assert batches(plan, list(range(6))) == [list(range(6))]
    for row in run_members(plan, list(range(6))):
        solo = run_member(plan, plan.member(row["member"]))
        assert row["batch"] == 6 and solo["status"] == row["status"] == "completed"
        assert abs(solo["final_disagreement_deg"] - row["final_disagreement_deg"]) < 1e-6, row["member"]


@pytest.mark.parametrize("links, grid, loops", [
    ("", "agents.inertia: [[1.0, 2.0, 3.0], [3.0, 3.0, 0.5]]", [False, True]),  # the first believes its bodies
    ("communication: {sample_period_s: 0.05, noise: {attitude_deg: 1.0, seed: 7}}\n",
     "communication.noise.attitude_deg: [0.0, 2.0]", [True, True]),  # no noise at zero levels: another shape
])
def test_points_whose_loops_differ_in_shape_run_apart(tmp_path, links, grid, loops):
    """The scenario's data less the union's keys do not say what a loop is made of (the builder leaves
    the ideal parts out), so the batch class does: a point without a loop and one with a model
    mismatch, or without noise and with it, run apart, each row its solo run's."""
    from lcons.sweep import load_plan
    from lcons.sweep.members import batches, run_member, run_members

    _scenario(tmp_path, "integrator: {dt: 0.01, t_final: 1.0, backend: numpy}\n" + links +
                        "controller: {Kp: 1.0, KD: 2.0, inertia: [1.0, 2.0, 3.0]}\n", "base.yaml")
    (tmp_path / "sweep.yaml").write_text(f"name: shapes\nbase: base.yaml\ngrid:\n  {grid}\n")
    plan = load_plan(tmp_path / "sweep.yaml")
    assert [plan.build_point(p).problem.loop is not None for p in (0, 1)] == loops
    assert batches(plan, [0, 1]) == [[0], [1]]
    for row in run_members(plan, [0, 1]):
        solo = run_member(plan, plan.member(row["member"]))
        assert row["final_disagreement"] == solo["final_disagreement"]


@pytest.mark.parametrize("adaptive", [False, pytest.param(True, marks=pytest.mark.slow)], ids=["rk4", "dop853"])
def test_batched_members_of_a_real_loop_equal_their_solo_runs(tmp_path, adaptive):
    """Monte Carlo members of a point with delays, samples, noise, saturation, a random disturbance and a
    model mismatch run as one batch of copies, each drawing its noise and disturbance from its own seed:
    their rows are their solo runs' (fixed steps: final disagreement and settle time bit for bit;
    adaptive: the batch steps as its hardest member, within 1e-6 deg of the solo run at rtol 1e-9)."""
    from lcons.sweep import load_plan
    from lcons.sweep.members import batching, run_member, run_members

    integ = ("integrator: {method: rkmk-dop853, rtol: 1.0e-9, t_final: 2.0}\noutput: {dt: 0.1}\n" if adaptive
             else "integrator: {dt: 0.01, t_final: 2.0}\n")
    _scenario(tmp_path, integ + "communication: {delay: {seconds: 0.1}, sample_period_s: 0.05, "
                        "noise: {attitude_deg: 1.0, rate_deg_s: 1.0, seed: 7}}\n"
                        "actuation: {saturation: {torque: 0.05}}\n"
                        "disturbance: {torque: {random: {std: 0.01, correlation_s: 0.5, seed: 3}}}\n"
                        "controller: {Kp: 1.0, KD: 2.0, inertia: [1.5, 2.0, 2.5]}\n", "base.yaml")
    (tmp_path / "sweep.yaml").write_text(textwrap.dedent("""
        name: batched
        base: base.yaml
        monte_carlo: {count: 4, seed: 0, initial: {max_angle_deg: 60}}
        converged: {disagreement_deg: 5.0}
        """))
    plan = load_plan(tmp_path / "sweep.yaml")
    assert batching(plan)
    batched = run_members(plan, list(range(4)))
    assert {row["batch"] for row in batched} == {4}
    for row in batched:
        solo = run_member(plan, plan.member(row["member"]))
        assert solo["batch"] == 1 and solo["status"] == row["status"] == "completed"
        if adaptive:
            assert abs(solo["final_disagreement_deg"] - row["final_disagreement_deg"]) < 1e-6
        else:
            assert solo["final_disagreement"] == row["final_disagreement"]
            assert solo["settle_time_s"] == row["settle_time_s"] or np.isnan(solo["settle_time_s"])
            assert solo["peak_torque"] == row["peak_torque"]
    assert len({row["final_disagreement"] for row in batched}) == 4  # each its own draws
