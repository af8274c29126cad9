"""Members that differ in numbers (gains, inertias, weights, graphs) integrated as one problem, the
union of their laws (ConsensusLaw.union, lcons.ensemble), and how a sweep groups them: each member's
numbers are its solo run's -- bit for bit for fixed steps on objectives I and III, within ulps on II
(the Laplacian solve) and on a non-diagonal dissipation, within the tolerance's bound for adaptive
steps."""

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from lcons.ensemble import simulate_ensemble
from lcons.error_functions import TraceErrorSO3
from lcons.integrators.rkmk import State
from lcons.kernels.law import CompiledLaw
from lcons.objectives.base import ConsensusLaw
from lcons.scenario.build import load_scenario
from lcons.simulate import simulate
from lcons.sweep import load_plan
from lcons.sweep.members import batch_class, batches, run_member, run_members

ROOT = Path(__file__).resolve().parent.parent
CONFIGS = {k: str(ROOT / "configs" / f"obj{k}.yaml") for k in (1, 2, 3)}
FIXED = ["integrator.method=rkmk4", "integrator.dt=0.01", "integrator.t_final=1", "output.every=10"]
#: what the members of each objective differ in (each also in its initial states, which the scenarios vary below)
NON_DIAGONAL_INERTIA = "agents.inertia=[[0.5, 0.02, 0.0], [0.02, 0.6, -0.01], [0.0, -0.01, 0.9]]"
VARIANTS = {
    1: [[], ["controller.Kp=2.5", "controller.KD=0.7"], [NON_DIAGONAL_INERTIA, "agents.alpha=[1, 2, 0.5, 1.5]"],
        ["graph.kind=star", "controller.P=[0.5, 1.5, 3]"]],
    2: [[], ["controller.Kp=2.5", "controller.KD=0.7"], [NON_DIAGONAL_INERTIA, "agents.alpha=[1, 2, 0.5, 1.5]"],
        ["graph.kind=star", "controller.P=[0.5, 1.5, 3]"]],
    3: [[], ["controller.Kp=2.5", "controller.KD=0.7"], [NON_DIAGONAL_INERTIA, "agents.alpha=[1, 2, 0.5, 1.5]"],
        ["graph.edges=[[r, 1], [1, 2], [2, 3], [3, 4]]", "controller.P=[0.5, 1.5, 3]"]],
}
#: a different start for each member: its Table I attitudes turned by its own amount about x
TURNS = ("agents.initial=[{{euler_deg: [{a}, 20, 20]}}, {{euler_deg: [30, {a}, 30]}}, {{euler_deg: [50, 50, {a}]}}, "
         "{{euler_deg: [70, 70, 70], omega_deg_s: [2, 2, 2]}}]")


def built_members(objective, extra=(), law="paper"):
    out = []
    for b, changes in enumerate(VARIANTS[objective]):
        if law != "paper":  # the baselines have no Lyapunov weights alpha, nor error-function weights
            changes = [c for c in changes if not c.startswith(("agents.alpha", "controller.P"))]
        out.append(load_scenario(CONFIGS[objective], [*extra, *changes, f"controller.law={law}",
                                                     TURNS.format(a=10 + 17 * b)]))
    return out


def same(batched, alone, objective, what):
    if objective == 2:  # the Laplacian solve (one factorisation of the block-diagonal Laplacian): ulps
        np.testing.assert_allclose(batched, alone, rtol=1e-14, atol=1e-15, err_msg=what)
    else:
        np.testing.assert_array_equal(batched, alone, err_msg=what)


def state_of(problems):
    ref = problems[0].law.reference
    return State(np.concatenate([p.g0 for p in problems]), np.concatenate([p.v0 for p in problems]),
                 None if ref is None else np.asarray(ref.g0, dtype=float))


@pytest.mark.parametrize("objective, law", [(1, "paper"), (2, "paper"), (3, "paper"), (1, "chordal"), (1, "geodesic"),
                                            (2, "chordal"), (3, "chordal")])
