"""Objective III members whose references differ (initial element, amplitude, frequency, phase,
constant velocity) integrated as one problem, each member following its own reference node
(lcons.reference.Reference.union, lcons.graphs.UnionGraph): each member's numbers are its solo
run's -- bit for bit for fixed steps, within the tolerance's bound for adaptive ones -- on numpy and
the compiled kernels, and a sweep over the reference's numbers is one batch."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from test_union import within_the_bound

from lcons.ensemble import simulate_ensemble
from lcons.kernels.law import CompiledLaw
from lcons.objectives.base import ConsensusLaw
from lcons.reference import ConstantVelocity, Reference, SinusoidVelocity, StackedVelocity, sinusoid
from lcons.scenario.build import load_scenario
from lcons.simulate import simulate
from lcons.sweep import load_plan
from lcons.sweep.members import batch_class, batches, run_member, run_members

ROOT = Path(__file__).resolve().parent.parent
OBJ3 = str(ROOT / "configs" / "obj3.yaml")
FIXED = ["integrator.method=rkmk4", "integrator.dt=0.01", "integrator.t_final=1", "output.every=10"]
ADAPTIVE = ["integrator.method=rkmk-dop853", "integrator.dt=null", "integrator.rtol=1e-8", "output.every=null",
            "output.dt=0.25", "integrator.t_final=2"]
#: each member's own reference (and one its own gain): a member read with another's reference, or
#: with the first member's, tracks another trajectory and differs at O(1)
REFERENCES = [[], ["reference.omega_deg_s.amplitude=[20, 5, 10]"],
              ["reference.euler_deg=[10, -20, 5]", "reference.omega_deg_s.frequency_hz=[0.3, 0.1, 0.2]"],
              ["reference.omega_deg_s.phase_deg=[45, 0, 10]", "controller.Kp=7"]]


def members(extra=(), law="paper", config=OBJ3, variants=REFERENCES, backend="numpy"):
    return [dataclasses.replace(load_scenario(config, [*extra, *v, f"controller.law={law}"]).problem, backend=backend)
            for v in variants]


def batch_of(problems, backend):
    union = ConsensusLaw.union([p.law for p in problems])
    assert union.reference.count == len(problems) and union.graph.references == len(problems)
    g0, v0 = np.stack([p.g0 for p in problems]), np.stack([p.v0 for p in problems])
    batch = simulate_ensemble(problems[0], g0, v0, backend, union)
    assert batch.status == "completed" and batch.members == len(problems)
    return batch


def test_references_stack_into_each_members_own_numbers():
    """The stacked profile's row ``b`` is member ``b``'s profile, bit for bit, at any time; equal
    references stay one shared node; references of other forms do not stack."""
    A = Reference(np.eye(3), sinusoid([0.1, 0.2, 0.3], [0.125, 0.3, 1.0], [0.0, 1.5, 0.2]))
    B = Reference(np.diag([1.0, -1.0, -1.0]), sinusoid([0.4, -0.2, 0.0], [0.5, 0.125, 2.0], [0.3, 0.0, -1.0]))
    assert Reference.union([A, Reference(np.eye(3), sinusoid([0.1, 0.2, 0.3], [0.125, 0.3, 1.0], [0.0, 1.5, 0.2]))]) is A
    both = Reference.union([A, B, A])
    assert both.count == 3 and both.g0.shape == (3, 3, 3)
    for t in (0.0, 0.37, 2.5, 1e3):
        for b, own in enumerate((A, B, A)):
            assert np.array_equal(both.velocity.value(t)[b], own.velocity.value(t))
            assert np.array_equal(both.velocity.derivative(t)[b], own.velocity.derivative(t))
    with pytest.raises(ValueError, match="differ in form"):
        Reference.union([A, Reference(np.eye(3), ConstantVelocity(np.array([0.1, 0.2, 0.3])))])
    twist = [Reference(np.eye(3), StackedVelocity((ConstantVelocity(np.array([v, 0.0])), ConstantVelocity(np.array([w])))))
             for v, w in ((0.5, 0.25), (0.2, -0.1))]
    stacked = Reference.union(twist)
    assert stacked.velocity.value(1.0).tolist() == [[0.5, 0.0, 0.25], [0.2, 0.0, -0.1]]
    assert stacked.velocity.derivative(1.0).shape == (2, 3)
    # a scalar frequency and phase beside vector amplitudes (found by review: stacked as (B,), they
    # broadcast across members): each member's parameters take their common shape first
    scalars = [Reference(np.eye(3), SinusoidVelocity(np.array([0.1, 0.2, 0.3]) * k, 0.2 * k, 0.1 * k)) for k in (1, 2, 3)]
    for members in (scalars, scalars[:2]):
        both = Reference.union(members)
        for b, own in enumerate(members):
            assert np.array_equal(both.velocity.value(0.7)[b], own.velocity.value(0.7))
            assert np.array_equal(both.velocity.derivative(0.7)[b], own.velocity.derivative(0.7))

    class Mine(ConstantVelocity):  # a user's profile without numbers: equal ones share, others refuse
        def numbers(self):
            raise NotImplementedError

    with pytest.raises(ValueError, match="no numbers"):
        Reference.union([Reference(np.eye(3), Mine(np.ones(3))), Reference(np.eye(3), Mine(np.zeros(3)))])


def test_the_kernels_refuse_a_state_with_another_count_of_driven_elements():
    """The kernels index the driven elements by node, unchecked: a union of members with their own
    references given one driven element is refused, not read past its end."""
    problems = members(FIXED)
    union = ConsensusLaw.union([p.law for p in problems])
    from lcons.integrators.rkmk import State

    one = State(np.concatenate([p.g0 for p in problems]), np.concatenate([p.v0 for p in problems]), np.eye(3))
    with pytest.raises(ValueError, match="1 driven elements, the law 4 references"):
        CompiledLaw(union).acceleration(0.0, one)


def test_a_union_evaluates_each_member_against_its_own_reference():
    """Accelerations (numpy and compiled), Lyapunov functions and disagreements of the union are each
    member's own with its own reference element and velocity."""
    problems = members(FIXED)
    union = ConsensusLaw.union([p.law for p in problems])
    rotations = [load_scenario(OBJ3, ["reference.euler_deg=[30, 10, -40]"]).problem.law.reference.g0,
                 np.eye(3), problems[2].law.reference.g0, np.diag([1.0, -1.0, -1.0])]
    from lcons.integrators.rkmk import State

    s = State(np.concatenate([p.g0 for p in problems]), np.concatenate([p.v0 for p in problems]), np.stack(rotations))
    acc = union.acceleration(0.7, s)
    compiled = CompiledLaw(union).acceleration(0.7, s)
    lyapunov, disagreement = union.lyapunov_and_disagreement(0.7, s)
    for b, p in enumerate(problems):
        own = State(p.g0, p.v0, rotations[b])
        assert np.array_equal(acc[4 * b:4 * b + 4], p.law.acceleration(0.7, own)), b
        assert np.array_equal(compiled[4 * b:4 * b + 4], CompiledLaw(p.law).acceleration(0.7, own)), b
        assert (lyapunov[b], disagreement[b]) == tuple(p.law.lyapunov_and_disagreement(0.7, own))
    assert len({float(x) for x in disagreement}) == len(problems)


