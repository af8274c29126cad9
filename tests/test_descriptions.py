"""A group describes itself, a trace's datasets are one table, defaults are resolved once (issue #17).

The test of the first: a user's group that is a *copy* of SO(2)'s file under another name (no
edit anywhere else) gets random initial states, traces with units, figures and a sweep, and its
numbers are SO(2)'s bit for bit. Beside it: the registry is the schema's list, a group that names
its parts without saying how to draw them fails when its class is defined, the harness catches a
description that does not fit, no module outside lcons/groups names a group, and every dataset a
run writes is a row of the table with the row's dimensions and units.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import h5py
import numpy as np
import pytest

from lcons.groups import SO2, SO3, MatrixLieGroup, SO3Group
from lcons.groups.parts import GroupParts, RandomSettings
from lcons.groups.registry import REGISTRY
from lcons.runner import run
from lcons.scenario import load_scenario, load_source
from lcons.scenario.build import build, validate
from lcons.scenario.schema import Scenario
from lcons.sweep import load_plan
from lcons.sweep.members import run_members
from lcons.testing import check_group
from lcons.trace import read_trace
from lcons.trace.variables import BY_PATH, VARIABLES, content_of, dimensions, present

ROOT = Path(__file__).resolve().parent.parent
LCONS = ROOT / "lcons"


def copy_of_so2(directory: Path) -> None:
    """lcons's own SO(2) file as a user's module ``circle``, its group renamed ``Circle``."""
    text = (LCONS / "groups" / "so2.py").read_text().replace("from .", "from lcons.groups.")
    text = text.replace('name = "SO2"', 'name = "Circle"')
    (directory / "circle.py").write_text(text)


SCENARIO = """
name: {name}
group: {group}
objective: 1
agents:
  count: 5
  inertia: [0.3]
  initial: {{random: {{seed: 3, max_angle_deg: 150, max_omega_deg_s: 20}}}}
graph: {{kind: star}}
controller: {{Kp: 1.0, KD: 1.5}}
integrator: {{method: rkmk4, dt: 5.0e-3, t_final: 4.0}}
output: {{every: 4}}
"""

SWEEP = """
name: {name}
base: {base}
grid:
  monte_carlo.initial.max_angle_deg: [30, 170]
monte_carlo:
  count: 3
  seed: 1
  initial: {{distribution: haar, max_omega_deg_s: 5}}