def test_a_union_evaluates_every_member_as_its_own_law(objective, law):
    """Accelerations (numpy and compiled), Lyapunov functions and disagreements of the union at a
    state are each member's own at its part of the state: every member differs from the others in
    its gains, inertia (non-diagonal), weights or edges, so a member read with another's numbers,
    or a per-member total summed across members, differs at O(1)."""
    problems = [b.problem for b in built_members(objective, law=law)]
    laws = [p.law for p in problems]
    union = ConsensusLaw.union(laws)
    assert union.members == len(laws) and union.agents.n == 4 * len(laws)
    s = state_of(problems)
    acc = union.acceleration(0.3, s)
    lyapunov, disagreement = union.lyapunov_and_disagreement(0.3, s)
    assert lyapunov.shape == disagreement.shape == (len(laws),)
    compiled = CompiledLaw(union).acceleration(0.3, s) if _compiles(union) else None
    for b, (law_b, p) in enumerate(zip(laws, problems)):
        own = State(p.g0, p.v0, s.g_driven)
        same(acc[4 * b:4 * b + 4], law_b.acceleration(0.3, own), objective, f"acceleration {b}")
        l_b, d_b = law_b.lyapunov_and_disagreement(0.3, own)
        same(lyapunov[b], l_b, objective, f"lyapunov {b}")
        assert disagreement[b] == d_b
        if compiled is not None:
            same(compiled[4 * b:4 * b + 4], CompiledLaw(law_b).acceleration(0.3, own), objective, f"compiled {b}")
    assert len({float(x) for x in lyapunov}) == len(laws)  # the members do differ


def _compiles(law) -> bool:
    from lcons.kernels.law import unsupported

    return unsupported(law) is None


def test_a_non_diagonal_dissipation_per_member_is_within_ulps():
    """``R_diss`` per agent is applied by one einsum, a member's own ``x @ R.T`` by BLAS: for a
    diagonal ``R`` both are exact products, for a full one the three-term sums may round apart."""
    extra = ["controller.R_diss=[[2.0, 0.3, 0.1], [0.3, 1.5, 0.0], [0.1, 0.0, 1.0]]"]
    problems = [b.problem for b in built_members(1, extra)]
    union = ConsensusLaw.union([p.law for p in problems])
    s = state_of(problems)
    acc = union.acceleration(0.0, s)
    for b, p in enumerate(problems):
        np.testing.assert_array_max_ulp(acc[4 * b:4 * b + 4], p.law.acceleration(0.0, State(p.g0, p.v0)), maxulp=4)
    first = CompiledLaw(problems[0].law).acceleration(0.0, state_of(problems[:1]))
    assert np.array_equal(CompiledLaw(union).acceleration(0.0, s)[:4], first)


@pytest.mark.parametrize("backend, objective", [
    pytest.param(backend, objective, id=f"{backend}-{objective}",
                 marks=pytest.mark.slow if (backend, objective) in {("numpy", 2), ("numpy", 3)} else ())
    for objective in (1, 2, 3) for backend in ("numpy", "compiled")])
def test_fixed_step_union_members_equal_their_solo_runs(objective, backend):
    problems = [dataclasses.replace(b.problem, backend=backend) for b in built_members(objective, FIXED)]
    union = ConsensusLaw.union([p.law for p in problems])
    g0, v0 = np.stack([p.g0 for p in problems]), np.stack([p.v0 for p in problems])
    batch = simulate_ensemble(problems[0], g0, v0, backend, union)
    assert batch.status == "completed" and batch.members == len(problems)
    for b, p in enumerate(problems):
        alone = simulate(p)
        assert np.array_equal(alone["time"], batch.time)
        for key in ("lyapunov", "disagreement", "constraint"):
            same(batch.metrics[key][:, b], alone[f"metrics/{key}"], objective, key)
        # the batch's inputs come from its accelerations, a solo compiled run's from the numpy law: ulps
        for key in ("peak_input", "control_effort"):
            assert batch.effort[key][b] == pytest.approx(alone.attrs[key], rel=1e-13), key


def test_adaptive_union_members_are_within_the_tolerance_bound():
    """The union steps as its hardest member needs (the largest of the members' own error norms), so
    each member is within ``C rtol (1 + |x|)`` of its run at rtol 1e-12, as Monte Carlo batches are
    (tests/test_ensemble.py derives ``C = 5``)."""
    adaptive = ["integrator.method=rkmk-dop853", "integrator.dt=null", "integrator.rtol=1e-8", "output.every=null",
                "output.dt=0.25", "integrator.t_final=3"]
    problems = [dataclasses.replace(b.problem, backend="compiled") for b in built_members(1, adaptive)]
    union = ConsensusLaw.union([p.law for p in problems])
    batch = simulate_ensemble(problems[0], np.stack([p.g0 for p in problems]), np.stack([p.v0 for p in problems]),
                              "compiled", union)
    within_the_bound(batch, problems, 1e-8)


