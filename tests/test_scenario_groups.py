"""Scenarios on SE(3), SE(2) and SO(2): named parts in, named parts out (positions, Euler angles or
headings, units per component), bad parts refused with the file's line, random states in their
boxes, and sweeps of them batched like any other."""

from pathlib import Path

import numpy as np
import pytest
import xarray as xr
from typer.testing import CliRunner

from lcons.cli import app
from lcons.groups import SE2, SE3, SO2
from lcons.scenario import load_scenario
from lcons.trace import read_trace

ROOT = Path(__file__).resolve().parent.parent
runner = CliRunner()
CONFIGS = {"SE3": "se3-obj2", "SE2": "se2-obj3", "SO2": "so2-obj1"}


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args])


@pytest.mark.slow
@pytest.mark.parametrize("group", list(CONFIGS))
def test_shipped_configs_run_and_their_traces_name_every_part(group, tmp_path):
    config = ROOT / "configs" / f"{CONFIGS[group]}.yaml"
    result = invoke("run", config, "-o", tmp_path, "--set", "integrator.t_final=2")
    assert result.exit_code == 0, result.stderr
    trace = read_trace(tmp_path / "trace.h5")
    assert trace.attrs["group"] == group and trace.attrs["status"] == "completed"
    g = trace["agents/g"]
    if group == "SE3":
        np.testing.assert_array_equal(trace["agents/position"], g[..., :3, 3])
        assert trace["agents/euler_deg"].shape == g.shape[:2] + (3,)
        assert trace.units["agents/v"] == "m/s for vx vy vz, rad/s for wx wy wz"
        assert trace.units["agents/u"] == "N for vx vy vz, N m for wx wy wz" and trace.units["agents/position"] == "m"
    elif group == "SE2":
        np.testing.assert_array_equal(trace["agents/position"], g[..., :2, 2])
        np.testing.assert_allclose(np.deg2rad(trace["agents/heading_deg"]), np.arctan2(g[..., 1, 0], g[..., 0, 0]))
        assert "reference/position" in trace and "reference/heading_deg" in trace
        assert trace.units["agents/v"] == "m/s for vx vy, rad/s for omega"
    else:
        assert trace["agents/heading_deg"].shape == g.shape[:2]
        assert trace.units["agents/v"] == "rad/s" and trace.units["metrics/disagreement"] == "rad"
    agents = xr.open_dataset(tmp_path / "trace.h5", group="agents", engine="h5netcdf")
    assert list(agents["component"].values) == list({"SE3": SE3, "SE2": SE2, "SO2": SO2}[group].component_names)
    if group != "SO2":
        assert list(agents["axis"].values) == ["x", "y", "z"][: 3 if group == "SE3" else 2]
        # per component, machine-readable, aligned with the component coordinate
        k = 3 if group == "SE3" else 2
        assert list(agents["v"].attrs["component_units"]) == ["m/s"] * k + ["rad/s"] * (agents.sizes["component"] - k)
        assert list(agents["u"].attrs["component_units"]) == ["N"] * k + ["N m"] * (agents.sizes["component"] - k)
    else:
        assert "component_units" not in agents["v"].attrs  # one unit for all: the units string says it
    plots = invoke("plot", tmp_path / "trace.h5", "-o", tmp_path / "plots")
    assert plots.exit_code == 0, plots.stderr
    names = {p.stem for p in (tmp_path / "plots").iterdir()}
    assert {"attitude", "velocity", "input", "metrics", "graph"} <= names
    assert ({"position", "path"} <= names) == (group != "SO2")


SE3_BASE = """\
name: t
group: SE3
objective: 1
agents:
  inertia: {mass: 2.0, J: [0.23, 0.28, 0.35]}
  initial:
    - {euler_deg: [0, 0, 0], position: [0, 0, 0]}
    - {euler_deg: [10, 0, 0], position: [1, 0, 0]}
graph: {kind: path}
controller: {Kp: 1.0, KD: 2.0}
integrator: {t_final: 0.1}
"""


@pytest.mark.parametrize("edit, line, key, fragment", [
    (("position: [0, 0, 0]}", "heading_deg: 5, position: [0, 0, 0]}"), 7, "agents.initial[0].heading_deg",
     "SE3 initial states are euler_deg, omega_deg_s, position, velocity"),
    (("{euler_deg: [10, 0, 0], position: [1, 0, 0]}", "{euler_deg: [10, 0, 0]}"), 8, "agents.initial[1].position",
     "required key is missing"),
    (("position: [1, 0, 0]}", "position: [1, 0]}"), 8, "agents.initial[1].position", "position needs 3 numbers, got 2"),
    (("{Kp: 1.0, KD: 2.0}", "{Kp: 1.0, KD: 2.0, P: [1, 1]}"), 10, "controller.P", "P needs 3 numbers"),
    (("{mass: 2.0, J: [0.23, 0.28, 0.35]}", "{mass: -2.0, J: [0.23, 0.28, 0.35]}"), 5, "agents.inertia.mass",
     "one positive number"),
])
def test_bad_se3_parts_are_one_line_at_their_line(tmp_path, edit, line, key, fragment):
    path = tmp_path / "s.yaml"
    path.write_text(SE3_BASE.replace(*edit))
    result = invoke("validate", path)
    assert result.exit_code == 2 and result.stderr.count("\n") == 1, result.stderr
    assert result.stderr.startswith(f"{path}:{line}: {key}: ") and fragment in result.stderr, result.stderr


