"""Adaptive RKMK: embedded orders, the error estimate, tolerance proportionality, dense output.

The test problem is the closed-form non-autonomous one of test_integrators (non-commuting
factors, time-dependent field), so every error is measured against the exact solution.
"""

import numpy as np
import pytest
from test_integrators import R_exact, T, free_rigid_body, time_dependent_field, w_exact

from lcons.groups import SO3
from lcons.integrators import DOP853, DOPRI5, RKMK, AdaptiveRKMK, State, StepSizeTooSmall

PAIRS = [DOPRI5, DOP853]
over_pairs = pytest.mark.parametrize("tableau", PAIRS, ids=lambda t: t.name)


def exact_state(t, driven=True):
    return State(R_exact(t)[None], w_exact(t)[None], g_driven=R_exact(t) if driven else None)


def state_error(state, t):
    return SO3.distance(state.g[0], R_exact(t)) + np.max(np.abs(state.v[0] - w_exact(t)))


def slope(hs, errors):
    return np.polyfit(np.log(hs), np.log(errors), 1)[0]


# -- the embedded solutions ----------------------------------------------------------------------


def run_with_weights(tableau, weights, n_steps):
    stepper = RKMK(SO3, tableau)
    h, state, t = T / n_steps, exact_state(0.0, driven=False), 0.0
    for _ in range(n_steps):
        state = stepper.combine(state, h, weights, stepper.stages(time_dependent_field, t, h, state))
        t += h
    return state_error(state, T)


EMBEDDED_STEPS = {4: [20, 40, 80, 160], 5: [10, 20, 40, 80], 3: [20, 40, 80, 160]}


@over_pairs
def test_embedded_solutions_have_their_orders(tableau):
    for weights, order in tableau.embedded:
        steps = EMBEDDED_STEPS[order]
        errors = [run_with_weights(tableau, weights, n) for n in steps]
        measured = slope(T / np.array(steps), errors)
        assert abs(measured - order) < 0.2, (order, measured, errors)


@over_pairs
def test_error_estimate_tracks_the_true_error_of_the_embedded_solution(tableau):
    # One step from the exact state: main - embedded (the estimate) against embedded - exact
    # (the error it estimates). The main solution is higher order, so their ratio -> 1 as
    # h -> 0; at these steps it is within 10 %.
    stepper = RKMK(SO3, tableau)
    weights, _ = tableau.embedded[0]
    t = 0.3
    for h in (0.02, 0.04, 0.08):
        st = stepper.stages(time_dependent_field, t, h, exact_state(t, driven=False))
        main = stepper.combine(exact_state(t, driven=False), h, tableau.b, st)
        emb = stepper.combine(exact_state(t, driven=False), h, weights, st)
        estimate = SO3.distance(main.g[0], emb.g[0]) + np.max(np.abs(main.v[0] - emb.v[0]))
        true = state_error(emb, t + h)
        assert 0.9 < estimate / true < 1.1, (h, estimate, true)


def global_error(tableau, rtol):
    integ = AdaptiveRKMK(SO3, tableau, rtol=rtol, atol=1e-3 * rtol)
    records = list(integ.iterate(time_dependent_field, exact_state(0.0), 0.0, T, np.linspace(0, T, 11), driven_velocity=w_exact))
    assert records[-1][1] == T
    return max(state_error(s, t) for _, t, s in records), integ.stats


@over_pairs
def test_tolerance_proportionality(tableau):
    # Steps are set so the local error estimate (order q + 1) meets the tolerance, and the
    # order-p main solution is propagated: the global error then goes like rtol^(p/(q+1))
    # (1 for both pairs), never slower than rtol^(q/(q+1)) (0.8 and 0.875). Fitted over five
    # decades; 0.15 is the scatter of a step-size controller at a handful of steps.
    rtols = 10.0 ** -np.arange(5, 11)
    errors = [global_error(tableau, r)[0] for r in rtols]
    measured = slope(rtols, errors)
    q, p = tableau.error_order, tableau.order
    assert q / (q + 1) - 0.15 < measured < p / (q + 1) + 0.15, (measured, errors)
    # and the error stays within two decades of the tolerance asked for
    assert all(e < 100 * r for e, r in zip(errors, rtols)), errors


@over_pairs
def test_higher_order_pair_needs_fewer_evaluations_at_tight_tolerance(tableau):
    error, stats = global_error(tableau, 1e-10)
    assert stats.accepted > 0 and stats.evaluations > 0
    if tableau is DOP853:
        assert stats.evaluations < global_error(DOPRI5, 1e-10)[1].evaluations


# -- dense output ----------------------------------------------------------------------------------


@over_pairs
def test_dense_output_has_the_interpolant_order(tableau):
    # One step of size h from the exact state, interpolated at s = 0.37: the local error of an
    # order-r interpolant is O(h^(r+1)) (r = 4 for dopri5, 7 for dop853).
    integ = AdaptiveRKMK(SO3, tableau)
    t0, hs, errors = 0.3, np.array([0.05, 0.1, 0.2, 0.4]), []
    for h in hs:
        step = integ.attempt(time_dependent_field, t0, h, exact_state(t0), w_exact)
        (mid,) = integ.dense(time_dependent_field, step, [t0 + 0.37 * h], w_exact)
        errors.append(state_error(mid, t0 + 0.37 * h) + SO3.distance(mid.g_driven, R_exact(t0 + 0.37 * h)))
        assert SO3.constraint_error(mid.g).max() < 1e-14
        # the interpolant meets the step's ends
        start, end = integ.dense(time_dependent_field, step, [t0, t0 + h], w_exact)
        np.testing.assert_allclose(start.g, step.start.g, atol=1e-15)
        np.testing.assert_allclose(end.g, step.end.g, atol=1e-13)
        np.testing.assert_allclose(end.v, step.end.v, atol=1e-12)
    assert slope(hs, errors) > tableau.dense.order + 1 - 0.3, errors