def within_the_bound(batch, problems, rtol: float) -> None:
    """Each member of an adaptive ``batch`` within ``5 rtol (1 + |x|)`` of its run at rtol 1e-12, at the
    same record times (tests/test_ensemble.py derives the 5)."""
    for b, p in enumerate(problems):
        exact = simulate(dataclasses.replace(p, rtol=1e-12, atol=1e-15))
        assert np.array_equal(exact["time"], batch.time)
        for key in ("lyapunov", "disagreement"):
            x = exact[f"metrics/{key}"]
            assert np.all(np.abs(batch.metrics[key][:, b] - x) <= 5 * rtol * (1 + np.abs(x))), (key, b)


def test_a_union_refuses_members_that_differ_in_more_than_numbers():
    one = built_members(1)[0].problem.law
    with pytest.raises(ValueError, match="share their law"):
        ConsensusLaw.union([one, load_scenario(CONFIGS[1], ["controller.law=chordal"]).problem.law])
    class Mine(TraceErrorSO3):  # a user's subclass: its formulas may read P as one row, so no weights per edge
        pass

    theirs = type(one)(one.agents, one.graph, Mine([1, 2, 3]), one.gains, one.reference, options=one.options)
    with pytest.raises(ValueError, match="share their law"):
        ConsensusLaw.union([one, theirs])
    other_P = load_scenario(CONFIGS[1], ["controller.P=[1, 2, 3]"]).problem.law  # the group's own: weights per edge
    assert ConsensusLaw.union([one, other_P]).psi.P.tolist() == [[1.0] * 3] * 6 + [[1.0, 2.0, 3.0]] * 6  # 6 arcs each
    with pytest.raises(ValueError, match="4 agents and 6 edges each"):
        ConsensusLaw.union([one, load_scenario(CONFIGS[1], ["graph.kind=complete"]).problem.law])
    assert ConsensusLaw.union([one]) is one


# -- sweeps: which members share a batch -----------------------------------------------------------

GRID = f"""\
name: u
base: {ROOT / 'configs' / 'obj1.yaml'}
set: {{integrator.t_final: 0.5, integrator.dt: 0.01, output.every: 5}}
grid:
  controller.Kp: [1, 4]
  agents.alpha: [1, 2]
  graph.kind: [path, star]
"""


def write(tmp_path, text):
    path = tmp_path / "sweep.yaml"
    path.write_text(text)
    return path


@pytest.mark.parametrize("backend", ["numpy", "compiled"])
def test_grid_points_that_differ_in_numbers_run_as_one_batch_with_their_solo_rows(tmp_path, backend):
    """Sixteen points that differ in Kp, alpha, the graph (the same agent and edge counts) and the
    error function's weights are one batch; each row is the member's solo row, number for number
    (the inputs within ulps), tau_L its own weights'."""
    plan = load_plan(write(tmp_path, GRID + "  controller.P: [[1, 1, 1], [1, 2, 3]]\n"),
                     [f"set.integrator.backend={backend}"])
    assert batches(plan, list(range(16))) == [list(range(16))]
    rows = run_members(plan, list(range(16)))
    assert {r["batch"] for r in rows} == {16} and sorted({r["tau_L"] for r in rows}) == [2.0, 3.0]  # 1 + 1, 1 + 2
    for row in rows:
        alone = run_member(plan, plan.member(row["member"]))
        assert alone["batch"] == 1 and alone["backend"] == row["backend"] == backend
        for key, value in alone.items():
            if key in ("wall_time_s", "batch", "rhs_evaluations", "message"):
                continue
            if key in ("peak_torque", "control_effort"):
                assert row[key] == pytest.approx(value, rel=1e-13), key
            else:
                assert row[key] == value or (value != value and row[key] != row[key]), (key, row[key], value)
    assert len({r["lyapunov_final"] for r in rows}) == 16


def test_batch_classes_part_members_that_differ_in_more_than_numbers(tmp_path):
    """Points part where their problems differ in more than the union's numbers: the step size, the
    law, the edge count (a complete graph); Monte Carlo members that draw their own link failures run
    alone (tests/test_switching_union.py: members that switch together share). The error function's
    weights (P) are numbers of the union (one per edge)."""
    text = GRID.replace("  graph.kind: [path, star]\n", "  graph.kind: [path, star, complete]\n")
    plan = load_plan(write(tmp_path, text))
    kinds = [batch_class(plan, p) for p in range(len(plan.points))]
    by_graph = {plan.points[p]["graph.kind"]: kinds[p] for p in range(len(plan.points))}
    assert by_graph["path"] == by_graph["star"] != by_graph["complete"]
    assert len(set(kinds)) == 2
    assert [len(b) for b in batches(plan, list(range(len(plan))))] == [8, 4]
    same_numbers = load_plan(write(tmp_path, GRID.replace("  agents.alpha: [1, 2]\n", "")))
    assert batch_class(same_numbers, 0) == batch_class(plan, 0)
    weighted = load_plan(write(tmp_path, GRID.replace("  agents.alpha: [1, 2]\n", "")), ["set.controller.P=[1, 1, 2]"])
    assert batch_class(weighted, 0) == batch_class(plan, 0)
    for change in ("integrator.dt=0.005", "controller.law=chordal"):
        other = load_plan(write(tmp_path, GRID.replace("  agents.alpha: [1, 2]\n", "")), [f"set.{change}"])
        assert batch_class(other, 0)[0] == "shared" and batch_class(other, 0) != batch_class(plan, 0), change
    switching = load_plan(write(tmp_path, GRID.replace(
        "set: {", "set: {graph.failures: {rate_hz: 0.5, mean_outage_s: 0.2, seed: 1}, ")
        + "monte_carlo: {count: 3, seed: 0, initial: {max_angle_deg: 60}}\n"))
    assert batch_class(switching, 0) is None and batches(switching, [0, 1, 2]) == [[0], [1], [2]]


