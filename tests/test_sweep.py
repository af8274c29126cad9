"""Sweeps: expansion, validation with file:line, rows that equal solo runs, resume after a kill,
failure rows, and the distributed path over TCP with a real scheduler and two worker processes."""

import contextlib
import dataclasses
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from lcons.cli import app
from lcons.sweep import load_plan
from lcons.sweep.members import batches, run_member, run_members
from lcons.sweep.plan import Plan
from lcons.trace import read_trace

ROOT = Path(__file__).resolve().parent.parent
runner = CliRunner()

SWEEP = f"""\
name: t
base: {ROOT / 'configs' / 'obj1.yaml'}
set: {{integrator.t_final: 0.5, output.every: 50}}
grid:
  controller.Kp: [1, 4]
  controller.KD: {{linspace: [1, 3, 3]}}
monte_carlo:
  count: 2
  seed: 0
  initial: {{distribution: haar, max_angle_deg: 90}}
"""


def write(tmp_path, text, name="sweep.yaml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args])


def one_line_error(result, prefix):
    assert result.exit_code == 2, (result.exit_code, result.stdout, result.stderr)
    assert result.stderr.count("\n") == 1 and result.stderr.startswith(prefix), result.stderr
    return result.stderr.strip()


# -- expansion ----------------------------------------------------------------------------------


def test_expansion_counts_order_and_axis_forms(tmp_path):
    plan = load_plan(write(tmp_path, SWEEP))
    assert len(plan) == 2 * 3 * 2 and plan.axes == ["controller.Kp", "controller.KD"]
    members = list(plan.members())
    # the last grid axis varies fastest, then the Monte Carlo replicate
    assert [(m.values["controller.Kp"], m.values["controller.KD"], m.replicate) for m in members[:4]] == \
        [(1, 1.0, 0), (1, 1.0, 1), (1, 2.0, 0), (1, 2.0, 1)]
    # replicate r has the same seed at every grid point (common random numbers)
    assert {m.seed for m in members if m.replicate == 0} == {members[0].seed} and members[0].seed != members[1].seed
    text = SWEEP.replace("controller.KD: {linspace: [1, 3, 3]}",
                         "controller.KD: {logspace: [0.1, 10, 3]}\n  integrator.dt: {range: [0.001, 0.0035, 0.001]}")
    plan = load_plan(write(tmp_path, text, "b.yaml"))
    np.testing.assert_allclose([p["controller.KD"] for p in plan.points[:3]], [0.1, 0.1, 0.1])
    np.testing.assert_allclose(sorted({p["controller.KD"] for p in plan.points}), [0.1, 1.0, 10.0])
    np.testing.assert_allclose(sorted({p["integrator.dt"] for p in plan.points}), [0.001, 0.002, 0.003])
    zipped = SWEEP.replace("grid:\n  controller.Kp: [1, 4]\n  controller.KD: {linspace: [1, 3, 3]}\n",
                           "zip:\n  controller.Kp: [1, 2, 3]\n  controller.KD: [4, 5, 6]\n")
    plan = load_plan(write(tmp_path, zipped, "z.yaml"))
    assert [(p["controller.Kp"], p["controller.KD"]) for p in plan.points] == [(1, 4), (2, 5), (3, 6)]


@pytest.mark.parametrize("edit, line, key, fragment", [
    (("controller.KD: [4, 5, 6]", "controller.KD: [4, 5]"), 6, "zip.controller.KD",
     "controller.KD has 2 values, controller.Kp has 3"),
    (("controller.Kp: [1, 2, 3]", "controler.Kp: [1, 2, 3]"), 5, "zip.controler.Kp", "no such key in the scenario schema"),
    (("controller.Kp: [1, 2, 3]", "controller.Kp: [1, -2, 3]"), 5, "zip.controller.Kp",
     "member 2 (controller.Kp = -2, controller.KD = 5): input should be greater than 0"),
    (("count: 2", "count: 0"), 8, "monte_carlo.count", "greater than or equal to 1"),
    (("seed: 0", "seed: 0\n  colour: red"), 10, "monte_carlo.colour", "unknown key"),
])
def test_bad_sweeps_are_one_line_with_the_sweep_files_line(tmp_path, edit, line, key, fragment):
    zipped = SWEEP.replace("grid:\n  controller.Kp: [1, 4]\n  controller.KD: {linspace: [1, 3, 3]}\n",
                           "zip:\n  controller.Kp: [1, 2, 3]\n  controller.KD: [4, 5, 6]\n")
    old, new = edit
    assert old in zipped
    path = write(tmp_path, zipped.replace(old, new))
    for command in (["validate", path], ["sweep", path, "-o", tmp_path / "out"]):
        err = one_line_error(invoke(*command), f"{path}:{line}: {key}: ")
        assert fragment in err, err
    assert not (tmp_path / "out").exists()


def test_validate_and_dry_run_show_members_and_axes(tmp_path):
    path = write(tmp_path, SWEEP)
    result = invoke("validate", path)
    assert result.exit_code == 0, result.stderr
    assert "12 members (6 grid points x 2 Monte Carlo)" in result.stdout
    assert "grid controller.KD  3 values: [1, 2, 3]" in result.stdout
    dry = invoke("sweep", path, "--dry-run")
    lines = dry.stdout.splitlines()
    assert lines[0].split("\t") == ["member", "uid", "controller.Kp", "controller.KD", "seed"] and len(lines) == 13
    assert len({line.split("\t")[1] for line in lines[1:]}) == 12  # every member is its own scenario


def test_grid_points_made_from_their_index_are_the_expanded_product_in_order(tmp_path):
    import itertools

    from lcons.sweep.plan import GridPoints

    axes = [("a", [1, 2, 3]), ("b", ["x", "y"]), ("c", [0.5, 0.25, 0.125, 1.0])]
    for zip_keys, rows in [([], [()]), (["z", "w"], [(10, "p"), (20, "q")])]:
        eager = [{**dict(zip("abc", combo)), **dict(zip(zip_keys, row))}
                 for combo in itertools.product(*(v for _, v in axes)) for row in rows]
        points = GridPoints(axes, zip_keys, rows)
        assert len(points) == len(eager) and list(points) == eager and points[-1] == eager[-1]
        assert points[3:7] == eager[3:7] and [list(p) for p in points[:2]] == [list(p) for p in eager[:2]]  # key order
        with pytest.raises(IndexError):
            points[len(eager)]
    plan = load_plan(write(tmp_path, SWEEP))  # the members and uids of a plan are those it had before
    assert [m.values for m in plan.members()] == [
        {"controller.Kp": kp, "controller.KD": kd} for kp in (1, 4) for kd in (1.0, 2.0, 3.0) for _ in range(2)]


def test_dry_run_past_a_screenful_lists_a_sample_and_all_lists_every_member(tmp_path):
    path = write(tmp_path, SWEEP.replace("count: 2", "count: 10"))  # 60 members
    sample = invoke("sweep", path, "--dry-run").stdout.splitlines()
    assert sample[0] == "# 60 members; the first 20 and the last 5 are listed (--all lists every member)"
    every = invoke("sweep", path, "--dry-run", "--all").stdout.splitlines()
    assert len(every) == 61 and every[0].startswith("member\t")
    assert sample[1:] == every[:21] + every[-5:]  # the same rows, uids included
    assert [int(line.split("\t")[0]) for line in sample[2:]] == [*range(20), *range(55, 60)]
    wrong = invoke("sweep", path, "--all")
    assert wrong.exit_code == 2 and wrong.stderr.strip() == "--all lists members: it goes with --dry-run"


# -- running --------------------------------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.dask
def test_a_sweep_row_equals_lcons_run_of_its_resolved_scenario(tmp_path, dask_scheduler):
    path = write(tmp_path, SWEEP.replace("count: 2", "count: 1").replace("name: t", "name: t\nkeep_traces: true"))
    out = tmp_path / "out"
    result = invoke("sweep", path, "-o", out, "--scheduler", dask_scheduler)
    assert result.exit_code == 0, result.stderr
    assert "6 of 6 members have rows (0 before this run): 6 completed" in result.stdout
    table = pd.read_parquet(out / "results").sort_values("member").reset_index(drop=True)
    assert table["member"].tolist() == list(range(6)) and table["uid"].is_unique
    assert {"controller.Kp", "controller.KD", "seed", "status", "converged", "final_disagreement_deg", "settle_time_s",
            "initial_spread_deg", "lyapunov_initial", "lyapunov_final", "certified", "certificate_value", "tau_L",
            "max_constraint", "rhs_evaluations", "wall_time_s"} <= set(table.columns)
    row = table.iloc[4]
    kept = out / "traces" / "member-0000004" / "trace.h5"
    config = read_trace(kept).attrs["config"]
    solo = write(tmp_path, config, "member4.yaml")
    assert invoke("run", solo, "-o", tmp_path / "solo").exit_code == 0
    trace = read_trace(tmp_path / "solo" / "trace.h5")
    assert trace.attrs["backend"] == row["backend"]
    d = trace["metrics/disagreement"]
    assert np.rad2deg(d[-1]) == row["final_disagreement_deg"] and np.rad2deg(d[0]) == row["initial_spread_deg"]
    assert trace["metrics/lyapunov"][-1] == row["lyapunov_final"] and np.max(trace["metrics/constraint"]) == row["max_constraint"]
    assert invoke("check", tmp_path / "solo" / "trace.h5", kept, "--rtol", "0", "--atol", "0").exit_code == 0


def test_failed_and_diverged_members_are_rows(tmp_path, monkeypatch):
    text = SWEEP.replace("controller.KD: {linspace: [1, 3, 3]}", "controller.KD: [2, 10000]").replace("count: 2", "count: 1")
    text = text.replace("{integrator.t_final: 0.5, output.every: 50}",
                        "{integrator.t_final: 5, output.every: 1, integrator.dt: 0.05}")
    # a criterion every record meets until the blow-up: a diverged member must still not count as settled
    plan = load_plan(write(tmp_path, text + "converged: {disagreement_deg: 179}\n"))
    rows = run_members(plan, [0, 1])  # KD = 2 and KD = 10^4: RK4 at 50 ms is unstable there
    assert rows[0]["status"] == "completed" and rows[1]["status"] == "diverged" and not rows[1]["converged"]
    assert np.isnan(rows[1]["settle_time_s"])  # a diverged member never settled, whatever its last records
    assert rows[1]["rhs_evaluations"] < rows[0]["rhs_evaluations"] == 4 * 100  # counted to where it stopped
    import lcons.sweep.members as members

    def boom(problem, **kw):
        raise RuntimeError("the disk caught fire")

    monkeypatch.setattr(members, "simulate", boom)
    row = run_members(plan, [1])[0]
    assert row["status"] == "failed" and row["message"].startswith("RuntimeError: the disk caught fire (")
    assert row["uid"] and row["member"] == 1


@pytest.mark.slow
@pytest.mark.dask
def test_a_non_empty_directory_needs_resume_or_overwrite_and_a_changed_sweep_is_refused(tmp_path, dask_scheduler):
    path = write(tmp_path, SWEEP.replace("count: 2", "count: 1"))
    out = tmp_path / "out"
    assert invoke("sweep", path, "-o", out, "--scheduler", dask_scheduler).exit_code == 0
    one_line_error(invoke("sweep", path, "-o", out), f"{out}: not empty (a sweep was run here); pass --resume")
    resumed = invoke("sweep", path, "-o", out, "--resume")
    assert resumed.exit_code == 0 and "6 of 6 members have rows (6 before this run)" in resumed.stdout
    changed = write(tmp_path, SWEEP.replace("count: 2", "count: 1").replace("[1, 4]", "[1, 5]"), "changed.yaml")
    err = one_line_error(invoke("sweep", changed, "-o", out, "--resume"),
                         f"{out}: the sweep changed since it was run: grid.controller.Kp: [1, 4] -> [1, 5]")
    assert "pass --overwrite" in err
    assert invoke("sweep", changed, "-o", out, "--overwrite", "--scheduler", dask_scheduler).exit_code == 0
    assert pd.read_parquet(out / "results")["controller.Kp"].max() == 5


def _no_cluster(*args):
    raise AssertionError("a cluster was started")


def test_a_short_sweep_runs_in_its_own_process_with_the_rows_of_its_members(tmp_path, monkeypatch):
    """Without --workers or --scheduler, a sweep estimated at HERE_SECONDS of work or less runs in
    the sweep's own process (no cluster to start and stop): every row once, each the row its
    members' own run gives, and the process's peak memory reported."""
    from lcons.sweep import engine

    monkeypatch.delenv("DASK_SCHEDULER_ADDRESS", raising=False)
    monkeypatch.setattr(engine, "connect", _no_cluster)
    monkeypatch.setattr(engine, "HERE_SECONDS", 1e9)  # however slow the machine: the estimate is tested apart
    path, out = write(tmp_path, SWEEP.replace("count: 2", "count: 10")), tmp_path / "out"
    result = invoke("sweep", path, "-o", out)
    assert result.exit_code == 0, result.stderr
    assert "60 members, starting in this process" in result.stderr and "peak memory of this process" in result.stdout
    table = pd.read_parquet(out / "results").sort_values("member")
    assert table["member"].tolist() == list(range(60)) and set(table["status"]) == {"completed"}
    # a first batch of FIRST_BATCH_MEMBERS (its cost unknown), then the rest in one (fixed steps: the rows
    # of any batch are the members' solo rows)
    assert sorted(len(pd.read_parquet(p)) for p in (out / "results").glob("part-*.parquet")) == [28, 32]
    expected = run_members(load_plan(path), list(range(60)))
    for column in ("uid", "final_disagreement_deg", "lyapunov_final", "settle_time_s", "certified"):
        pd.testing.assert_series_equal(table[column].reset_index(drop=True),
                                       pd.Series([row[column] for row in expected], name=column), check_dtype=False,
                                       check_exact=True)


@pytest.mark.slow
@pytest.mark.dask
def test_a_sweep_estimated_longer_moves_to_a_cluster_after_its_first_task(tmp_path, monkeypatch, dask_scheduler):
    """Once what is left is estimated above HERE_SECONDS (0 here), the rest runs on a cluster
    (``connect(None, None)``: the local cluster of one worker per core, the session's here) and the
    user is told; the first task's rows, written in this process, are not run again."""
    from distributed import Client

    from lcons.sweep import engine

    monkeypatch.delenv("DASK_SCHEDULER_ADDRESS", raising=False)
    monkeypatch.setattr(engine, "HERE_SECONDS", 0.0)
    monkeypatch.setattr(engine, "start_worker_server", lambda kinds=None: 0.0)  # ready: no task runs here while it starts
    asked = []

    def session_cluster(workers, scheduler):
        asked.append((workers, scheduler))
        return Client(dask_scheduler, timeout="30s"), None

    monkeypatch.setattr(engine, "connect", session_cluster)
    path, out = write(tmp_path, SWEEP.replace("count: 2", "count: 10")), tmp_path / "out"
    result = invoke("sweep", path, "-o", out)
    assert result.exit_code == 0, result.stderr
    assert asked == [(None, None)]
    assert "starting in this process" in result.stderr and "the other 28 members on 2 workers" in result.stderr
    table = pd.read_parquet(out / "results")
    assert sorted(table["member"]) == list(range(60)) and set(table["status"]) == {"completed"}
    first = pd.read_parquet(sorted((out / "results").glob("part-*.parquet"))[0])
    assert first["member"].tolist() == list(range(32))  # the first batch, in this process


@pytest.mark.slow
@pytest.mark.dask
def test_after_the_hand_off_members_alone_start_in_tasks_of_a_few(tmp_path, monkeypatch, dask_scheduler):
    """The first member ran in this process; a row's time is its integration only, so the cluster's
    tasks do not size themselves from it (a member that ended at once would put every other member
    in one task on one worker): they start from FIRST_TASK_MEMBERS, as with no estimate."""
    from distributed import Client

    from lcons.sweep import engine

    monkeypatch.delenv("DASK_SCHEDULER_ADDRESS", raising=False)
    monkeypatch.setattr(engine, "HERE_SECONDS", 0.0)
    monkeypatch.setattr(engine, "start_worker_server", lambda kinds=None: 0.0)
    monkeypatch.setattr(engine, "connect", lambda workers, scheduler: (Client(dask_scheduler, timeout="30s"), None))
    text = SWEEP.replace("count: 2", "count: 1") + "keep_traces: true\n"  # 6 members, each alone
    path, out = write(tmp_path, text), tmp_path / "out"
    result = invoke("sweep", path, "-o", out)
    assert result.exit_code == 0, result.stderr
    parts = sorted((out / "results").glob("part-*.parquet"))
    sizes = [len(pd.read_parquet(p)) for p in parts]
    assert pd.read_parquet(parts[0])["member"].tolist() == [0] and max(sizes[1:]) <= engine.FIRST_TASK_MEMBERS, sizes
    assert sum(sizes) == 6


@pytest.mark.slow
@pytest.mark.dask
def test_a_local_cluster_asked_for_at_once_starts_its_server_told_the_sweeps_kind(tmp_path, monkeypatch,
                                                                                 dask_scheduler):
    """``--workers N`` starts a local cluster at once (no task here): its workers' fork server is told
    the first point's kind of run as when the sweep moves to a cluster after its first tasks."""
    from distributed import Client

    from lcons.sweep import engine

    monkeypatch.delenv("DASK_SCHEDULER_ADDRESS", raising=False)
    told = []
    monkeypatch.setattr(engine, "start_worker_server", lambda kinds=None: told.append(kinds) or 0.0)
    monkeypatch.setattr(engine, "connect", lambda workers, scheduler: (Client(dask_scheduler, timeout="30s"), None))
    path, out = write(tmp_path, SWEEP), tmp_path / "out"
    result = invoke("sweep", path, "-o", out, "--workers", "1")
    assert result.exit_code == 0, result.stderr
    assert told == [[(3, 1, "rk4", False, False)]]
    assert sorted(pd.read_parquet(out / "results")["member"]) == list(range(12))


def test_a_kind_not_yet_run_here_is_measured_on_one_member_while_the_server_starts(tmp_path, monkeypatch):
    """While the workers' server starts, this process runs what fits in the time left by what a
    member of the next task's kind cost here; the first member of a kind not run here yet runs alone,
    to be measured (a static point batched, then members with their own link failures)."""
    from lcons.sweep import engine

    monkeypatch.delenv("DASK_SCHEDULER_ADDRESS", raising=False)
    monkeypatch.setattr(engine, "HERE_SECONDS", 0.0)
    monkeypatch.setattr(engine, "start_worker_server", lambda kinds=None: 60.0)
    monkeypatch.setattr(engine, "connect", _no_cluster)
    text = (f"name: failures\nbase: {ROOT / 'configs' / 'obj1.yaml'}\n"
            "set: {graph.failures: {rate_hz: 0.0, mean_outage_s: 0.5, seed: 0}, integrator.method: rkmk-dop853,"
            " integrator.dt: null, integrator.rtol: 1.0e-6, integrator.t_final: 2.0, output.every: null, output.dt: 0.5}\n"
            "grid:\n  graph.failures.rate_hz: [0.0, 2.0]\n"
            "monte_carlo: {count: 6, seed: 0, initial: {distribution: haar, max_angle_deg: 60, max_omega_deg_s: 0}}\n")
    path, out = write(tmp_path, text), tmp_path / "out"
    result = invoke("sweep", path, "-o", out)
    assert result.exit_code == 0, result.stderr
    parts = [pd.read_parquet(p)["member"].tolist() for p in sorted((out / "results").glob("part-*.parquet"),
                                                                     key=lambda p: p.stat().st_mtime_ns)]
    assert parts[0] == list(range(6)) and parts[1] == [6], parts  # the static point's batch, then one alone
    assert sorted(sum(parts, [])) == list(range(12))


@pytest.mark.parametrize("backend, kinds", [("auto", [(3, 1, "rk4", False, False)]), ("numpy", [])],
                         ids=["compiled", "numpy"])
def test_while_the_workers_server_starts_this_process_runs_the_tasks_that_fit(tmp_path, monkeypatch, backend, kinds):
    """Once the rest is estimated longer than HERE_SECONDS, the workers' fork server starts and this
    process goes on while it does, with the tasks whose cost (measured here, by kind) fits in the time
    left: a server 60 s from ready leaves these cheap members all here (no cluster), every row once;
    one that is ready hands the rest over after the first task (the tests above). The server is told
    the first point's kind of run on the compiled kernels (SO(3), objective I, RK4, fixed steps, a
    static graph), or none on numpy (it then loads no kernels)."""
    from lcons.sweep import engine

    monkeypatch.delenv("DASK_SCHEDULER_ADDRESS", raising=False)
    monkeypatch.setattr(engine, "HERE_SECONDS", 0.0)
    started = []
    monkeypatch.setattr(engine, "start_worker_server", lambda kinds=None: started.append(kinds) or 60.0)
    monkeypatch.setattr(engine, "connect", _no_cluster)
    text = SWEEP.replace("count: 2", "count: 10").replace("output.every: 50", f"output.every: 50, integrator.backend: {backend}")
    path, out = write(tmp_path, text), tmp_path / "out"
    result = invoke("sweep", path, "-o", out)
    assert result.exit_code == 0, result.stderr
    assert started == [kinds]  # once, after the first task, told the sweep's kind of run
    table = pd.read_parquet(out / "results")
    assert sorted(table["member"]) == list(range(60)) and set(table["status"]) == {"completed"}


def test_a_task_taken_while_the_server_starts_holds_at_most_its_limit(tmp_path):
    """``_Tasks.take(limit=)``: the members that fit in the time left, in order, however many the
    measured cost would otherwise pack."""
    from collections import deque

    from lcons.sweep.engine import SweepCounts, _Tasks

    plan = load_plan(write(tmp_path, alone(1.0)))
    directory = dataclasses.make_dataclass("Directory", ["traces"])(tmp_path / "traces")
    tasks = _Tasks(plan, directory, deque(range(len(plan))), SweepCounts(total=len(plan)), None)
    tasks.per_member[False] = 1e-4  # a task of TASK_SECONDS would hold every member
    assert tasks.floor() == 1
    assert tasks.take(1, first_alone=1, limit=2) == ([0, 1], False)
    assert tasks.take(1, first_alone=1) == ([2, 3, 4, 5], False)  # then the rest (fewer than MIN_TAIL_MEMBERS)


def test_a_task_holds_members_of_one_kind(tmp_path):
    """A task sized by what a batched member costs stops where members start to run alone (the
    link-failure study: its static point batches, the others draw their own failures), and the next
    task is the others'."""
    from collections import deque

    from lcons.sweep.engine import SweepCounts, _Tasks

    plan = load_plan(ROOT / "configs/sweeps/link-failures-obj1.yaml")
    directory = dataclasses.make_dataclass("Directory", ["traces"])(tmp_path / "traces")
    tasks = _Tasks(plan, directory, deque(range(len(plan))), SweepCounts(total=len(plan)), None)
    tasks.per_member[True] = 1e-4  # a task of TASK_SECONDS would hold every member
    assert tasks.take(1, limit=10**6, one_kind=True) == (list(range(plan.count)), True)
    tasks.per_member[False] = 1e-4
    ids, together = tasks.take(1, first_alone=1, limit=3, one_kind=True)
    assert (ids, together) == ([plan.count, plan.count + 1, plan.count + 2], False)


@pytest.mark.slow
@pytest.mark.dask
def test_local_workers_are_forked_from_a_server_that_loaded_lcons(dask_scheduler):
    """``connect``'s local workers (the session's cluster is one) are forked from the fork server of
    ``start_worker_server``, not spawned by this process: lcons and its kernels are loaded before their
    first task; they have Dask's worker environment (one BLAS thread) without MALLOC_TRIM_THRESHOLD_
    (docs/decisions.md), and ignore SIGINT (the sweep's process stops them)."""
    from distributed import Client

    def where():
        parent = os.getppid()
        with open(f"/proc/{parent}/cmdline", "rb") as f:
            command = f.read().decode(errors="replace")
        return (parent, "multiprocessing.forkserver" in command, "lcons.kernels.loops" in sys.modules,
                os.environ.get("OPENBLAS_NUM_THREADS"), "MALLOC_TRIM_THRESHOLD_" in os.environ,
                signal.getsignal(signal.SIGINT) == signal.SIG_IGN)

    with Client(dask_scheduler, timeout="30s") as client:
        seen = client.run(where)
    assert len(seen) == 2
    for parent, forked, loaded, blas, trim, quiet in seen.values():
        assert parent != os.getpid() and forked and loaded
        assert blas == "1" and not trim and quiet


@pytest.mark.slow
@pytest.mark.dask
@pytest.mark.subprocess
def test_the_workers_server_loads_the_kernels_of_its_sweeps_kind_only(tmp_path):
    """Told its sweep's first point's kind of run (``start_worker_server(kinds)``), the fork server loads
    those kernels only: workers forked from it hold SO(3)'s adaptive loop and not SE(3)'s for an SO(3)
    sweep, and a fixed-step kind loads the fixed-step loop without DOP853's tableau (no scipy.integrate);
    ``load_for_sweep`` loads the kinds it is given, and by default every cached group's adaptive loop
    (SE(3)'s are cached: the suite warms the kernels before it starts)."""
    from lcons import kernels
    from lcons.kernels.warm import load_for_sweep

    if not kernels.cache_is_warm(True, 6):  # the suite warms the kernels first; run alone, compile SE(3)'s here
        load_for_sweep([(6, 1, "dop853", True, False)])
    assert kernels.cache_is_warm(True, 6)
    script = tmp_path / "server.py"
    script.write_text(
        "import sys\n"
        "from lcons.sweep import engine\n"
        "from lcons.kernels.warm import load_for_sweep\n"
        "def loaded():\n"
        "    from numba.core import types\n"
        "    from lcons import kernels\n"
        "    from lcons.kernels import loops\n"
        "    # an SE(3) law's marker, a 6-dimensional array (SO(3)'s, 3-dimensional, is SE(3)'s states' shape)\n"
        "    return [sorted('SE3' if kernels._mentions(sig, types.Array(types.float64, 6, 'C')) else 'SO3'\n"
        "                   for sig in loop.overloads) for loop in (loops.adaptive_run, loops.advance)]\n"
        "if __name__ == '__main__':\n"
        "    engine.start_worker_server([(3, 1, 'dop853', True, False)])\n"
        "    client, cluster = engine.connect(1, None)\n"
        "    print(client.submit(loaded, pure=False).result(), loaded())\n"
        "    client.close()\n"
        "    cluster.close()\n"
        "    load_for_sweep([(3, 2, 'rk4', False, False)])\n"
        "    print(loaded(), 'scipy.integrate' in sys.modules)\n"
        "    load_for_sweep([(6, 1, 'dop853', True, False)])\n"
        "    print(loaded())\n"
        "    load_for_sweep()\n"
        "    print(loaded())\n")
    env = {k: v for k, v in os.environ.items() if k != "DASK_SCHEDULER_ADDRESS"}
    done = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=120, env=env)
    assert done.returncode == 0, done.stderr
    assert done.stdout.splitlines() == ["[['SO3'], []] [[], []]", "[[], ['SO3']] False", "[['SE3'], ['SO3']]",
                                        "[['SE3', 'SO3'], ['SO3']]"], done.stdout + done.stderr