@over_pairs
def test_dense_weights_of_many_times_are_each_times_own_bit_for_bit(tableau):
    """A history lookup asks the weights of many ``s`` at once (one per distinct delay): each row is the
    one ``s`` alone gives, exactly (the compiled loop repeats the scalar path), at the ends too."""
    s = np.concatenate([[0.0, 1.0, 0.5], np.random.default_rng(3).uniform(0, 1, 40), 10.0 ** -np.arange(1, 17)])
    many = tableau.dense_weights(s)
    assert many.shape == (s.size, tableau.dense_weights(0.5).size)
    for k, x in enumerate(s):
        np.testing.assert_array_equal(many[k], tableau.dense_weights(float(x)))
    grid = s[:12].reshape(3, 4)  # any leading shape
    np.testing.assert_array_equal(tableau.dense_weights(grid), many[:12].reshape(3, 4, -1))
    np.testing.assert_array_equal(AdaptiveRKMK(SO3, tableau).dense_weights(s), many)


@over_pairs
def test_dense_records_at_output_times_are_uniform_and_accurate(tableau):
    integ = AdaptiveRKMK(SO3, tableau, rtol=1e-9, atol=1e-12)
    outs = np.linspace(0.0, T, 201)
    records = list(integ.iterate(time_dependent_field, exact_state(0.0), 0.0, T, outs, driven_velocity=w_exact))
    np.testing.assert_array_equal([t for _, t, _ in records], outs)
    assert integ.stats.accepted < 100  # far fewer steps than records: the records are interpolated
    assert max(state_error(s, t) for _, t, s in records) < 1e-7


# -- control ------------------------------------------------------------------------------------


def test_rejected_steps_are_retried():
    integ = AdaptiveRKMK(SO3, DOPRI5, rtol=1e-10, atol=1e-13, first_step=1.0)
    records = list(integ.iterate(time_dependent_field, exact_state(0.0), 0.0, T, np.array([0.0, T]), driven_velocity=w_exact))
    assert integ.stats.rejected >= 1
    assert state_error(records[-1][2], T) < 1e-8


def test_every_k_accepted_steps():
    integ = AdaptiveRKMK(SO3, DOPRI5, rtol=1e-6, atol=1e-9)
    state = State(SO3.exp(np.array([[0.1, 0.2, 0.3]])), np.array([[1.0, 0.5, -0.8]]))
    records = list(integ.iterate(free_rigid_body, state, 0.0, T, every=2))
    assert records[0][1] == 0.0 and records[-1][1] == T
    assert all(n % 2 == 0 for n, _, _ in records[1:-1])


def test_a_finite_time_blow_up_stops_with_step_size_too_small():
    def blow_up(t, state):  # v' = v^2 from v = 1: v = 1/(1 - t) leaves at t = 1
        return state.v, state.v**2

    integ = AdaptiveRKMK(SO3, DOPRI5, rtol=1e-8, atol=1e-10)
    with pytest.raises((StepSizeTooSmall, FloatingPointError)):
        with np.errstate(over="ignore", invalid="ignore"):
            list(integ.iterate(blow_up, State(np.eye(3)[None], np.ones((1, 3))), 0.0, 2.0, np.array([0.0, 2.0])))


def test_fixed_step_only_tableaux_are_refused():
    from lcons.integrators import RK4

    with pytest.raises(ValueError, match="no embedded"):
        AdaptiveRKMK(SO3, RK4)


@over_pairs
def test_first_same_as_last_saves_an_evaluation_per_step(tableau):
    # Both pairs end on their last stage: each attempted step costs stages - 1 evaluations,
    # plus the first field and the starting-step probe (no dense output asked for).
    integ = AdaptiveRKMK(SO3, tableau, rtol=1e-8, atol=1e-11)
    list(integ.iterate(time_dependent_field, exact_state(0.0), 0.0, T, np.array([0.0, T]), driven_velocity=w_exact))
    attempts = integ.stats.accepted + integ.stats.rejected
    assert tableau.fsal
    assert integ.stats.evaluations == 2 + (tableau.stages - 1) * attempts


@pytest.mark.parametrize("backend", ["numpy", "compiled"])
def test_a_field_too_large_for_any_step_is_a_diverged_run(backend):
    """``Kp = 1e150``: the field's norm overflows, so the starting-step estimate is 0 (it used to divide
    by it: ZeroDivisionError out of ``lcons run``); the run ends as diverged, with words. The compiled
    kernels' warm-up step (h = 1e-9, whatever the law) must not end the run first."""
    from pathlib import Path

    from lcons.scenario.build import load_scenario
    from lcons.simulate import simulate

    config = Path(__file__).resolve().parent.parent / "configs" / "obj1.yaml"
    problem = load_scenario(config, ["integrator.method=rkmk-dop853", "integrator.dt=null", "integrator.rtol=1e-8",
                                     "output.every=null", "output.dt=0.1", f"integrator.backend={backend}",
                                     "controller.Kp=1e150"]).problem
    with np.errstate(all="ignore"):
        result = simulate(problem)
    assert result.status == "diverged"
    assert result.message == "no starting step at t = 0 s: the field there is too large to take one"
