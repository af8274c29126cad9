"""RKMK: tableau order conditions, measured convergence orders, stage times, group constraint.

Orders are log-log slopes of the final error over a halving sequence of steps, fitted by least
squares over >= 4 steps and required within 0.15 of the nominal order (issue 2). The step
ranges are chosen so every error lies between the pre-asymptotic regime and round-off.
"""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from lcons.groups import SO3, Rn
from lcons.integrators import DOPRI5, RK4, RKMK, TABLEAUX, ButcherTableau, State, get_tableau, integrate, iterate, step_times

ROOT = Path(__file__).resolve().parents[1]

T = 2.0
# Steps N per run of length T: halvings, finest error well above round-off for each order.
STEPS = {1: [20, 40, 80, 160, 320], 2: [20, 40, 80, 160, 320], 3: [20, 40, 80, 160, 320], 4: [20, 40, 80, 160, 320],
         5: [20, 40, 80, 160], 8: [4, 6, 8, 12]}
# DOP853 reaches round-off within a few steps: each problem needs its own window.
ENERGY_STEPS = {**STEPS, 8: [3, 4, 6, 8]}
NON_AUTONOMOUS_STEPS = {**STEPS, 8: [12, 16, 24, 32]}
METHODS = list(TABLEAUX.values())
over_methods = pytest.mark.parametrize("tableau", METHODS, ids=lambda t: t.name)


def fitted_order(steps, errors):
    h = T / np.asarray(steps, dtype=float)
    return np.polyfit(np.log(h), np.log(np.asarray(errors)), 1)[0]


# -- the tableaux themselves ------------------------------------------------------------------


def order_conditions(A, b, c, order):
    """Residuals of the classical order conditions up to ``order`` (<= 4), one per rooted tree."""
    one = np.ones_like(c)
    conds = [(b @ one, 1.0)]
    if order >= 2:
        conds += [(b @ c, 1 / 2)]
    if order >= 3:
        conds += [(b @ c**2, 1 / 3), (b @ A @ c, 1 / 6)]
    if order >= 4:
        conds += [(b @ c**3, 1 / 4), (b @ (c * (A @ c)), 1 / 8), (b @ A @ c**2, 1 / 12), (b @ A @ A @ c, 1 / 24)]
    return np.array([got - want for got, want in conds])


@over_methods
def test_tableau_satisfies_its_order_conditions(tableau):
    p = min(tableau.order, 4)
    np.testing.assert_allclose(order_conditions(tableau.A, tableau.b, tableau.c, p), 0.0, atol=1e-14)
    if tableau.order <= 3:
        # ... and not the next ones: the nominal order is the true order
        assert np.max(np.abs(order_conditions(tableau.A, tableau.b, tableau.c, tableau.order + 1))) > 1e-3
    for weights, order in tableau.embedded:
        q = min(order, 4)
        np.testing.assert_allclose(order_conditions(tableau.A, weights, tableau.c, q), 0.0, atol=1e-14)


@pytest.mark.parametrize("at_once", [True, False], ids=["products-at-once", "term-by-term"])
def test_a_members_slope_combination_does_not_depend_on_the_members_beside_it(at_once, monkeypatch):
    """``Slopes.combination`` (rkmk.weighted_sum): a member's block of a batch's combination is its own
    combination bit for bit, whatever the batch's width and the block's place in it, and both branches
    sum ``c_0 x_0 + c_1 x_1 + ...`` in order. A BLAS product (``c @ X``) failed this for ~20 % of the
    draws, in the last column of a 9-wide member (3 agents on SO(3)): its tail columns associate apart."""
    from lcons.integrators import rkmk

    monkeypatch.setattr(rkmk, "WEIGHTED_SUM_AT_ONCE", 1 << 30 if at_once else 0)
    rng = np.random.default_rng(0)
    for _ in range(300):
        r, width, members = int(rng.integers(1, 17)), int(rng.integers(1, 13)), int(rng.integers(2, 9))
        c = rng.standard_normal(r) * (rng.uniform(size=r) > 0.2)  # a tableau row's zeros too
        X = rng.standard_normal((r, members * width)) * 10.0 ** rng.integers(-6, 6, size=(r, 1))
        slopes = rkmk.Slopes(r)
        for row in X:
            slopes.append(row)
        whole = slopes.combination(c)  # what a batch's step forms
        in_order = c[0] * X[0]
        for i in range(1, r):
            in_order = in_order + c[i] * X[i]
        np.testing.assert_array_equal(whole, in_order)
        for b in range(members):
            block = np.ascontiguousarray(X[:, b * width:(b + 1) * width])
            own = rkmk.Slopes(r)
            for row in block:
                own.append(row)
            np.testing.assert_array_equal(own.combination(c), whole[b * width:(b + 1) * width])
        shaped = rkmk.weighted_sum(c, X.reshape(r, members, width))  # any trailing shape
        np.testing.assert_array_equal(shaped, whole.reshape(members, width))