@pytest.mark.slow
@pytest.mark.subprocess
def test_a_fork_server_started_again_after_it_died_is_waited_for_as_a_new_one(tmp_path):
    """``start_worker_server`` says how long until the server is ready: nothing once it has run its
    start, and the whole start again when it died and is started anew (a dead server taken as ready
    had the sweep wait in ``connect`` instead of running tasks meanwhile)."""
    script = tmp_path / "server.py"
    script.write_text(
        "import os, signal, time\n"
        "from lcons.sweep import engine\n"
        "if __name__ == '__main__':\n"
        "    first = engine.start_worker_server()\n"
        "    pid = engine._server_pid()\n"
        "    engine._server_started -= 100  # long since started: ready\n"
        "    ready = engine.start_worker_server()\n"
        "    os.kill(pid, signal.SIGKILL)\n"
        "    time.sleep(0.3)\n"
        "    again = engine.start_worker_server()\n"
        "    print(first, ready, again, pid != engine._server_pid())\n")
    done = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=120)
    first, ready, again, other = done.stdout.split()
    assert float(first) > 3 and float(ready) == 0.0 and float(again) > 3 and other == "True", done.stderr


@pytest.mark.slow
@pytest.mark.dask
@pytest.mark.subprocess
def test_a_ctrl_c_while_the_workers_server_imports_prints_nothing_and_the_server_still_forks(tmp_path):
    """A terminal's Ctrl-C reaches the whole process group, the fork server too, which is importing lcons
    for its first seconds: it says nothing (no KeyboardInterrupt traceback of its own) and still forks
    workers afterwards."""
    script = tmp_path / "server.py"
    script.write_text(
        "import os, signal, time\n"
        "from lcons.sweep import engine\n"
        "if __name__ == '__main__':\n"
        "    signal.signal(signal.SIGINT, lambda *_: print('main: SIGINT', flush=True))\n"
        "    engine.start_worker_server()\n"
        "    time.sleep(0.1)  # within the server's start-up and first imports (~0.35 s)\n"
        "    os.killpg(0, signal.SIGINT)  # the group, as a terminal sends it\n"
        "    time.sleep(0.2)\n"
        "    client, cluster = engine.connect(1, None)\n"
        "    print('worker:', client.submit(os.getpid).result() != os.getpid(), flush=True)\n"
        "    client.close()\n"
        "    cluster.close()\n")
    env = {k: v for k, v in os.environ.items() if k != "DASK_SCHEDULER_ADDRESS"}
    proc = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=120, env=env,
                          start_new_session=True)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.splitlines() == ["main: SIGINT", "worker: True"], proc.stdout
    assert "Traceback" not in proc.stderr and "KeyboardInterrupt" not in proc.stderr, proc.stderr