converged: {{disagreement_deg: 0.1}}
"""


@pytest.fixture
def twin(tmp_path):
    """The copy and the built-in SO(2), in the same scenario."""
    copy_of_so2(tmp_path)
    paths = {}
    for key, group in (("copy", '{python: "circle:SO2Group"}'), ("builtin", "SO2")):
        paths[key] = tmp_path / f"{key}.yaml"
        paths[key].write_text(SCENARIO.format(name=key, group=group))
    return tmp_path, paths


@pytest.mark.slow  # two runs and ten figures: about 3 s
def test_a_copy_of_so2_runs_plots_and_sweeps_as_so2_does(twin):
    tmp_path, paths = twin
    traces = {}
    for key, path in paths.items():
        built = load_scenario(path)
        summary = run(built, tmp_path / key, str(path))
        assert summary.status == "completed" and summary.angular  # its distance is an angle: deg in summaries
        traces[key] = read_trace(tmp_path / key / "trace.h5")
    copy, builtin = traces["copy"], traces["builtin"]
    assert copy.attrs["group"] == "Circle" and builtin.attrs["group"] == "SO2"
    # random initial states as SO(2) draws them, and the whole run: bit for bit
    assert set(copy.datasets) == set(builtin.datasets)
    for key in builtin.datasets:
        assert np.array_equal(copy[key], builtin[key]), key
    # units from the copy's own vocabulary, stored per dataset
    assert copy.units == builtin.units
    assert copy.units["agents/v"] == "rad/s" and copy.units["agents/u"] == "N m" and copy.units["agents/heading_deg"] == "deg"
    assert copy.component_symbols["agents/v"] == ("$\\omega_1$",)
    # figures: the same files, the same pixels (the headings panel included)
    from matplotlib.image import imread

    from lcons.plot import plot_trace

    figures = {key: plot_trace(trace, tmp_path / f"fig-{key}") for key, trace in traces.items()}
    assert [p.name for p in figures["copy"]] == [p.name for p in figures["builtin"]]
    assert "attitude.png" in [p.name for p in figures["copy"]]
    for a, b in zip(figures["copy"], figures["builtin"]):
        assert np.array_equal(imread(a), imread(b)), a.name


@pytest.mark.slow  # two sweeps of six members: about 1 s
def test_a_copy_of_so2_sweeps_its_random_headings(twin):
    tmp_path, paths = twin
    rows = {}
    for key, path in paths.items():
        sweep = tmp_path / f"sweep-{key}.yaml"
        sweep.write_text(SWEEP.format(name=f"sweep-{key}", base=path.name))
        plan = load_plan(sweep)
        assert len(plan) == 6
        rows[key] = run_members(plan, list(range(len(plan))))
    for a, b in zip(rows["copy"], rows["builtin"]):
        assert a["status"] == b["status"] == "completed"
        for column in ("seed", "initial_spread_deg", "final_disagreement_deg", "lyapunov_initial", "certified", "converged"):
            assert a[column] == b[column], column
    # the maximum angle reached the heading draws: the wide point starts more spread than the narrow one
    spread = [r["initial_spread_deg"] for r in rows["copy"]]
    assert max(spread[:3]) <= 60.0 + 1e-9 and max(spread[3:]) > 60.0


def test_the_schema_lists_the_registry():
    annotation = Scenario.model_fields["group"].annotation
    assert REGISTRY.names() == ("SO3", "SO2", "SE3", "SE2", "Rn")
    assert set(REGISTRY.names()) <= set(re.findall(r"'(\w+)'", str(annotation)))
    assert REGISTRY.from_trace("SO3", 3) is SO3 and REGISTRY.from_trace("R4", 4).dim == 4
    assert REGISTRY.from_trace("R4", 3) is None and REGISTRY.from_trace("H3", 3) is None


def test_a_group_that_names_parts_must_say_how_to_draw_them():
    with pytest.raises(TypeError, match="names its parts .* but not how to draw random states"):
        class Headings(SO3Group):  # noqa: F841 - defining it is the test
            parts = GroupParts("heading_deg", 0, 1)
            random_states = MatrixLieGroup.random_states  # as if SO(3)'s draws were not there to inherit


class _OffBounds(SO3Group):
    """Random states that ignore the asked maximum angle."""

    def random_states(self, rng, count, settings):
        return super().random_states(rng, count, RandomSettings(max_angle_deg=180.0, distribution="haar"))


class _ForeignErrorFunction(SO3Group):
    def error_function(self, P=None):
        return SO2.error_function()


@pytest.mark.parametrize("group, check", [
    (_OffBounds(), "random states within the asked bounds"),
    (_ForeignErrorFunction(), "error_function(P) gives an ErrorFunction on the group"),
])
def test_the_harness_checks_what_a_group_says_of_itself(group, check):
    failed = [c.name for c in check_group(group).failures()]
    assert check in failed and all("random" in name or "error_function" in name for name in failed), failed


def _string_constants(path: Path) -> set[str]:
    return {node.value for node in ast.walk(ast.parse(path.read_text())) if isinstance(node, ast.Constant)
            and isinstance(node.value, str)}


def test_no_module_outside_the_groups_names_a_group():
    names = set(REGISTRY.names()) | {entry.group(3 if entry.dimensioned else None).name for entry in REGISTRY.entries()}
    offenders = {str(p.relative_to(ROOT)): sorted(_string_constants(p) & names)
                 for p in LCONS.rglob("*.py") if "groups" not in p.relative_to(LCONS).parts}
    assert {k: v for k, v in offenders.items() if v} == {}


@pytest.mark.parametrize("config", ["obj2", "obj3", "se3-obj2", "se2-obj3", "switching-obj2"])
def test_every_dataset_a_run_writes_is_a_row_of_the_table(tmp_path, config):
    built = load_scenario(ROOT / "configs" / f"{config}.yaml", ["integrator.t_final=0.1"]
                          if config != "switching-obj2" else ["integrator.t_final=4.5", "integrator.dt=0.01"])
    law = built.problem.law
    run(built, tmp_path, config)
    content = content_of(law.objective, law.group, built.problem.schedule is not None, law.diagnostics)
    rows = {v.path: v for v in present(content)}
    with h5py.File(tmp_path / "trace.h5") as f:
        written = {}

        def visit(name, obj):  # returns None: a value would stop the visit
            if isinstance(obj, h5py.Dataset) and (not obj.is_scale or name == "time"):
                written[name] = obj.ndim

        f.visititems(visit)
        assert set(written) == set(rows)
        for path, ndim in written.items():
            if path != "time":  # a scale names no dimensions of its own
                assert dimensions(path, ndim) == tuple(f[path].attrs["DIMENSION_LABELS"]), path
            assert f[path].attrs["units"] == str(rows[path].units(law.group.vocabulary, law.group.component_names)), path


def test_the_table_has_one_row_per_path_and_rank():
    keys = [(v.path, len(v.dims)) for v in VARIABLES]
    assert len(keys) == len(set(keys))
    assert all(v.label for v in VARIABLES) and all(v.description for v in VARIABLES)
    assert BY_PATH["metrics/lyapunov_rate"].objectives == {1, 2}


def test_defaults_are_resolved_into_a_copy_not_into_the_validated_model():
    source = load_source(ROOT / "configs" / "se2-obj3.yaml")  # adaptive, no atol of its own
    validated = validate(source)
    built = build(source)
    assert validated.integrator.atol is None and built.scenario.integrator.atol == pytest.approx(1e-3 * validated.integrator.rtol)
    assert built.problem.atol == built.scenario.integrator.atol
    source = load_source(ROOT / "configs" / "obj1.yaml")
    del source.data["output"]  # fixed steps, no output key: every 10th step
    validated, built = validate(source), build(source)
    assert validated.output.every is None and built.scenario.output.every == 10 == built.problem.record_every


class _MySO3(SO3Group):
    """A user's SO(3): it inherits SO(3)'s description, and its error function is on itself."""

    name = "MySO3"


@pytest.mark.slow  # ~0.7 s: the fast path stays near a minute
def test_a_subclass_of_a_compiled_group_runs_on_numpy_with_its_own_error_function():
    from lcons import graphs
    from lcons.mechanics import Agents
    from lcons.objectives import Gains, PositionConsensus
    from lcons.simulate import resolve_backend

    G = _MySO3()
    psi = G.error_function()
    assert psi.group is G and check_group(G).passed
    law = PositionConsensus(Agents.build(G, 3, [1.0, 2.0, 3.0]), graphs.path(3), psi, Gains.build(3, 1.0, 1.0))
    # the kernels are SO(3)'s own formulas: a subclass may have changed any of them
    assert resolve_backend(law, "auto") == "numpy"
    with pytest.raises(ValueError, match="compiled kernels are for SO.3. and SE.3.; MySO3"):
        resolve_backend(law, "compiled")