FAILING = "{rate_hz: 0.5, mean_outage_s: 0.2, seed: 1}"


@pytest.mark.parametrize("switching", [0, 1])
def test_a_first_point_that_runs_alone_leaves_the_others_batched(tmp_path, switching):
    """A grid whose first point switches graphs (link failures: each member alone) still batches the
    points that do not, whichever comes first."""
    failures = ["null"] * 3
    failures[switching] = FAILING
    text = GRID.replace("  agents.alpha: [1, 2]\n  graph.kind: [path, star]\n", "").replace(
        "controller.Kp: [1, 4]", f"graph.failures: [{', '.join(failures)}]")
    text += "monte_carlo: {count: 3, seed: 0, initial: {distribution: haar, max_angle_deg: 90}}\n"
    plan = load_plan(write(tmp_path, text))
    assert batch_class(plan, switching) is None
    got = batches(plan, list(range(9)))
    assert sorted(map(sorted, got)) == sorted([[3 * switching + k] for k in range(3)] +
                                              [[3 * p + k for p in range(3) if p != switching for k in range(3)]])


def test_monte_carlo_members_of_points_that_differ_in_gains_share_a_batch(tmp_path):
    """Monte Carlo members of two KD values: one batch of both points' members, each drawn as its
    solo run draws it (its point's random spec, its own seed)."""
    text = GRID.replace("  agents.alpha: [1, 2]\n  graph.kind: [path, star]\n", "").replace(
        "controller.Kp: [1, 4]", "controller.KD: [1, 3]")
    text += "monte_carlo: {count: 3, seed: 0, initial: {distribution: haar, max_angle_deg: 90}}\n"
    plan = load_plan(write(tmp_path, text))
    rows = run_members(plan, list(range(6)))
    assert [r["batch"] for r in rows] == [6] * 6
    for i in (1, 4):
        alone = run_member(plan, plan.member(i))
        assert json.dumps([alone[k] for k in ("uid", "seed", "lyapunov_initial", "lyapunov_final", "final_disagreement")]) \
            == json.dumps([rows[i][k] for k in ("uid", "seed", "lyapunov_initial", "lyapunov_final", "final_disagreement")])


@pytest.mark.parametrize("objective", [1, 2, pytest.param(3, marks=pytest.mark.slow)])
def test_members_with_a_full_dissipation_matrix_keep_their_solo_rows(tmp_path, objective):
    """A full ``R_diss`` (numpy backend): a batch of two points' Monte Carlo members (a union) gives each
    member its solo row bit for bit. ``Gains.dissipate`` was a matrix product alone and an einsum in a
    union, which rounded differently: 5-6 of 6 rows were an ulp off (found by review); both now sum
    ``R_ij x_j`` in the order of ``j``."""
    text = (f"name: r\nbase: {CONFIGS[objective]}\n"
            "set: {integrator.t_final: 1.0, integrator.dt: 0.01, output.every: 10, integrator.backend: numpy,\n"
            "      controller.R_diss: [[2.0, 0.3, 0.1], [0.3, 1.7, 0.2], [0.1, 0.2, 2.2]]}\n"
            "grid:\n  controller.Kp: [1.0, 2.0]\n"
            "monte_carlo: {count: 3, seed: 0, initial: {max_angle_deg: 60}}\n")
    _one_batch_of_solo_rows(load_plan(write(tmp_path, text)), 6,
                            ("lyapunov_final", "final_disagreement", "control_effort", "peak_torque", "settle_time_s"))