def test_the_cuts_inside_steps_are_the_ones_cut_steps_cuts_at():
    """``cuts_inside``: the breaks :func:`cut_steps` cuts a step at, none of those within SNAP of a grid
    point (``0.3`` against ``3 x 0.1``, either side of it), the ends, or outside the run; the shorter
    last step's too. What a fixed-step batch class compares (lcons.sweep.members._loop_shape)."""
    from lcons.integrators.rkmk import SNAP, StepGrid, cut_steps, cuts_inside

    grid = StepGrid(0.0, 1.05, 0.1)  # the last step is 0.05 long
    # 1.0 + 1.5 SNAP x 0.05: inside the short last step by its own tolerance, though within the
    # step before's (SNAP x 0.1) of 1.0 (found by review: asking the neighbours' tolerances missed it)
    breaks = np.array([-0.5, 0.0, 0.1 * 3, 0.3 + 0.2 * SNAP * 0.1, 0.3 - 0.2 * SNAP * 0.1, 0.35, 0.4 + 5 * SNAP * 0.1,
                       0.7 - 1e-6, 1.0, 1.0 + 1.5 * SNAP * 0.05, 1.02, 1.05, 2.0])
    inside = cuts_inside(grid, breaks)
    np.testing.assert_array_equal(inside, [0.35, 0.4 + 5 * SNAP * 0.1, 0.7 - 1e-6, 1.0 + 1.5 * SNAP * 0.05, 1.02])
    cut_at = [t + h for _, t, h, last in cut_steps(grid, np.sort(breaks[(breaks > 0) & (breaks < 1.05)])) if not last]
    np.testing.assert_allclose(cut_at, inside, rtol=0, atol=1e-15)
    assert cuts_inside(grid, np.array([0.2, 0.5, 1.0])).size == 0  # on the grid: the steps stay as they are


def test_tableau_lookup_by_alias():
    assert get_tableau("rkmk4") is RK4
    assert get_tableau("RK4") is RK4
    assert get_tableau("dp54") is DOPRI5
    with pytest.raises(KeyError, match="unknown integration method"):
        get_tableau("rk7")