def test_given_workers_a_sweep_starts_its_cluster_at_once(tmp_path, monkeypatch):
    from lcons.sweep import engine

    monkeypatch.setattr(engine, "connect", _no_cluster)
    result = invoke("sweep", write(tmp_path, SWEEP), "-o", tmp_path / "out", "--workers", "1")
    assert isinstance(result.exception, AssertionError) and "a cluster was started" in str(result.exception)
    assert not list((tmp_path / "out" / "results").glob("part-*.parquet"))


def _start_sweep(path, out, *extra, default=False):
    """``lcons sweep`` in a session of its own: on a local cluster of one worker, or (``default``) as it
    starts without --workers, in its own process first."""
    env = {k: v for k, v in os.environ.items() if k != "DASK_SCHEDULER_ADDRESS"}  # a local cluster, if any
    flags = [] if default else ["--workers", "1"]
    return subprocess.Popen([sys.executable, "-m", "lcons", "sweep", str(path), "-o", str(out), *flags, *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True, env=env)


@contextlib.contextmanager
def _sweep_process(path, out, default=False):
    """:func:`_start_sweep`, its session killed on the way out if it is still running (a failing
    test leaves nothing behind)."""
    proc = _start_sweep(path, out, default=default)
    try:
        yield proc
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)


def _stop(proc, sig=signal.SIGTERM):
    """Send ``sig`` to the sweep process alone (it must stop its workers itself); its output."""
    proc.send_signal(sig)
    return proc.communicate(timeout=60)