@pytest.mark.parametrize("backend, law", [("numpy", "paper"), ("compiled", "paper"), ("numpy", "chordal")])
def test_fixed_step_members_with_their_own_references_equal_their_solo_runs(backend, law):
    problems = members(FIXED, law, backend=backend)
    batch = batch_of(problems, backend)
    for b, p in enumerate(problems):
        alone = simulate(p)
        assert np.array_equal(alone["time"], batch.time)
        for key in ("lyapunov", "disagreement", "constraint"):
            assert np.array_equal(batch.metrics[key][:, b], alone[f"metrics/{key}"]), (key, b)
        for key in ("peak_input", "control_effort"):
            assert batch.effort[key][b] == pytest.approx(alone.attrs[key], rel=1e-13), key
    assert len({float(batch.metrics["disagreement"][-1, b]) for b in range(len(problems))}) == len(problems)


def test_adaptive_members_with_their_own_references_are_within_the_tolerance_bound():
    """The union steps as its hardest member needs, each member's error norm over its agents and its
    own reference: within ``5 rtol (1 + |x|)`` of its run at rtol 1e-12 (tests/test_ensemble.py). On
    the compiled loop; numpy's per-member norm and starting step equal the compiled ones
    (tests/test_kernels.py, "own references"), and its run took 18-33 s here."""
    problems = members(ADAPTIVE, backend="compiled")
    within_the_bound(batch_of(problems, "compiled"), problems, 1e-8)


def test_se2_members_with_their_own_twists_equal_their_solo_runs():
    """SE(2)'s reference is a stacked twist (forward speed, turn rate): each part stacks per member."""
    variants = [[], ["reference.velocity.value=[0.3, 0.1]"], ["reference.omega_deg_s.value=[-5]", "reference.position=[1, 0]"]]
    problems = members([*FIXED, "output.dt=null", "integrator.rtol=null"], config=str(ROOT / "configs" / "se2-obj3.yaml"),
                       variants=variants)
    batch = batch_of(problems, "numpy")
    for b, p in enumerate(problems):
        alone = simulate(p)
        for key in ("lyapunov", "disagreement"):
            assert np.array_equal(batch.metrics[key][:, b], alone[f"metrics/{key}"]), (key, b)


GRID = f"""\
name: r
base: {OBJ3}
set: {{integrator.t_final: 0.5, integrator.dt: 0.01, output.every: 10, integrator.backend: %s}}
grid:
  reference.omega_deg_s.amplitude: [[10, 10, 10], [20, 5, 10]]
  reference.euler_deg: [[0, 0, 0], [10, -20, 5]]
  controller.Kp: [20, 7]
"""
KEYS = ("status", "converged", "final_disagreement", "settle_time_s", "lyapunov_initial", "lyapunov_final",
        "max_constraint", "certified", "certificate_value", "peak_torque", "control_effort")