@pytest.mark.subprocess
def test_a_fixed_step_run_never_imports_scipys_integrators():
    """DOPRI5's and DOP853's tableaux read scipy.integrate (~0.3 s of a process's start to import) and are
    built when first looked up, aliases included: the paper's fixed-step run (configs/obj2.yaml)
    never imports it; looking DOP853 up by an alias builds it once, with scipy's numbers."""
    code = (
        "import sys, lcons\n"
        "from lcons.integrators import TABLEAUX, get_tableau\n"
        f"lcons.run({str(ROOT / 'configs' / 'obj2.yaml')!r}, set={{'integrator.t_final': 0.01}})\n"
        "assert 'dop853' in TABLEAUX and 'rkmk8' not in TABLEAUX  # names, without building\n"
        "print('scipy.integrate' in sys.modules, sorted(TABLEAUX) == sorted(['lie-euler', 'heun', 'kutta3', 'rk4',"
        " 'dopri5', 'dop853']))\n"
        "t = get_tableau('rkmk8')\n"
        "from scipy.integrate import DOP853 as S\n"
        "from lcons.integrators import DOP853\n"
        "print('scipy.integrate' in sys.modules, t is DOP853 is TABLEAUX['dop853'], (t.A[:12, :12] == S.A).all()"
        " and (t.b[:12] == S.B).all() and (t.dense.D == S.D).all())\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["False", "True", "True", "True", "True"], done.stdout


def test_implicit_or_inconsistent_tableaux_are_rejected():
    with pytest.raises(ValueError, match="explicit"):
        ButcherTableau("implicit", np.array([[0.5]]), np.array([1.0]), np.array([0.5]), 2)
    with pytest.raises(ValueError, match="row sums"):
        ButcherTableau("bad-c", np.array([[0, 0], [1.0, 0]]), np.array([0.5, 0.5]), np.array([0, 0.5]), 2)
    with pytest.raises(ValueError, match="sum to 1"):
        ButcherTableau("bad-b", np.array([[0, 0], [1.0, 0]]), np.array([0.5, 0.6]), np.array([0, 1.0]), 2)


# -- (a) free rigid body on SO(3), against a much finer run -----------------------------------

J_BODY = np.array([1.0, 2.0, 3.0])
G0 = SO3.exp(np.array([[0.3, -0.2, 0.5]]))
W0 = np.array([[1.0, 0.5, -0.8]])


def free_rigid_body(t, state):
    # Euler's equations with no torque: J w' = (J w) x w, R' = R hat(w)
    return state.v, np.cross(J_BODY * state.v, state.v) / J_BODY


def final_state(tableau, n_steps, rhs=free_rigid_body, state=None, driven_velocity=None):
    state = State(G0, W0) if state is None else state
    traj = integrate(RKMK(SO3, tableau), rhs, state, 0.0, T, T / n_steps, record_every=n_steps, driven_velocity=driven_velocity)
    assert traj.time[-1] == T
    return traj


@pytest.fixture(scope="module")
def rigid_body_reference():
    # DOPRI5 at h = 1e-3: error ~1e-18, far below the finest error measured against it.
    traj = final_state(DOPRI5, 2000)
    return traj.g[-1], traj.v[-1]


@pytest.mark.slow
@over_methods
def test_order_on_the_free_rigid_body(tableau, rigid_body_reference):
    g_ref, v_ref = rigid_body_reference
    steps = STEPS[tableau.order]
    errors = []
    for n in steps:
        traj = final_state(tableau, n)
        errors.append(SO3.distance(traj.g[-1], g_ref).max() + np.abs(traj.v[-1] - v_ref).max())
    assert abs(fitted_order(steps, errors) - tableau.order) < 0.15, errors


@over_methods
def test_energy_error_of_the_free_rigid_body_has_the_methods_order(tableau):
    # Kinetic energy is a first integral; its error is at least of the method's order
    # (Heun's happens to be third order here, hence a lower bound only).
    steps = ENERGY_STEPS[tableau.order]

    def energy(v):
        return 0.5 * np.sum(J_BODY * v**2)

    errors = [abs(energy(final_state(tableau, n).v[-1]) - energy(W0)) for n in steps]
    assert fitted_order(steps, errors) > tableau.order - 0.15, errors


# -- (b) non-autonomous problem with a closed-form solution -----------------------------------
# R(t) = exp(a(t) e3) exp(b(t) e1) has body velocity w(t) = (b', a' sin b, a' cos b): the field
# depends on t only through w, so wrong stage times c_i show up at once. The two factors do not
# commute, so the dexpinv correction is exercised too. v' = w'(t) checks the velocity part.

a, a1, a2 = (lambda t: np.sin(2 * t)), (lambda t: 2 * np.cos(2 * t)), (lambda t: -4 * np.sin(2 * t))
b, b1, b2 = (lambda t: t * t / 2 + t), (lambda t: t + 1.0), (lambda t: 1.0)


def w_exact(t):
    return np.array([b1(t), a1(t) * np.sin(b(t)), a1(t) * np.cos(b(t))])


def w_dot_exact(t):
    s, c = np.sin(b(t)), np.cos(b(t))
    return np.array([b2(t), a2(t) * s + a1(t) * b1(t) * c, a2(t) * c - a1(t) * b1(t) * s])


def R_exact(t):
    return SO3.exp(a(t) * np.array([0.0, 0.0, 1.0])) @ SO3.exp(b(t) * np.array([1.0, 0.0, 0.0]))


def time_dependent_field(t, state):
    return np.broadcast_to(w_exact(t), state.v.shape), np.broadcast_to(w_dot_exact(t), state.v.shape)


def test_closed_form_is_right():
    # the closed form's body velocity is w_exact (checks the test problem itself)
    for t in (0.0, 0.7, 1.9):
        h = 1e-4
        dR = (R_exact(t + h) - R_exact(t - h)) / (2 * h)
        np.testing.assert_allclose(SO3.vee(R_exact(t).T @ dR), w_exact(t), atol=1e-7)
        np.testing.assert_allclose((w_exact(t + h) - w_exact(t - h)) / (2 * h), w_dot_exact(t), atol=1e-7)


@over_methods
def test_order_on_a_non_autonomous_problem_and_its_driven_copy(tableau):
    steps = NON_AUTONOMOUS_STEPS[tableau.order]
    errors, driven_errors = [], []
    for n in steps:
        state = State(R_exact(0.0)[None], w_exact(0.0)[None], g_driven=R_exact(0.0))
        traj = final_state(tableau, n, time_dependent_field, state, driven_velocity=w_exact)
        errors.append(SO3.distance(traj.g[-1, 0], R_exact(T)) + np.abs(traj.v[-1, 0] - w_exact(T)).max())
        driven_errors.append(SO3.distance(traj.g_driven[-1], R_exact(T)))
    assert abs(fitted_order(steps, errors) - tableau.order) < 0.15, errors
    assert abs(fitted_order(steps, driven_errors) - tableau.order) < 0.15, driven_errors


def test_driven_element_is_seen_by_the_field_at_every_stage():
    # An agent whose velocity equals the driven element's stage by stage stays on it exactly:
    # the field must receive the driven element at the stage times, not the step's start.
    seen = []

    def follow(t, state):
        seen.append(t)
        xi = np.broadcast_to(w_exact(t), state.v.shape)
        np.testing.assert_allclose(state.g[..., 0, :, :], state.g_driven, atol=1e-14)
        return xi, np.zeros_like(state.v)

    state = State(R_exact(0.0)[None], np.zeros((1, 3)), g_driven=R_exact(0.0))
    integrate(RKMK(SO3, RK4), follow, state, 0.0, 0.1, 0.05, driven_velocity=w_exact)
    np.testing.assert_allclose(seen[:4], [0.0, 0.025, 0.025, 0.05])


# -- the group constraint and batching ----------------------------------------------------------


@pytest.mark.slow
def test_constraint_holds_to_round_off_after_ten_thousand_steps():
    # 10^4 RK4 steps of a fast tumbling body (|w| ~ 3 rad/s, ~50 turns), with no re-projection.
    state = State(SO3.exp(np.array([[0.1, 2.0, -1.0], [3.0, 0.0, 0.1]])), np.array([[3.0, 0.2, -0.5], [0.1, 2.5, 1.0]]))
    worst = 0.0
    for _, _, s in iterate(RKMK(SO3, RK4), free_rigid_body, state, step_times(0.0, 100.0, 0.01), record_every=100):
        worst = max(worst, float(SO3.constraint_error(s.g).max()))
    assert worst < 1e-12
    assert np.abs(np.linalg.det(s.g) - 1).max() < 1e-12


def test_leading_batch_axes_are_independent_problems(rng):
    # A (3, 4)-batch of bodies must give, entry by entry, what one-at-a-time runs give.
    g = SO3.exp(rng.normal(size=(3, 4, 3)))
    v = rng.normal(size=(3, 4, 3))
    batched = integrate(RKMK(SO3, RK4), free_rigid_body, State(g, v), 0.0, 0.5, 0.01, record_every=50)
    for i in range(3):
        single = integrate(RKMK(SO3, RK4), free_rigid_body, State(g[i], v[i]), 0.0, 0.5, 0.01, record_every=50)
        np.testing.assert_allclose(batched.g[:, i], single.g, rtol=0, atol=1e-15)
        np.testing.assert_allclose(batched.v[:, i], single.v, rtol=0, atol=1e-15)


@over_methods
def test_rn_reduces_to_the_classical_method(tableau):
    # On R^n (abelian, dexpinv = identity) RKMK is the classical RK method on x' = v, v' = -x.
    G = Rn(2)
    x0, v0 = np.array([[1.0, 0.0]]), np.array([[0.0, 1.0]])

    def oscillator(t, s):
        return s.v, -G.log(s.g)

    traj = integrate(RKMK(G, tableau), oscillator, State(G.exp(x0), v0), 0.0, 0.3, 0.1)
    x, v = x0.copy(), v0.copy()
    for _ in range(3):
        kx, kv = [], []
        for i in range(tableau.stages):
            xi = x + 0.1 * sum(tableau.A[i, j] * kx[j] for j in range(i))
            vi = v + 0.1 * sum(tableau.A[i, j] * kv[j] for j in range(i))
            kx.append(vi)
            kv.append(-xi)
        x = x + 0.1 * sum(bi * k for bi, k in zip(tableau.b, kx))
        v = v + 0.1 * sum(bi * k for bi, k in zip(tableau.b, kv))
    np.testing.assert_allclose(G.log(traj.g[-1]), x, atol=1e-15)
    np.testing.assert_allclose(traj.v[-1], v, atol=1e-15)


# -- time grid and records ----------------------------------------------------------------------


def test_step_times_end_exactly_at_t_final():
    t = step_times(0.0, 10.0, 1e-3)
    assert len(t) == 10001 and t[-1] == 10.0
    t = step_times(0.0, 1.0, 0.3)
    np.testing.assert_allclose(t, [0.0, 0.3, 0.6, 0.9, 1.0])
    for bad in (0.0, -1e-3, np.inf, np.nan):
        with pytest.raises(ValueError):
            step_times(0.0, 1.0, bad)
    with pytest.raises(ValueError):
        step_times(1.0, 1.0, 0.1)


def test_records_include_first_and_last_step():
    traj = integrate(RKMK(SO3, RK4), free_rigid_body, State(G0, W0), 0.0, 1.0, 0.1, record_every=3)
    np.testing.assert_allclose(traj.time, [0.0, 0.3, 0.6, 0.9, 1.0])
    assert traj.g.shape == (5, 1, 3, 3) and traj.v.shape == (5, 1, 3) and traj.g_driven is None


def test_step_grid_is_step_times_without_the_array():
    from lcons.integrators.rkmk import StepGrid

    for t0, t_final, dt in [(0.0, 10.0, 1e-3), (0.0, 0.5, 0.01), (0.3, 7.1, 0.013), (0.0, 1.0, 0.3), (0.0, 1.0 + 1e-13, 0.1)]:
        grid, times = StepGrid(t0, t_final, dt), step_times(t0, t_final, dt)
        assert len(grid) == len(times) and [grid[k] for k in range(len(grid))] == times.tolist()  # bit for bit
        assert grid[-1] == t_final and list(grid[1:3]) == times[1:3].tolist()
    huge = StepGrid(0.0, 1e4, 1e-8)  # 10^12 steps: an array would take 8 TB
    assert len(huge) == 10**12 + 1 and huge[10**12 - 1] == (10**12 - 1) * 1e-8