def _wait_for_the_session_to_end(proc):
    """The sweep's worker and nanny processes are gone with it (its session is empty)."""
    deadline = time.monotonic() + 10
    while True:
        try:
            os.killpg(proc.pid, 0)
        except ProcessLookupError:
            return
        assert time.monotonic() < deadline, "processes of the sweep's session outlived it"
        time.sleep(0.1)


def _wait_for_a_part(proc, out):
    deadline = time.monotonic() + 120
    while not list((out / "results").glob("part-*.parquet")) if (out / "results").exists() else True:
        assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
        time.sleep(0.05)


#: enough work that a sweep is still running when its first rows are written (batches are fast)
LONG = SWEEP.replace("count: 2", "count: 20").replace("integrator.t_final: 0.5", "integrator.t_final: 2.0")


def alone(t_final: float) -> str:
    """Six members of ``t_final`` seconds, each run alone (its trace kept: the member's own run)."""
    return SWEEP.replace("count: 2", "count: 1").replace("integrator.t_final: 0.5", f"integrator.t_final: {t_final}") \
        + "keep_traces: true\n"


@pytest.mark.parametrize("fault", ["SIGTERM", "full disk"])
def test_a_part_is_written_whole_or_not_at_all(tmp_path, monkeypatch, fault):
    """A stop signal that lands while a part is written waits for its rename (the rows are kept whole);
    a write that fails (a full disk) leaves no hidden part behind. Found by CI on a loaded machine: a
    SIGTERM between the write and the rename left ``.part-*.parquet`` in results/."""
    import errno

    import pyarrow.parquet as pq

    from lcons.interrupts import Terminated, stop_handlers
    from lcons.sweep.results import SweepDirectory

    plan = load_plan(write(tmp_path, SWEEP))
    rows = run_members(plan, [0, 1])
    write_table = pq.write_table

    def interrupted(table, where):
        write_table(table, where)
        if fault == "SIGTERM":
            os.kill(os.getpid(), signal.SIGTERM)  # the real signal, between the write and the rename
        else:
            raise OSError(errno.ENOSPC, "No space left on device")

    out = SweepDirectory(tmp_path / "out", plan)
    monkeypatch.setattr(pq, "write_table", interrupted)
    try:
        with stop_handlers(), pytest.raises(Terminated if fault == "SIGTERM" else OSError):
            out.write_part(rows)
    finally:
        out.close()
    results = tmp_path / "out" / "results"
    assert not list(results.glob(".*"))
    parts = list(results.glob("part-*.parquet"))
    if fault == "SIGTERM":
        assert len(parts) == 1 and pd.read_parquet(parts[0])["member"].tolist() == [0, 1]
    else:
        assert parts == []


