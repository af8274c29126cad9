"""Members of a switching graph that switch together run as one batch (lcons.switching.SwitchedUnion,
lcons.ensemble): the union of their laws on each topology, every member on its own graph's links.
Each row is the member's solo row -- bit for bit for fixed steps on objectives I and III, within
ulps on II (the Laplacian solve), within the tolerance's bound for adaptive steps -- on numpy and the
compiled kernels; members that draw their own link failures still run alone."""

from pathlib import Path

import numpy as np
import pytest

from lcons.sweep import load_plan
from lcons.sweep.members import batch_class, batches, run_member, run_members
from lcons.switching import SwitchedUnion

ROOT = Path(__file__).resolve().parent.parent
#: the link 2-3 (objectives I, II) or the arc 1->3 (III) down from 0.2 s to 0.6 s; 0.2 and 0.6 are grid points
SCHEDULES = {
    1: "[{at: 0, kind: path}, {at: 0.2, kind: edges, edges: [[1, 2], [3, 4]]}, {at: 0.6, kind: path}]",
    2: "[{at: 0, kind: path}, {at: 0.2, kind: edges, edges: [[1, 2], [3, 4]]}, {at: 0.6, kind: path}]",
    3: "[{at: 0, kind: edges, directed: true, edges: [[r, 1], [1, 2], [1, 3], [3, 4]]},"
       " {at: 0.2, kind: edges, directed: true, edges: [[r, 1], [1, 2], [3, 4]]},"
       " {at: 0.6, kind: edges, directed: true, edges: [[r, 1], [1, 2], [1, 3], [3, 4]]}]",
}
#: the rows' numbers compared (the batch's evaluations, wall time and message are its own)
KEYS = ("status", "converged", "final_disagreement", "settle_time_s", "initial_spread_deg", "lyapunov_initial",
        "lyapunov_final", "max_constraint", "certified", "certificate_value", "tau_L", "peak_torque",
        "control_effort", "path_length_deg")


def sweep(tmp_path, objective: int, integrator: str, grid: str, monte_carlo: bool = True,
          graph: str | None = None, spread_deg: float = 60) -> Path:
    path = tmp_path / "sweep.yaml"
    path.write_text(f"name: s\nbase: {ROOT / 'configs' / f'obj{objective}.yaml'}\n"
                    f"set: {{{integrator}, graph: {{schedule: {graph or SCHEDULES[objective]}}}}}\n"
                    f"grid:\n{grid}"
                    + ("monte_carlo: {count: 3, seed: 0, initial: "
                       f"{{max_angle_deg: {spread_deg}, max_omega_deg_s: {spread_deg / 6}}}}}\n" if monte_carlo else ""))
    return path


FIXED = "integrator.method: rkmk4, integrator.dt: 0.01, integrator.t_final: 1.0, output.every: 5"
ADAPTIVE = ("integrator.method: rkmk-dop853, integrator.dt: null, integrator.rtol: 1.0e-9, integrator.t_final: 1.0, "
            "output.every: null, output.dt: 0.05")


def rows_against_solo(plan, count: int, exact: bool, rel: float = 0.0, absolute: float = 0.0) -> list[dict]:
    """The plan's first ``count`` members run as one batch; each row against its solo row: equal, or
    within ``rel``/``absolute`` (the NaN of an unsettled member is its solo run's NaN)."""
    everyone = list(range(count))
    assert batches(plan, everyone) == [everyone]
    rows = run_members(plan, everyone)
    assert [r["batch"] for r in rows] == [count] * count  # a batch that raised would fall back to solo rows
    for row in rows:
        alone = run_member(plan, plan.member(row["member"]))
        assert alone["batch"] == 1 and alone["status"] == "completed"
        for key in KEYS:
            a, b = alone[key], row[key]
            if isinstance(a, float) and a != a:
                assert b != b, (key, row["member"])
            elif exact or not isinstance(a, float):
                assert b == a, (key, row["member"], b, a)
            else:
                assert b == pytest.approx(a, rel=rel, abs=absolute), (key, row["member"])
    return rows


@pytest.mark.parametrize("objective, backend", [(1, "numpy"), (1, "compiled"), (3, "numpy"),
                                                pytest.param(3, "compiled", marks=pytest.mark.slow)])
def test_fixed_step_members_that_switch_together_keep_their_solo_rows(tmp_path, objective, backend):
    """Points that differ in gains and inertia, three Monte Carlo members each, on one schedule: one
    batch, each row its solo row bit for bit (the switches on grid points, as alone)."""
    grid = "  controller.Kp: [1.0, 3.0]\n  agents.inertia: [[0.23, 0.28, 0.35], [0.5, 0.4, 0.3]]\n"
    plan = load_plan(sweep(tmp_path, objective, f"{FIXED}, integrator.backend: {backend}", grid))
    rows = rows_against_solo(plan, 12, exact=True)
    assert len({r["lyapunov_final"] for r in rows}) == 12
    assert not any(r["certified"] for r in rows)  # no theorem covers a switching graph


