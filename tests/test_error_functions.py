"""Error functions: gradients and hessvec against finite differences, critical points, tau_L.

Finite differences are fourth-order central with h = 1e-3: truncation ~1e-12, round-off
~1e-13 for O(1) values, so 1e-9 separates a right formula from a wrong one by many decades.
"""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from harness import central_diff, same_shape
from lcons.error_functions import QuadraticErrorRn, TraceErrorSO3, default_error_function
from lcons.groups import SO3, Rn

ERROR_FUNCTIONS = [
    TraceErrorSO3(),
    TraceErrorSO3((0.5, 1.2, 2.0)),
    QuadraticErrorRn(Rn(1), 2.0),
    QuadraticErrorRn(Rn(3), (1.0, 2.0, 3.0)),
]
over_error_functions = pytest.mark.parametrize("psi", ERROR_FUNCTIONS, ids=repr)


@over_error_functions
@given(data=st.data())
def test_gradient_is_the_left_trivialised_derivative(psi, data):
    g, xi = data.draw(same_shape(psi.group, "element", "algebra"))
    G = psi.group
    derivative = central_diff(lambda s: psi.value(G.compose(g, G.exp(s * xi))))
    np.testing.assert_allclose(np.sum(psi.grad(g) * xi, axis=-1), derivative, rtol=0, atol=1e-9)


@over_error_functions
@given(data=st.data())
def test_hessvec_is_the_derivative_of_the_gradient(psi, data):
    g, w = data.draw(same_shape(psi.group, "element", "algebra"))
    G = psi.group
    derivative = central_diff(lambda s: psi.grad(G.compose(g, G.exp(s * w))))
    np.testing.assert_allclose(psi.hessvec(g, w), derivative, rtol=0, atol=1e-9)


@over_error_functions
@given(data=st.data())
def test_nonnegative_symmetric_and_zero_only_at_identity(psi, data):
    (g,) = data.draw(same_shape(psi.group, "element"))
    G = psi.group
    assert np.all(psi.value(g) >= -1e-15)
    np.testing.assert_allclose(psi.value(G.inverse(g)), psi.value(g), atol=1e-13)
    e = G.identity()
    assert psi.value(e) == 0.0
    np.testing.assert_array_equal(psi.grad(e), np.zeros(G.dim))


@over_error_functions
def test_hessian_at_identity_is_positive_definite(psi):
    G = psi.group
    H = np.stack([psi.hessvec(G.identity(), e) for e in np.eye(G.dim)], axis=-1)
    np.testing.assert_allclose(H, H.T, atol=1e-15)
    assert np.min(np.linalg.eigvalsh(H)) > 0


def test_trace_error_critical_points_and_tau_L():
    psi = TraceErrorSO3((0.5, 1.2, 2.0))
    points = psi.critical_points()
    np.testing.assert_allclose(psi.grad(points), 0.0, atol=1e-15)
    # Psi(exp(pi e_k)) is the sum of the weights other than p_k
    np.testing.assert_allclose(psi.value(points), [0.0, 3.2, 2.5, 1.7], atol=1e-15)
    assert psi.tau_L == pytest.approx(1.7, abs=1e-15)
    assert TraceErrorSO3().tau_L == pytest.approx(2.0, abs=1e-15)


def test_trace_error_is_not_critical_elsewhere(rng):
    psi = TraceErrorSO3((0.5, 1.2, 2.0))
    R = SO3.exp(rng.uniform(-np.pi, np.pi, size=(1000, 3)))
    grad_norm = np.linalg.norm(psi.grad(R), axis=-1)
    critical = np.min(np.linalg.norm(R[:, None] - psi.critical_points()[None], axis=(-2, -1)), axis=1)
    # away from the four critical points the gradient does not vanish
    assert np.all(grad_norm[critical > 0.1] > 1e-3)


def test_trace_error_matches_its_definition(rng):
    P = np.array([0.5, 1.2, 2.0])
    psi = TraceErrorSO3(P)
    R = SO3.exp(rng.normal(size=(20, 3)))
    expected = 0.5 * np.trace(np.diag(P) @ (np.eye(3) - R), axis1=-2, axis2=-1)
    np.testing.assert_allclose(psi.value(R), expected, atol=1e-15)
    # SPEC 1 closed form of hessvec: 1/2 (tr(R^T P) I - R^T P) w
    w = rng.normal(size=(20, 3))
    RtP = np.swapaxes(R, -1, -2) @ np.diag(P)
    closed = 0.5 * (np.trace(RtP, axis1=-2, axis2=-1)[:, None] * w - np.einsum("nij,nj->ni", RtP, w))
    np.testing.assert_allclose(psi.hessvec(R, w), closed, atol=1e-15)