@pytest.mark.parametrize("backend", ["numpy", pytest.param("compiled", marks=pytest.mark.slow)])
def test_a_sweep_over_the_reference_is_one_batch_of_solo_rows(tmp_path, backend):
    path = tmp_path / "sweep.yaml"
    path.write_text(GRID % backend)
    plan = load_plan(path)
    everyone = list(range(len(plan)))
    assert batches(plan, everyone) == [everyone]
    rows = run_members(plan, everyone)
    assert [r["batch"] for r in rows] == [len(plan)] * len(plan)
    for row in rows:
        alone = run_member(plan, plan.member(row["member"]))
        assert alone["batch"] == 1 and alone["status"] == "completed"
        for key in KEYS:
            if key in ("peak_torque", "control_effort"):
                assert row[key] == pytest.approx(alone[key], rel=1e-13), key
            else:
                assert row[key] == alone[key] or (row[key] != row[key] and alone[key] != alone[key]), (key, row["member"])
    assert len({r["final_disagreement"] for r in rows}) == len(plan)


def test_references_of_other_forms_or_through_real_loops_part(tmp_path):
    """Two constant references share a class, a sinusoidal one is another form: another class.
    Through a real loop (a delay), whose links' histories hold one reference node, members with other
    references part too, and each row is still its member's."""
    forms = tmp_path / "forms.yaml"
    forms.write_text(f"name: f\nbase: {OBJ3}\nset: {{integrator.t_final: 0.5, integrator.dt: 0.01}}\ngrid:\n"
                     "  reference.omega_deg_s: [{kind: constant, value: [1, 2, 3]}, {kind: constant, value: [3, 2, 1]},\n"
                     "    {kind: sinusoid, amplitude: [1, 2, 3], frequency_hz: [0.1, 0.1, 0.1], phase_deg: [0, 0, 0]}]\n")
    plan = load_plan(forms)
    kinds = [batch_class(plan, p) for p in range(3)]
    assert kinds[0] == kinds[1] != kinds[2] and kinds[2][0] == "shared"
    delayed = tmp_path / "delayed.yaml"
    delayed.write_text((GRID % "numpy").replace("integrator.backend: numpy", "integrator.backend: numpy, "
                                                "communication: {delay: {seconds: 0.02}}"))
    plan = load_plan(delayed)
    assert len({batch_class(plan, p) for p in range(len(plan.points))}) == 4  # the reference's 4 points, Kp shared
    rows = run_members(plan, [0, 1, 2])
    assert {r["status"] for r in rows} == {"completed"} and [r["batch"] for r in rows] == [2, 2, 1]
    assert rows[0]["final_disagreement"] == run_member(plan, plan.member(0))["final_disagreement"]


def test_a_union_through_real_loops_refuses_members_with_their_own_references():
    """A link's delay line holds one reference node: members whose references differ cannot share one
    union of loops (their batch classes part them first; this is the guard behind them)."""
    from lcons.plant import Loop

    loops = [p.loop for p in members(["communication.delay.seconds=0.02", *FIXED], variants=REFERENCES[:2])]
    assert all(loop is not None for loop in loops)
    with pytest.raises(ValueError, match="share their reference"):
        Loop.union(loops, [0, 1])
    same = [p.loop for p in members(["communication.delay.seconds=0.02", *FIXED], variants=[[], ["controller.Kp=3"]])]
    assert Loop.union(same, [0, 1]).law.reference.count == 1


def test_a_reference_read_at_record_times_is_read_at_each_time_alone():
    """``Reference.velocity_at`` / ``acceleration_at``: ``(count, m)`` at a time, ``(T, count, m)`` at record
    times (simulate's chunks), each row the profile at its time alone, for one reference and a union's."""
    one = Reference(np.eye(3), sinusoid([0.1, 0.2, 0.3], [0.5, 0.25, 1.0], [0.0, 1.0, 2.0]))
    other = Reference(np.eye(3), sinusoid([0.3, 0.1, 0.2], [0.2, 0.5, 0.75], [1.0, 0.0, 0.5]))
    times = np.array([0.0, 0.1, 0.7, 1.0 / 3.0, 12.5])
    for ref in (one, Reference.union([one, other])):
        for at, profile in ((ref.velocity_at, ref.velocity.value), (ref.acceleration_at, ref.velocity.derivative)):
            assert at(0.3).shape == (ref.count, 3) and np.array_equal(at(0.3).ravel(), np.ravel(profile(0.3)))
            many = at(times)
            assert many.shape == (times.size, ref.count, 3)
            for k, t in enumerate(times):
                assert np.array_equal(many[k], at(float(t)))
            assert not np.array_equal(many[1], many[2])