@pytest.mark.parametrize("backend", ["numpy", pytest.param("compiled", marks=pytest.mark.slow)])
def test_objective_iii_members_with_their_own_references_that_switch_together_keep_their_solo_rows(tmp_path, backend):
    """Points that differ in the reference (its initial element, its amplitude): each member follows
    its own reference node in every segment's union, and its disagreement over the links ever up is
    measured against it (lcons.switching.SwitchedUnion._union): solo rows bit for bit."""
    grid = "  reference.euler_deg: [[0, 0, 0], [10, -20, 5]]\n  reference.omega_deg_s.amplitude: [[10, 10, 10], [20, 5, 10]]\n"
    plan = load_plan(sweep(tmp_path, 3, f"{FIXED}, integrator.backend: {backend}", grid, monte_carlo=False))
    rows = rows_against_solo(plan, 4, exact=True)
    assert len({r["final_disagreement"] for r in rows}) == 4


@pytest.mark.parametrize("backend", ["numpy", pytest.param("compiled", marks=pytest.mark.slow)])
def test_objective_ii_members_that_switch_together_are_within_ulps(tmp_path, backend):
    """Objective II: the Laplacian solve of the union (block-diagonal) rounds apart from the member's."""
    plan = load_plan(sweep(tmp_path, 2, f"{FIXED}, integrator.backend: {backend}", "  controller.KD: [1.0, 2.5]\n"))
    rows_against_solo(plan, 6, exact=False, rel=1e-12, absolute=1e-15)


def graph_grid(tmp_path, graphs: str):
    """Objective I on fixed steps, a grid of ``graphs`` (a YAML list of graph specs) x two Kp values."""
    path = tmp_path / "sweep.yaml"
    path.write_text(f"name: s\nbase: {ROOT / 'configs' / 'obj1.yaml'}\nset: {{{FIXED}}}\n"
                    f"grid:\n  graph: {graphs}\n  controller.Kp: [1.0, 2.0]\n")
    return load_plan(path)


def test_members_on_different_graphs_with_the_same_schedule_keep_their_solo_rows(tmp_path):
    """Explicit schedules over other links (a path and a star) whose segments and masks agree: the union
    takes each member's own edges in each segment."""
    graphs = ("[{schedule: [{at: 0, kind: path}, {at: 0.2, kind: edges, edges: [[1, 2], [3, 4]]}, {at: 0.6, kind: path}]},"
              " {schedule: [{at: 0, kind: star}, {at: 0.2, kind: edges, edges: [[1, 2], [1, 4]]}, {at: 0.6, kind: star}]}]")
    rows_against_solo(graph_grid(tmp_path, graphs), 4, exact=True)


@pytest.mark.parametrize("backend", ["numpy", "compiled"])
def test_adaptive_members_that_switch_together_are_within_the_tolerance_bound(tmp_path, backend):
    """Adaptive steps: the batch restarts at every switch as each member does and steps as its hardest
    member, so each member is integrated at least as finely as alone: within 1e-7 of its solo numbers
    at rtol 1e-9 (the errors of two valid integrations)."""
    plan = load_plan(sweep(tmp_path, 1, f"{ADAPTIVE}, integrator.backend: {backend}", "  controller.Kp: [1.0, 3.0]\n"))
    rows = rows_against_solo(plan, 6, exact=False, rel=1e-7, absolute=1e-9)
    assert len({r["rhs_evaluations"] for r in rows}) == 1


def test_schedules_that_switch_at_the_same_times_with_other_links_down_part(tmp_path):
    """The same switch times with another link down (2-3 or 1-2) are other schedules: other batch
    classes, each its own batch (SwitchedUnion refuses them together)."""
    cuts = ("[{schedule: [{at: 0, kind: path}, {at: 0.2, kind: edges, edges: [[1, 2], [3, 4]]}, {at: 0.6, kind: path}]},"
            " {schedule: [{at: 0, kind: path}, {at: 0.2, kind: edges, edges: [[2, 3], [3, 4]]}, {at: 0.6, kind: path}]}]")
    plan = graph_grid(tmp_path, cuts)
    assert batch_class(plan, 0) == batch_class(plan, 1) != batch_class(plan, 2) == batch_class(plan, 3)
    assert sorted(batches(plan, list(range(4)))) == [[0, 1], [2, 3]]
    rows = run_members(plan, list(range(4)))
    assert [r["batch"] for r in rows] == [2] * 4
    with pytest.raises(ValueError, match="share their schedule"):
        SwitchedUnion([plan.build_point(p).problem.switched for p in (0, 2)])


def test_objective_iii_members_whose_links_ever_up_hold_a_cycle_still_batch(tmp_path):
    """Each segment an out-tree from the reference, the links of the whole schedule a directed cycle
    (2 -> 3 in one segment, 3 -> 2 in the next): the disagreement over them needs no solve order, so
    the members batch (found by review: the union's law refused the cycle and the batch fell back)."""
    cycle = ("[{at: 0, kind: edges, directed: true, edges: [[r, 1], [1, 2], [2, 3], [3, 4]]},"
             " {at: 0.3, kind: edges, directed: true, edges: [[r, 1], [1, 3], [3, 2], [3, 4]]}]")
    plan = load_plan(sweep(tmp_path, 3, f"{FIXED}, integrator.backend: numpy", "  controller.Kp: [1.0, 3.0]\n",
                           monte_carlo=False, graph=cycle))
    rows_against_solo(plan, 2, exact=True)