def test_a_stop_while_a_part_is_written_waits_for_its_rows_to_be_counted(tmp_path, monkeypatch):
    """The interrupted sweep's summary counts the rows of a part written under a stop signal (found by
    review: the signal held for the rename was raised before the task's rows were counted)."""
    from collections import deque

    import pyarrow.parquet as pq

    from lcons.interrupts import Terminated, stop_handlers
    from lcons.sweep.engine import SweepCounts, _Tasks
    from lcons.sweep.results import SweepDirectory

    plan = load_plan(write(tmp_path, SWEEP))
    rows = run_members(plan, [0, 1])
    write_table = pq.write_table

    def interrupted(table, where):
        write_table(table, where)
        os.kill(os.getpid(), signal.SIGTERM)

    out = SweepDirectory(tmp_path / "out", plan)
    counts = SweepCounts(total=len(plan))
    tasks = _Tasks(plan, out, deque(), counts, None)
    monkeypatch.setattr(pq, "write_table", interrupted)
    try:
        with stop_handlers(), pytest.raises(Terminated):
            tasks.finished(rows, False)
    finally:
        out.close()
    assert len(counts.parts) == 1 and counts.completed + counts.diverged == 2


@pytest.mark.slow
@pytest.mark.dask
@pytest.mark.subprocess
def test_sigterm_stops_a_sweep_with_143_keeping_its_rows_and_leaving_no_process(tmp_path):
    path, out = write(tmp_path, LONG), tmp_path / "out"
    with _sweep_process(path, out) as proc:
        _wait_for_a_part(proc, out)
        stdout, stderr = _stop(proc, signal.SIGTERM)
    assert proc.returncode == 128 + signal.SIGTERM, (stdout, stderr)
    assert "interrupted" in (stdout + stderr) and "Traceback" not in stderr
    rows = pd.read_parquet(out / "results")
    assert 0 < len(rows) < 120 and rows["member"].is_unique
    assert not list((out / "results").glob(".*")) and not (out / ".sweep.lock").exists()
    _wait_for_the_session_to_end(proc)


@pytest.mark.slow
@pytest.mark.subprocess
def test_sigterm_stops_a_sweep_running_in_its_own_process_with_143_and_no_debris(tmp_path):
    """The same stop while the first task runs in the sweep's own process (no --workers: it starts
    there): 143, the one line, no part half-written, no lock, no process left."""
    path, out = write(tmp_path, LONG.replace("integrator.t_final: 2.0", "integrator.t_final: 200.0")), tmp_path / "out"
    with _sweep_process(path, out, default=True) as proc:
        line = proc.stderr.readline()  # printed as the first task starts
        assert "starting in this process" in line, line
        time.sleep(1.0)  # into the first batch (32 members for 200 s: many seconds)
        stdout, stderr = _stop(proc, signal.SIGTERM)
    assert proc.returncode == 128 + signal.SIGTERM, (stdout, stderr)
    assert "interrupted" in (stdout + stderr) and "Traceback" not in stderr
    assert "0 of 120 members have rows" in stdout
    assert not list((out / "results").glob("*")) and not (out / ".sweep.lock").exists()
    with pytest.raises(ProcessLookupError):
        os.killpg(proc.pid, 0)


@pytest.mark.slow
@pytest.mark.subprocess
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_a_stop_inside_a_member_run_alone_in_the_sweeps_process_stops_the_sweep_without_its_row(tmp_path, sig):
    """A member alone (kept traces: each member's own run) keeps what its run reached when a stop
    signal lands, as lcons run does; in a sweep that is no row: the sweep stops there, with 128 + the
    signal, no cluster started after it, no row of an interrupted member (--resume reruns it), no
    trace left of it."""
    # 2000 s of 1 ms steps: ~5 s of compiled steps at least (400 s, ~1 s since session 21's kernels,
    # had ended before the signal now and then)
    path, out = write(tmp_path, alone(2000.0)), tmp_path / "out"
    with _sweep_process(path, out, default=True) as proc:
        line = proc.stderr.readline()
        assert "starting in this process" in line, line
        time.sleep(2.0)  # into the first member's run
        stdout, stderr = _stop(proc, sig)
    assert proc.returncode == 128 + sig, (stdout, stderr)
    assert "interrupted" in stderr and "Traceback" not in stderr and "workers" not in stderr.split("\n", 1)[1]
    assert "0 of 6 members have rows" in stdout
    assert not list(out.glob("results/*")) and not list(out.glob("traces/*/*")) and not (out / ".sweep.lock").exists()