def test_quadratic_error_has_no_other_critical_value():
    assert QuadraticErrorRn(Rn(2)).tau_L == np.inf


@pytest.mark.parametrize("P", [(1.0, -1.0, 1.0), (1.0, 1.0), (0.0, 1.0, 1.0), (np.nan, 1, 1)])
def test_bad_weights_are_rejected(P):
    with pytest.raises(ValueError, match="positive weights"):
        TraceErrorSO3(P)


def test_default_error_function_per_group():
    assert isinstance(default_error_function(SO3), TraceErrorSO3)
    assert isinstance(default_error_function(Rn(2), (1.0, 3.0)), QuadraticErrorRn)


@pytest.mark.parametrize("theta", [1e-8, 1e-5, 1e-2, 1.0, 2.5, 3.1, np.pi])
def test_trace_error_is_relatively_accurate_at_every_angle(theta):
    # Psi(exp(theta n)) = sum_k p_k sin^2(theta/2) (1 - n_k^2) in closed form; the naive
    # 1 - R_kk loses all digits below theta ~ 1e-8 (and the Lyapunov floors with them).
    P = np.array([0.5, 1.2, 2.0])
    n = np.array([0.6, 0.0, 0.8])
    exact = np.sum(P * np.sin(theta / 2) ** 2 * (1 - n**2))
    assert TraceErrorSO3(P).value(SO3.exp(theta * n)) == pytest.approx(exact, rel=1e-12)


def test_trace_error_is_insensitive_to_round_off_off_the_group():
    # An element that left SO(3) by 1e-13 (what 10^4 steps of rounding can do) must not show a
    # potential of 1e-13: the error enters at second order.
    R = np.eye(3) * (1 + 1e-13)
    assert TraceErrorSO3().value(R) == 0.0


# -- weights per edge: a union of members (ConsensusLaw.union) ------------------------------------


def _weighted_pairs():
    from lcons.error_functions import CosineErrorSO2, PoseErrorSE2, PoseErrorSE3
    from lcons.groups import SE2, SE3, SO2

    return [
        (SO3, TraceErrorSO3((1.0, 1.0, 1.0)), TraceErrorSO3((0.5, 1.5, 3.0))),
        (SO2, CosineErrorSO2(1.0), CosineErrorSO2(2.5)),
        (Rn(3), QuadraticErrorRn(Rn(3), 1.0), QuadraticErrorRn(Rn(3), (1.0, 2.0, 3.0))),
        (SE3, PoseErrorSE3((1.0, 1.0, 1.0), 1.0), PoseErrorSE3((0.5, 1.5, 3.0), 2.5)),
        (SE2, PoseErrorSE2(1.0, 1.0), PoseErrorSE2(2.0, 0.25)),
    ]


@pytest.mark.parametrize("group, first, second", _weighted_pairs(), ids=lambda x: repr(x)[:30])
def test_weights_per_edge_give_each_edge_its_members_function_bit_for_bit(group, first, second, rng):
    """Two members of 3 edges each, over a leading axis of 5 records: each block of edges is its
    member's function, value, gradient and hessvec, to the last bit (the union's runs equal the
    members' solo runs only so); tau_L is the smaller member's."""
    united = first.on_edges([first, second], 3)
    g = group.exp(rng.normal(size=(5, 6, group.dim)))
    w = rng.normal(size=(5, 6, group.dim))
    for name, args in (("value", (g,)), ("grad", (g,)), ("hessvec", (g, w))):
        both = getattr(united, name)(*args)
        alone = np.concatenate([getattr(first, name)(*(a[:, :3] for a in args)),
                                getattr(second, name)(*(a[:, 3:] for a in args))], axis=1)
        assert np.array_equal(both, alone), name
    assert united.tau_L == min(first.tau_L, second.tau_L)


def test_weights_per_edge_only_for_a_class_that_declares_them():
    class Mine(TraceErrorSO3):  # a user's subclass: its own formulas may read P as one row
        pass

    plain = TraceErrorSO3()
    assert Mine((1.0, 2.0, 3.0)).on_edges([Mine(), Mine((1.0, 2.0, 3.0))], 2) is None
    assert plain.on_edges([plain, Mine((1.0, 2.0, 3.0))], 2) is None
    assert plain.on_edges([plain, QuadraticErrorRn(Rn(3), 1.0)], 2) is None