def test_link_failures_share_a_batch_only_where_members_switch_together(tmp_path):
    """Monte Carlo members draw their own failure histories: at a positive rate each runs alone (a batch
    would stop at every member's switches); at rate 0 nothing fails, and they share one. Points
    without Monte Carlo members and with one failure seed fail alike on graphs of as many links: one
    batch, solo rows bit for bit; another seed, another batch class."""
    failures = "{rate_hz: %s, mean_outage_s: 0.2, seed: %s}"
    base = f"{FIXED}, graph: {{kind: path, failures: {failures % (0.0, 1)}}}"
    path = tmp_path / "sweep.yaml"
    text = (f"name: s\nbase: {ROOT / 'configs' / 'obj1.yaml'}\nset: {{{base}}}\n"
            "grid:\n  graph.failures.rate_hz: [0.0, 2.0]\n"
            "monte_carlo: {count: 3, seed: 0, initial: {max_angle_deg: 60}}\n")
    path.write_text(text)
    plan = load_plan(path)
    assert batch_class(plan, 0) is not None and batch_class(plan, 1) is None
    assert sorted(batches(plan, list(range(6)))) == [[0, 1, 2], [3], [4], [5]]
    rows_against_solo(plan, 3, exact=True)
    path.write_text(f"name: s\nbase: {ROOT / 'configs' / 'obj1.yaml'}\nset: {{{FIXED}}}\n"
                    f"grid:\n  graph: [{{kind: path, failures: {failures % (2.0, 1)}}}, "
                    f"{{kind: star, failures: {failures % (2.0, 1)}}}, {{kind: path, failures: {failures % (2.0, 5)}}}]\n"
                    "  controller.Kp: [1.0, 2.0]\n")
    plan = load_plan(path)
    assert plan.build_point(0).problem.schedule.n_segments > 3  # the links fail
    assert batch_class(plan, 0) == batch_class(plan, 1) == batch_class(plan, 3) != batch_class(plan, 4)
    assert sorted(batches(plan, list(range(6)))) == [[0, 1, 2, 3], [4, 5]]
    rows_against_solo(plan, 4, exact=True)


def test_a_switching_union_records_each_members_disagreement_over_its_links_ever_up(tmp_path):
    """A run that ends with the link 2-3 down: each member's disagreement is over the links of its whole
    schedule (the network's, which the links up would hide), as its solo run records it."""
    cut = "[{at: 0, kind: path}, {at: 0.2, kind: edges, edges: [[1, 2], [3, 4]]}]"
    plan = load_plan(sweep(tmp_path, 1, FIXED, "  controller.Kp: [1.0, 3.0]\n", graph=cut, spread_deg=3))
    rows = rows_against_solo(plan, 6, exact=True)
    # inside the paper's certified set, yet certified by no theorem: the graph switches
    assert all(r["certificate_value"] < r["tau_L"] and not r["certified"] for r in rows)


@pytest.mark.parametrize("config", ["switching-obj2.yaml", pytest.param("obj3.yaml", marks=pytest.mark.slow)])
def test_a_member_alone_or_beside_a_copy_as_a_switching_union_records_what_its_run_records(config):
    """A union of one switched law, and of two copies of it (the ensemble's records of a switching graph):
    every recorded Lyapunov value and disagreement equals ``simulate``'s, bit for bit, through the
    switches (objective III: with the reference, record by record)."""
    from lcons.ensemble import simulate_ensemble
    from lcons.scenario.build import load_scenario
    from lcons.simulate import simulate
    from lcons.switching import SwitchedUnion

    changes = ["integrator.dt=0.01", "integrator.t_final=5", "output.every=5", "integrator.backend=numpy"]
    if config == "obj3.yaml":
        changes.append("graph={schedule: " + SCHEDULES[3].replace("0.6", "3.0") + "}")
    problem = load_scenario(str(ROOT / "configs" / config), changes).problem
    assert problem.schedule is not None and problem.schedule.n_segments == 3
    alone = simulate(problem)
    for count in (1, 2):  # alone, and side by side with a copy of itself (the union's per-member arrays)
        switched = SwitchedUnion([problem.switched] * count)
        batch = simulate_ensemble(problem, np.stack([problem.g0] * count), np.stack([problem.v0] * count), "numpy",
                                  switched.base, switched=switched)
        assert batch.status == alone.status == "completed"
        np.testing.assert_array_equal(batch.time, alone["time"])
        for b in range(count):
            np.testing.assert_array_equal(batch.metrics["lyapunov"][:, b], alone["metrics/lyapunov"])
            np.testing.assert_array_equal(batch.metrics["disagreement"][:, b], alone["metrics/disagreement"])