@pytest.mark.slow
@pytest.mark.dask
@pytest.mark.subprocess
def test_a_stop_while_the_local_cluster_starts_mid_sweep_is_clean(tmp_path):
    """After the first member ran in the sweep's process, the local cluster starts (~3 s); a SIGTERM
    then is held until it has started and is closed: 143, the first row kept, no traceback from the
    cluster's half-started processes, none of them left."""
    # members of ~1.5 s each (600 s of 1 ms steps): six of 60 s (~0.15 s since session 21's kernels)
    # could all end in this process before the signal
    path, out = write(tmp_path, alone(600.0)), tmp_path / "out"
    with _sweep_process(path, out, default=True) as proc:
        _wait_for_a_part(proc, out)  # the first member's, in this process: the cluster starts now
        time.sleep(0.5)
        stdout, stderr = _stop(proc, signal.SIGTERM)
    assert proc.returncode == 128 + signal.SIGTERM, (stdout, stderr)
    assert "Traceback" not in stderr and "Exception ignored" not in stderr, stderr
    assert len(pd.read_parquet(out / "results")) >= 1 and not (out / ".sweep.lock").exists()
    _wait_for_the_session_to_end(proc)


#: a plan past FULL_VALIDATION_POINTS (checked by shape, uids without building points), of cheap members
LARGE = f"""\
name: large
base: {ROOT / 'configs' / 'obj1.yaml'}
set: {{integrator.t_final: 1.0, integrator.dt: 0.01, output.every: 10}}
grid:
  controller.Kp: {{logspace: [0.5, 8, 70]}}
  controller.KD: {{logspace: [0.5, 8, 70]}}
"""


@pytest.mark.slow
@pytest.mark.dask
@pytest.mark.subprocess
@pytest.mark.parametrize("text, total", [(LONG, 120), (LARGE, 4900)], ids=["monte-carlo", "large-grid"])
def test_a_killed_sweep_resumes_without_recomputing_and_ends_with_every_row_once(tmp_path, dask_scheduler, text, total):
    from lcons.sweep.plan import FULL_VALIDATION_POINTS

    assert (total > FULL_VALIDATION_POINTS) == (text is LARGE)
    path = write(tmp_path, text)
    out = tmp_path / "out"
    proc = _start_sweep(path, out)
    try:
        _wait_for_a_part(proc, out)
        os.killpg(proc.pid, signal.SIGKILL)  # the sweep and its workers, with no chance to tidy up
        proc.wait()
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    before = {p.name: p.read_bytes() for p in (out / "results").glob("part-*.parquet")}
    finished = len(pd.concat([pd.read_parquet(out / "results" / name) for name in before]))
    assert 0 < finished < total
    result = invoke("sweep", path, "-o", out, "--resume", "--scheduler", dask_scheduler)
    assert result.exit_code == 0, result.stderr
    assert f"{total} of {total} members have rows ({finished} before this run)" in result.stdout
    after = {p.name: p.read_bytes() for p in (out / "results").glob("part-*.parquet")}
    assert all(after[name] == data for name, data in before.items())  # finished parts untouched
    table = pd.read_parquet(out / "results")
    assert sorted(table["member"]) == list(range(total))  # every row exactly once
    assert (table["status"] == "completed").all()
    assert not list((out / "results").glob(".*")) and not (out / ".sweep.lock").exists()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow
@pytest.mark.dask
@pytest.mark.subprocess
def test_a_sweep_through_a_real_scheduler_and_two_workers(tmp_path, dask_scheduler):
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    dask = [sys.executable, "-m", "distributed.cli.dask_scheduler"]
    procs = [subprocess.Popen(dask + ["--host", "127.0.0.1", "--port", str(port), "--dashboard-address", ":0"],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        for _ in range(2):
            procs.append(subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", address, "--nthreads", "1",
                                           "--nworkers", "1", "--no-nanny", "--dashboard-address", ":0"],
                                          stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        from distributed import Client

        with Client(address, timeout="60s") as client:
            client.wait_for_workers(2, timeout=60)
        path = write(tmp_path, SWEEP)
        out = tmp_path / "out"
        result = invoke("sweep", path, "-o", out, "--scheduler", address)
        assert result.exit_code == 0, result.stderr
        assert "on 2 workers" in result.stderr
        table = pd.read_parquet(out / "results")
        assert sorted(table["member"]) == list(range(12)) and set(table["status"]) == {"completed"}
        local = tmp_path / "local"  # lcons's own local cluster (the session's: engine.connect started it)
        assert invoke("sweep", path, "-o", local, "--scheduler", dask_scheduler).exit_code == 0
        ours = table.sort_values("member").reset_index(drop=True)
        theirs = pd.read_parquet(local / "results").sort_values("member").reset_index(drop=True)
        for column in ("uid", "final_disagreement_deg", "lyapunov_final", "settle_time_s", "certified"):
            pd.testing.assert_series_equal(ours[column], theirs[column])  # same numbers wherever they ran
    finally:
        for p in procs:
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()


# -- figures ---------------------------------------------------------------------------------------


def test_wilson_interval_known_values():
    from lcons.plot.sweep import wilson_interval

    lo, hi = wilson_interval([0, 5, 10], [10, 10, 10])
    # Wilson 95 % intervals (z = 1.96): 0/10 -> [0, 0.27753], 5/10 -> [0.23659, 0.76341], 10/10 -> [0.72247, 1]
    np.testing.assert_allclose(lo, [0.0, 0.23659309, 0.72246720], atol=1e-8)
    np.testing.assert_allclose(hi, [0.27753280, 0.76340691, 1.0], atol=1e-8)


@pytest.mark.slow
@pytest.mark.dask
def test_plot_a_sweep_directory(tmp_path, dask_scheduler):
    one_axis = SWEEP.replace("  controller.KD: {linspace: [1, 3, 3]}\n", "")
    out = tmp_path / "mc"
    assert invoke("sweep", write(tmp_path, one_axis), "-o", out, "--scheduler", dask_scheduler).exit_code == 0
    result = invoke("plot", out)
    assert result.exit_code == 0, result.stderr
    assert sorted(p.name for p in out.glob("*.png")) == ["sweep-controller.Kp.png", "sweep-initial-spread.png"]
    grid = SWEEP.replace("monte_carlo:\n  count: 2\n  seed: 0\n  initial: {distribution: haar, max_angle_deg: 90}\n", "")
    out = tmp_path / "grid"
    assert invoke("sweep", write(tmp_path, grid, "grid.yaml"), "-o", out, "--scheduler", dask_scheduler).exit_code == 0
    result = invoke("plot", out, "--format", "pdf")
    assert result.exit_code == 0, result.stderr
    assert [p.name for p in out.glob("*.pdf")] == ["sweep-controller.Kp-controller.KD.pdf"]


@pytest.mark.slow
@pytest.mark.dask
def test_overwrite_removes_only_a_sweeps_own_files_and_a_changed_criterion_is_refused(tmp_path, dask_scheduler):
    path = write(tmp_path, SWEEP.replace("count: 2", "count: 1").replace("  controller.KD: {linspace: [1, 3, 3]}\n", ""))
    precious = tmp_path / "proj"
    (precious / "results" / "run1").mkdir(parents=True)
    (precious / "results" / "run1" / "trace.h5").write_text("a user's trace")
    one_line_error(invoke("sweep", path, "-o", precious, "--overwrite"), f"{precious}: not empty and not a sweep directory")
    assert (precious / "results" / "run1" / "trace.h5").read_text() == "a user's trace"
    out = tmp_path / "out"
    assert invoke("sweep", path, "-o", out, "--scheduler", dask_scheduler).exit_code == 0
    assert invoke("plot", out).exit_code == 0  # figures beside the results do not block --overwrite
    criterion = write(tmp_path, path.read_text() + "converged: {disagreement_deg: 100}\n", "criterion.yaml")
    one_line_error(invoke("sweep", criterion, "-o", out, "--resume"),
                   f"{out}: the sweep changed since it was run: converged.disagreement_deg: None -> 100.0")
    (out / "notes.txt").write_text("mine")
    one_line_error(invoke("sweep", path, "-o", out, "--overwrite"), f"{out}: holds 'notes.txt', which no sweep wrote")
    (out / "notes.txt").unlink()
    assert invoke("sweep", path, "-o", out, "--overwrite", "--scheduler", dask_scheduler).exit_code == 0
    assert sorted(p.name for p in out.iterdir()) == ["results", "sweep.yaml"]


@pytest.mark.slow
@pytest.mark.dask
def test_axes_of_mixed_values_are_json_text(tmp_path, dask_scheduler):
    text = SWEEP.replace("controller.KD: {linspace: [1, 3, 3]}", "agents.alpha: [1.0, [1, 1, 2, 2]]")
    text = text.replace("count: 2", "count: 1")
    out = tmp_path / "out"
    result = invoke("sweep", write(tmp_path, text), "-o", out, "--scheduler", dask_scheduler)
    assert result.exit_code == 0, result.stderr
    table = pd.read_parquet(out / "results").sort_values("member")
    assert table["agents.alpha"].tolist()[:2] == ["1.0", "[1, 1, 2, 2]"] and set(table["status"]) == {"completed"}
    assert invoke("plot", out).exit_code == 0  # a text axis is not plotted against


@pytest.mark.parametrize("edit, line, key, fragment", [
    (("monte_carlo:\n  count: 2\n  seed: 0\n  initial: {distribution: haar, max_angle_deg: 90}\n", ""), 6,
     "grid.monte_carlo.initial.max_angle_deg", "there is no monte_carlo section"),
    (("monte_carlo.initial.max_angle_deg: [30, 60]", "monte_carlo.initial.colour: [1, 2]"), 6,
     "grid.monte_carlo.initial.colour", "not a Monte Carlo key"),
    (("monte_carlo.initial.max_angle_deg: [30, 60]", "monte_carlo.initial.max_angle_deg: [30, 200]"), 6,
     "grid.monte_carlo.initial.max_angle_deg", "200: Input should be less than or equal to 180"),
    (("name: t", "name: t\nconverged: {disagreement: 0.1}"), 2, "converged.disagreement", "give converged.disagreement_deg"),
])
def test_monte_carlo_axes_and_the_criterion_are_checked(tmp_path, edit, line, key, fragment):
    text = SWEEP.replace("  controller.KD: {linspace: [1, 3, 3]}\n", "  monte_carlo.initial.max_angle_deg: [30, 60]\n")
    old, new = edit
    assert old in text
    err = one_line_error(invoke("validate", write(tmp_path, text.replace(old, new))), f"{tmp_path / 'sweep.yaml'}:")
    assert f":{line}: {key}: " in err and fragment in err, err


def test_plotting_a_sweep_without_rows_is_one_line(tmp_path):
    out = tmp_path / "out"
    (out / "results").mkdir(parents=True)
    (out / "sweep.yaml").write_text("sweep: {name: t}\n")
    one_line_error(invoke("plot", out), f"{out}: no result rows yet")


# -- batched ensembles ------------------------------------------------------------------------------


def test_monte_carlo_members_run_as_batches_whose_rows_agree_with_solo_rows(tmp_path):
    """A point's Monte Carlo members run together (``batch`` says how many); each row's numbers
    are its solo run's within the tolerance's bound (tests/test_ensemble.py derives it): at rtol
    1e-8, 5e-8 (1 + |x|) on the Lyapunov function and the disagreement."""
    text = SWEEP.replace("count: 2", "count: 5").replace(
        "{integrator.t_final: 0.5, output.every: 50}",
        "{integrator.t_final: 2, integrator.method: rkmk-dop853, integrator.dt: null, integrator.rtol: 1.0e-8, "
        "output.every: null, output.dt: 0.25}")
    plan = load_plan(write(tmp_path, text))
    rows = run_members(plan, list(range(10)))  # two grid points (two KD) of five members: one batch
    assert [r["batch"] for r in rows] == [10] * 10 and all(r["status"] == "completed" for r in rows)
    for i in (0, 3, 7):
        alone = run_member(plan, plan.member(i))
        assert alone["batch"] == 1 and alone["uid"] == rows[i]["uid"] and alone["seed"] == rows[i]["seed"]
        for key in ("lyapunov_initial", "initial_spread_deg", "certificate_value", "tau_L"):
            assert rows[i][key] == pytest.approx(alone[key], rel=1e-14), key  # the initial state: the same numbers
        assert rows[i]["certified"] == alone["certified"] and rows[i]["converged"] == alone["converged"]
        for key in ("lyapunov_final", "final_disagreement"):
            assert abs(rows[i][key] - alone[key]) <= 5e-8 * (1 + abs(alone[key])), key


def test_a_member_diverging_in_a_batch_gets_its_solo_row_and_the_others_stay_batched(tmp_path, monkeypatch):
    text = SWEEP.replace("count: 2", "count: 4").replace("{integrator.t_final: 0.5, output.every: 50}",
                                                         "{integrator.t_final: 1, integrator.dt: 0.05, output.every: 1}")
    plan = load_plan(write(tmp_path, text))
    real_problem, real_states = Plan.member_problem, Plan.member_states

    def one_wild_problem(self, member, built):  # member 2 spins at 1e150 rad/s: its first step overflows
        problem = real_problem(self, member, built)
        return dataclasses.replace(problem, v0=np.full_like(problem.v0, 1e150)) if member.index == 2 else problem

    def one_wild_state(self, members, built):
        g0, v0 = real_states(self, members, built)
        v0[[m.index == 2 for m in members]] = 1e150
        return g0, v0

    monkeypatch.setattr(Plan, "member_problem", one_wild_problem)
    monkeypatch.setattr(Plan, "member_states", one_wild_state)
    rows = run_members(plan, [0, 1, 2, 3])
    assert [r["status"] for r in rows] == ["completed", "completed", "diverged", "completed"]
    assert rows[2]["batch"] == 1 and rows[2]["message"] == "non-finite state at t = 0.05 s"  # the solo run's words
    assert [rows[i]["batch"] for i in (0, 1, 3)] == [3, 3, 3]
    monkeypatch.undo()
    assert [r["status"] for r in run_members(plan, [0, 1, 2, 3])] == ["completed"] * 4


def test_kept_traces_are_solo_runs(tmp_path):
    plan = load_plan(write(tmp_path, SWEEP.replace("name: t", "name: t\nkeep_traces: true")))
    assert batches(plan, list(range(6))) == [[i] for i in range(6)]
    plan = load_plan(write(tmp_path, SWEEP.replace("name: t", "name: t\nkeep_traces: failed")))
    assert batches(plan, [0, 1, 2, 3, 5]) == [[0, 1, 2, 3, 5]]  # points that differ in gains batch together


def test_set_reaches_axes_by_their_dotted_keys(tmp_path):
    path = write(tmp_path, SWEEP)
    plan = load_plan(path, ["grid.controller.Kp=[1, 2, 3]"])  # the axis "controller.Kp", not grid.controller.Kp nested
    assert len(plan) == 3 * 3 * 2 and plan.grid_axes[0] == ("controller.Kp", [1, 2, 3])
    plan = load_plan(path, ["grid.controller.KD=null", "monte_carlo.count=1"])  # null drops an axis
    assert plan.axes == ["controller.Kp"] and len(plan) == 2
    err = one_line_error(invoke("validate", path, "--set", "grid.controller.Kp=[-1, 2]"), f"{path}: --set grid.controller.Kp")
    assert "member 0 (controller.Kp = -1, controller.KD = 1.0)" in err


def test_adaptive_records_every_k_steps_batch_and_a_failing_batch_costs_at_most_b_2_plus_log_b(tmp_path, monkeypatch):
    text = SWEEP.replace("count: 2", "count: 16").replace(
        "{integrator.t_final: 0.5, output.every: 50}",
        "{integrator.t_final: 0.5, integrator.method: rkmk-dop853, integrator.dt: null, integrator.rtol: 1.0e-6, "
        "output.every: 5}")
    plan = load_plan(write(tmp_path, text))
    rows = run_members(plan, list(range(16)))  # records every 5 accepted steps: the batch size needs no dt
    assert [r["batch"] for r in rows] == [16] * 16 and {r["status"] for r in rows} == {"completed"}
    import lcons.sweep.members as members
    from lcons.ensemble import EnsembleResult

    calls = []

    def one_at_a_time(problem, g0, v0, backend, batched_law=None, seeds=None, batched_loop=None, switched=None):  # names member 0
        calls.append(len(g0))
        return EnsembleResult(time=np.zeros(0), metrics={}, status="diverged", message="x", wall_time_s=0.0,
                              attrs={"members": len(g0)}, at_fault=np.array([0]))

    monkeypatch.setattr(members, "simulate_ensemble", one_at_a_time)
    rows = run_members(plan, list(range(16)))
    assert sorted(r["member"] for r in rows) == list(range(16)) and {r["batch"] for r in rows} == {1}
    assert sum(calls) <= 16 * (2 + 4)  # B (2 + log2 B), not B^2 / 2 = 128
    assert calls[0] == 16 and calls[1] == 15  # named once, then halving


def test_set_null_names_an_axis_that_exists(tmp_path):
    path = write(tmp_path, SWEEP)
    err = one_line_error(invoke("validate", path, "--set", "grid.controller.kp=null"), f"{path}: --set grid.controller.kp")
    assert "no axis controller.kp in grid" in err and "controller.Kp" in err


@pytest.mark.slow
@pytest.mark.dask
def test_results_with_other_columns_are_not_resumed_into(tmp_path, dask_scheduler):
    """A part written by an lcons whose rows had other columns (say, before `law` existed): resuming
    would leave one table with two sets of columns, which readers drop or mix; refused in one line."""
    import pyarrow.parquet as pq

    path = write(tmp_path, SWEEP.replace("count: 2", "count: 1"))
    out = tmp_path / "out"
    assert invoke("sweep", path, "-o", out, "--scheduler", dask_scheduler).exit_code == 0
    part = sorted((out / "results").glob("part-*.parquet"))[0]
    pq.write_table(pq.read_table(part).drop_columns(["law", "peak_torque"]), part)
    err = one_line_error(invoke("sweep", path, "-o", out, "--resume"),
                         f"{part}: written by an lcons whose rows have other columns")
    assert "law, peak_torque" in err and "--overwrite" in err


def test_a_batched_task_never_shrinks_below_its_first_batch():
    """A slow law's members measured in a small batch must not size the next tasks smaller still: the
    numpy cost per member falls as a batch grows (4 s alone, 0.2-0.5 s in a batch of 26, measured)."""
    from lcons.sweep.engine import MAX_TASK_MEMBERS, MIN_TAIL_MEMBERS, task_size

    assert task_size(None, 32, 32, 10_000, 2) == 32
    assert task_size(4.0, 32, 32, 10_000, 2) == 32  # slow members: still a full first batch
    assert task_size(4.0, 2, 1, 10_000, 2) == 1  # unbatched members: one at a time is right
    assert task_size(1e-4, 32, 32, 10**7, 2) == MAX_TASK_MEMBERS  # about a second of cheap members
    assert task_size(1e-4, 2, 1, 40, 2) == MIN_TAIL_MEMBERS  # the tail: smaller tasks
    assert task_size(1e-4, 32, 32, 49, 2, batched=True) == 25  # batches: one share per worker, not two
    assert task_size(1e-4, 32, 32, 20, 2, batched=True) == MIN_TAIL_MEMBERS


def test_library_tracebacks_during_a_stops_teardown_are_quieted(caplog):
    """distributed's own callbacks may log a traceback while an interrupted wait unwinds (seen in CI:
    a NameError in distributed.utils' cancel, via tornado.application), before lcons's handler runs:
    once a stop signal was raised, those loggers' records are dropped; before it, they pass."""
    import logging

    from lcons import interrupts
    from lcons.sweep.engine import _QuietOnceStopping

    logger = logging.getLogger("tornado.application")
    quiet = _QuietOnceStopping()
    logger.addFilter(quiet)
    try:
        with caplog.at_level(logging.ERROR, logger="tornado.application"):
            interrupts._state["stopping"] = False
            logger.error("before")
            interrupts._state["stopping"] = True
            logger.error("after")
    finally:
        logger.removeFilter(quiet)
        interrupts._state["stopping"] = False
    assert [r.getMessage() for r in caplog.records] == ["before"]


def test_a_workers_closed_connection_complaint_is_quieted_and_other_errors_are_not():
    import logging

    from lcons.sweep.worker import SchedulerGone

    class StreamClosedError(Exception):
        pass

    class CommClosedError(Exception):
        pass

    def record(exc):
        try:
            try:
                raise StreamClosedError("Stream is closed")
            except StreamClosedError as inner:
                raise exc from inner
        except Exception:  # noqa: BLE001
            import sys

            return logging.LogRecord("distributed.worker", logging.ERROR, __file__, 1, "heartbeat", None, sys.exc_info())

    quiet = SchedulerGone()
    assert not quiet.filter(record(CommClosedError("in <TCP>: Stream is closed")))
    assert not quiet.filter(record(OSError("any")))  # caused by a closed stream: the scheduler went away
    plain = logging.LogRecord("distributed.worker", logging.ERROR, __file__, 1, "a task failed", None, None)
    assert quiet.filter(plain)
    try:
        raise ValueError("a real fault")
    except ValueError:
        import sys

        assert quiet.filter(logging.LogRecord("distributed.worker", logging.ERROR, __file__, 1, "x", None, sys.exc_info()))


SHAPED = f"""\
name: shaped
base: {ROOT / 'configs' / 'obj1.yaml'}
set: {{integrator.method: rkmk-dop853, integrator.dt: null, output.every: null, output.dt: 0.25}}
grid:
  controller.law: [paper, chordal]
  controller.Kp: [0.5, 1, 2]
  integrator.rtol: [1.0e-6, 1.0e-8]
  controller.KD: {{linspace: [1, 3, 3]}}
zip:
  graph.kind: [path, star]
  integrator.t_final: [0.5, 0.75]
monte_carlo: {{count: 2, seed: 0, initial: {{distribution: haar, max_angle_deg: 90}}}}
"""


def test_a_large_plan_checked_by_shape_names_every_member_as_building_it_does(tmp_path, monkeypatch):
    import lcons.sweep.plan as plans

    path = write(tmp_path, SHAPED)
    full = load_plan(path)  # 72 points: each built
    monkeypatch.setattr(plans, "FULL_VALIDATION_POINTS", 0)
    shaped = load_plan(path)
    shapes = shaped.__dict__["_shapes"]
    axes = [key for key, _ in shaped.grid_axes]
    # Kp and KD change their own key only; rtol also changes the default atol: it shapes the point
    assert sorted(axes[a] for a in shapes.values) == ["controller.KD", "controller.Kp"]
    assert len(shapes._dumps) == 2 * 2 * 2  # law x rtol x zip rows
    assert len(shaped) == len(full) == 144
    for p in range(len(full.points)):
        assert shaped.point_dump(p) == full.build_point(p).scenario.model_dump(mode="json", exclude_none=True), p
    assert [shaped.uid(m) for m in shaped.members()] == [full.uid(m, full.build_point(m.point)) for m in full.members()]
    assert "_built" not in shaped.__dict__ or len(shaped.__dict__["_built"]) <= plans.KEPT_POINTS