@pytest.mark.parametrize("text, key, fragment", [
    ("group: SO3\nobjective: 1\nagents: {inertia: {mass: 1.0, J: [1, 1, 1]}, "
     "initial: [{euler_deg: [0, 0, 0]}, {euler_deg: [1, 0, 0]}]}",
     "agents.inertia", "{mass, J} is for SE3 and SE2"),
    ("group: SO2\nobjective: 1\nagents: {inertia: [1.0], initial: [{euler_deg: [0, 0, 0]}, {heading_deg: 1}]}",
     "agents.initial[0].euler_deg", "SO2 initial states are heading_deg, omega_deg_s"),
    ("group: SO3\nobjective: 1\nagents: {inertia: [1, 1, 1], initial: [{euler_deg: [0, 0, 0]}, {euler_deg: [1, 0, 0]}]}\n"
     "controller: {Kp: 1.0, KD: 1.0, position_weight: 2.0}", "controller.position_weight", "position_weight is for SE3 and SE2"),
    ("group: SE2\nobjective: 1\nagents: {count: 3, inertia: {mass: 1.0, J: 0.2}, initial: {random: {seed: 1, max_omega_deg_s: 5, "
     "max_position: 2}}}\ncontroller: {Kp: 1.0, KD: 1.0, position_weight: 2.0}", None, None),
])
def test_parts_of_the_wrong_group_are_refused(tmp_path, text, key, fragment):
    path = tmp_path / "s.yaml"
    body = "name: t\n" + text + ("\ngraph: {kind: path}" if "graph" not in text else "")
    if "controller" not in text:
        body += "\ncontroller: {Kp: 1.0, KD: 1.0}"
    path.write_text(body + "\n")
    result = invoke("validate", path)
    if key is None:
        assert result.exit_code == 0, result.stderr
        return
    assert result.exit_code == 2 and f": {key}: " in result.stderr and fragment in result.stderr, result.stderr


@pytest.mark.parametrize("group, keys", [
    ("SE3", "max_angle_deg: 40, max_omega_deg_s: 10, max_position: 2.5, max_velocity: 0.3, distribution: haar"),
    ("SE2", "max_angle_deg: 40, max_omega_deg_s: 10, max_position: 2.5, max_velocity: 0.3"),
    ("SO2", "max_angle_deg: 40, max_omega_deg_s: 10"),
])
def test_random_states_stay_in_their_boxes(tmp_path, group, keys):
    inertia = {"SE3": "{mass: 1.0, J: [1, 1, 1]}", "SE2": "{mass: 1.0, J: 0.5}", "SO2": "[0.5]"}[group]
    path = tmp_path / "s.yaml"
    path.write_text(f"name: t\ngroup: {group}\nobjective: 1\nagents: {{count: 400, inertia: {inertia}, initial: {{random: "
                    f"{{seed: 3, {keys}}}}}}}\ngraph: {{kind: path}}\ncontroller: {{Kp: 1.0, KD: 1.0}}\n")
    p = load_scenario(path).problem
    G = p.law.group
    g, v = p.g0, p.v0
    assert np.all(G.constraint_error(g) < 1e-14)
    if group == "SO2":
        angle = np.abs(np.rad2deg(np.arctan2(g[:, 1, 0], g[:, 0, 0])))
        omega = v
    else:
        k = 3 if group == "SE3" else 2
        R = g[:, :k, :k]
        angle = np.rad2deg(np.linalg.norm(SE3.log(g)[:, 3:], axis=-1)) if group == "SE3" else \
            np.abs(np.rad2deg(np.arctan2(R[:, 1, 0], R[:, 0, 0])))
        pos, lin, omega = g[:, :k, k], v[:, :k], v[:, k:]
        assert np.all(np.abs(pos) <= 2.5) and np.abs(pos).max() > 2.3
        assert np.all(np.abs(lin) <= 0.3) and np.abs(lin).max() > 0.27
    assert angle.max() <= 40 + 1e-9 and angle.max() > 35
    assert np.all(np.abs(np.rad2deg(omega)) <= 10 + 1e-9)


@pytest.mark.slow  # ~0.7 s: the fast path stays near a minute
def test_a_monte_carlo_sweep_on_se2_runs_in_batches_that_agree_with_solo_runs(tmp_path):
    from lcons.sweep import load_plan
    from lcons.sweep.members import run_member, run_members

    sweep = tmp_path / "sweep.yaml"
    sweep.write_text(f"name: s\nbase: {ROOT / 'configs' / 'se2-obj3.yaml'}\nset: {{integrator.t_final: 3}}\n"
                     "monte_carlo:\n  count: 4\n  seed: 0\n  initial: {max_angle_deg: 90, max_position: 2, max_velocity: 0.2}\n"
                     "converged: {disagreement: 0.01}\n")
    plan = load_plan(sweep)
    rows = run_members(plan, [0, 1, 2, 3])
    assert [r["batch"] for r in rows] == [4] * 4 and {r["status"] for r in rows} == {"completed"}
    alone = run_member(plan, plan.member(2))
    assert alone["lyapunov_initial"] == pytest.approx(rows[2]["lyapunov_initial"], rel=1e-14)
    assert abs(alone["lyapunov_final"] - rows[2]["lyapunov_final"]) <= 5e-8 * (1 + abs(alone["lyapunov_final"]))
    assert np.isnan(rows[2]["final_disagreement_deg"])  # a twist norm, not an angle