def _one_batch_of_solo_rows(plan, count: int, keys: tuple) -> None:
    """The plan's ``count`` members run as one batch, each row its member's solo row in ``keys`` bit for bit."""
    rows = run_members(plan, list(range(count)))
    assert [r["batch"] for r in rows] == [count] * count
    for row in rows:
        alone = run_member(plan, plan.member(row["member"]))
        for key in keys:
            assert row[key] == alone[key] or (row[key] != row[key] and alone[key] != alone[key]), (key, row["member"])


def test_members_with_many_edges_keep_their_solo_rows(tmp_path):
    """Ten agents on a path and a star (18 edges each): past 8 terms numpy sums pairwise, so a total
    summed in another order than the solo run's would show in the last bits."""
    text = GRID.replace("  agents.alpha: [1, 2]\n", "").replace(
        "set: {", "set: {agents.count: 10, agents.initial: {random: {seed: 3, max_omega_deg_s: 20}}, ")
    _one_batch_of_solo_rows(load_plan(write(tmp_path, text)), 4,
                            ("lyapunov_initial", "lyapunov_final", "final_disagreement", "settle_time_s", "certificate_value"))


def test_a_union_of_laws_that_rebuild_their_kernel_keeps_its_members():
    """The geodesic law with reshaping builds its own edge kernel when configured: a union's must still
    split totals per member (it once fell back to one member at a time)."""
    laws = [load_scenario(CONFIGS[1], ["controller.law=geodesic", "controller.reshape={rho_rad: 2.0}",
                                       f"controller.Kp={kp}"]).problem.law for kp in (1.0, 2.0)]
    union = ConsensusLaw.union(laws)
    assert union.kernel.members == 2
    problems = [load_scenario(CONFIGS[1], [f"controller.Kp={kp}"]).problem for kp in (1.0, 2.0)]
    lyapunov, disagreement = union.lyapunov_and_disagreement(0.0, state_of(problems))
    assert lyapunov.shape == disagreement.shape == (2,)
    for b, law in enumerate(laws):
        l_b, d_b = law.lyapunov_and_disagreement(0.0, State(problems[b].g0, problems[b].v0))
        assert lyapunov[b] == l_b and disagreement[b] == d_b


@pytest.mark.parametrize("config, changes, backend", [
    pytest.param("se3-obj2.yaml", ["controller.position_weight=2.5", "controller.P=[0.5, 1.5, 3]"], "compiled",
                 id="se3-compiled"),
    pytest.param("se3-obj2.yaml", ["controller.position_weight=2.5", "controller.P=[0.5, 1.5, 3]"], "numpy",
                 id="se3-numpy", marks=pytest.mark.slow),
    pytest.param("se2-obj3.yaml", ["controller.position_weight=0.25", "controller.P=[2]"], "numpy", id="se2",
                 marks=pytest.mark.slow),
    pytest.param("so2-obj1.yaml", ["controller.P=[3]"], "numpy", id="so2"),
])
def test_members_that_differ_in_error_function_weights_equal_their_solo_runs(config, changes, backend):
    """Members whose error functions differ in their weights (P, and SE(n)'s position weight) are one
    union, each edge with its member's weights: each member's records are its solo run's (objective
    II within the Laplacian's ulps). On numpy, SO(2)'s one-component states put a member's slopes
    at an offset the stage combination's BLAS product rounds differently (its tail elements: seen
    3.6e-15 on V ~ 10); that is a few ulp, and it is the numpy RKMK's, not the weights'."""
    path = ROOT / "configs" / config
    problems = [dataclasses.replace(load_scenario(path, [*FIXED, "output.dt=null", "integrator.rtol=null", *c]).problem,
                                    backend=backend)
                for c in ([], changes, [*changes[:1], "controller.Kp=1.7"])]
    union = ConsensusLaw.union([p.law for p in problems])
    assert np.ndim(union.psi.P) == 2 and len(union.psi.P) == union.graph.n_edges  # a row of weights per edge
    g0, v0 = np.stack([p.g0 for p in problems]), np.stack([p.v0 for p in problems])
    batch = simulate_ensemble(problems[0], g0, v0, backend, union)
    assert batch.status == "completed"
    objective = problems[0].law.objective
    for b, p in enumerate(problems):
        alone = simulate(p)
        for key in ("lyapunov", "disagreement", "constraint"):
            if config.startswith("so2"):
                np.testing.assert_allclose(batch.metrics[key][:, b], alone[f"metrics/{key}"], rtol=1e-15, atol=1e-15)
            else:
                same(batch.metrics[key][:, b], alone[f"metrics/{key}"], objective, key)
    assert len({float(batch.metrics["lyapunov"][-1, b]) for b in range(3)}) == 3
