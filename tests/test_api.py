"""The Python API (lcons.api, docs/python.md): it returns what the command line writes, writes
nothing unless asked, and raises one exception type with the command's one line."""

import tempfile
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import xarray as xr
import yaml
from typer.testing import CliRunner

import lcons
from lcons.cli import app
from lcons.trace import read_trace

ROOT = Path(__file__).resolve().parent.parent
OBJ2 = ROOT / "configs" / "obj2.yaml"
SHORT = {"integrator.t_final": 0.5, "integrator.dt": 0.005, "output.every": 1}
SHORT_SET = [f"{k}={v}" for k, v in SHORT.items()]
runner = CliRunner()

#: root attributes that differ between two runs of one scenario (times, where it ran, how it was asked)
RUN_FACTS = {"created", "started_utc", "finished_utc", "wall_time_s", "kernel_load_s", "scenario_file"}


def _cli_trace(tmp_path, config, *sets):
    out = tmp_path / "cli"
    result = runner.invoke(app, ["run", str(config), "-o", str(out), *[a for s in sets for a in ("--set", s)]])
    assert result.exit_code == 0, result.stderr
    return read_trace(out / "trace.h5")


def _assert_same_numbers(tree: xr.DataTree, trace) -> None:
    """Every dataset of the command's trace, bit for bit, with its units, in the API's tree."""
    for key, value in trace.datasets.items():
        variable = tree[key]
        np.testing.assert_array_equal(variable.values, value, err_msg=key)
        assert variable.attrs["units"] == trace.units[key], key
    assert np.array_equal(tree["time"].values, trace["time"])
    mine = {k: v for k, v in tree.attrs.items() if k not in RUN_FACTS}
    theirs = {k: v for k, v in trace.attrs.items() if k not in RUN_FACTS}
    assert mine.keys() == theirs.keys()
    for k in mine:
        assert np.array_equal(mine[k], theirs[k]), k


@pytest.fixture
def private_tmp(tmp_path, monkeypatch):
    """A temporary directory of the test's own, so that nothing the API leaves in it goes unseen."""
    scratch = tmp_path / "scratch"
    scratch.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(scratch))
    return scratch


@pytest.mark.slow
def test_run_returns_the_numbers_lcons_run_writes_and_writes_nothing(tmp_path, private_tmp, monkeypatch):
    monkeypatch.chdir(tmp_path)
    trace, summary = lcons.run(OBJ2, set=SHORT)
    assert summary.status == "completed" and summary.trace is None
    assert summary.lines()[-1].endswith("trace in memory, no file kept")
    assert list(private_tmp.iterdir()) == [] and sorted(p.name for p in tmp_path.iterdir()) == ["scratch"]
    _assert_same_numbers(trace, _cli_trace(tmp_path, OBJ2, *SHORT_SET))
    assert trace["agents/euler_deg"].dims == ("time", "agent", "euler_angle")
    assert list(trace["agents/euler_deg"].coords["euler_angle"].values) == ["phi", "theta", "psi"]
    assert summary.final_disagreement == pytest.approx(float(trace["metrics/disagreement"][-1]), rel=0, abs=0)


@pytest.mark.slow
def test_a_mapping_is_a_scenario_and_set_takes_python_values(tmp_path):
    data = yaml.safe_load(OBJ2.read_text())
    trace, _ = lcons.run(data, set={**SHORT, "integrator.t_final": np.float64(0.5), "controller.P": np.array([1.0, 2.0, 3.0])})
    expected = _cli_trace(tmp_path, OBJ2, *SHORT_SET, "controller.P=[1, 2, 3]")
    _assert_same_numbers(trace, expected)  # the resolved scenario (attrs["config"]) too
    assert trace.attrs["scenario_file"] == "<scenario>"


@pytest.mark.slow
def test_output_keeps_the_trace_and_an_existing_one_is_refused(tmp_path):
    out = tmp_path / "kept"
    trace, summary = lcons.run(OBJ2, set=SHORT, output=out)
    assert summary.trace == out / "trace.h5" and summary.trace.is_file()
    np.testing.assert_array_equal(trace["agents/g"].values, read_trace(out / "trace.h5")["agents/g"])
    with pytest.raises(lcons.LconsError, match=r"trace\.h5"):
        lcons.run(OBJ2, set=SHORT, output=out)
    lcons.run(OBJ2, set=SHORT, output=out, overwrite=True)


def _bad_inertia(directory: Path) -> Path:
    path = directory / "bad.yaml"
    path.write_text(OBJ2.read_text().replace("inertia: [0.23, 0.28, 0.35]", "inertia: [0.23, 0.28]"))
    return path


INERTIA_LINE = next(k for k, line in enumerate(OBJ2.read_text().splitlines(), 1) if "inertia:" in line)


@pytest.mark.parametrize("make, pattern", [
    (_bad_inertia, rf"^.*bad\.yaml:{INERTIA_LINE}: agents\.inertia: "),
    (lambda d: {"name": "x", "group": "SO3", "objective": 7}, r"^<scenario>: objective: "),
    (lambda d: OBJ2, r"obj2\.yaml: --set controller\.Kq: no such key"),
])
def test_errors_are_one_lcons_error_with_the_commands_line(tmp_path, make, pattern):
    scenario = make(tmp_path)
    with pytest.raises(lcons.LconsError, match=pattern) as caught:
        lcons.run(scenario, set={"controller.Kq": 1} if scenario == OBJ2 else None)
    assert "\n" not in str(caught.value)
    if isinstance(scenario, Path) and scenario != OBJ2:  # the command says the same
        result = runner.invoke(app, ["run", str(scenario), "-o", str(tmp_path / "o")])
        assert result.exit_code == 2 and result.stderr.strip() == str(caught.value)


@pytest.mark.slow  # ~0.7 s: the fast path stays near a minute
def test_open_trace_takes_a_run_directory_and_refuses_a_foreign_file(tmp_path):
    out = tmp_path / "run"
    lcons.run(OBJ2, set=SHORT, output=out)
    tree = lcons.open_trace(out)
    assert tree["metrics/disagreement"].attrs["units"] == "rad"
    assert tree["agents/v"].attrs["units"] == "rad/s"
    assert "DIMENSION_LABELS" not in tree["agents/v"].attrs
    assert tree.attrs["status"] == "completed" and tree.attrs["objective"] == 2
    tree.close()
    foreign = tmp_path / "foreign.h5"
    foreign.write_bytes(b"not hdf5 at all")
    with pytest.raises(lcons.LconsError, match="not an lcons trace"):
        lcons.open_trace(foreign)
    with pytest.raises(lcons.LconsError, match="no such file"):
        lcons.open_trace(tmp_path / "missing.h5")


def test_lcons_sweep_is_the_package_and_calling_it_runs_a_sweep():
    import lcons.sweep as package

    assert lcons.sweep is package and callable(package) and package.load_plan is not None
    with pytest.raises(lcons.LconsError, match="no such file"):
        lcons.sweep(ROOT / "configs" / "sweeps" / "missing.yaml")


SWEEP = f"""\
name: api
base: {OBJ2}
set: {{integrator.t_final: 0.5, output.every: 100}}
grid:
  controller.Kp: [0.5, 2.0]
  controller.law: [paper, chordal]
"""


def test_dry_run_lists_what_the_command_lists(tmp_path):
    path = tmp_path / "sweep.yaml"
    path.write_text(SWEEP)
    members = lcons.sweep(path, dry_run=True, set={"controller.KD": 3})
    result = runner.invoke(app, ["sweep", str(path), "--dry-run", "--set", "controller.KD=3"])
    assert result.exit_code == 0
    lines = result.stdout.rstrip("\n").splitlines()
    assert lines[0].split("\t") == list(members.columns)
    assert [line.split("\t") for line in lines[1:]] == [[str(x) for x in row] for row in members.itertuples(index=False)]
    assert len(members) == 4 and not (tmp_path / "results").exists()


@pytest.mark.slow
@pytest.mark.dask
def test_sweep_returns_the_rows_the_command_writes(tmp_path, dask_scheduler):
    path = tmp_path / "sweep.yaml"
    path.write_text(SWEEP)
    table = lcons.sweep(path, output=tmp_path / "api", scheduler=dask_scheduler)
    result = runner.invoke(app, ["sweep", str(path), "-o", str(tmp_path / "cli"), "--scheduler", dask_scheduler])
    assert result.exit_code == 0, result.stderr
    cli = pd.read_parquet(tmp_path / "cli" / "results").sort_values("member").reset_index(drop=True)
    timing = [c for c in cli.columns if c.endswith("wall_time_s")]
    pd.testing.assert_frame_equal(table.drop(columns=timing), cli.drop(columns=timing))
    assert table.attrs["members"] == 4 and table.attrs["axes"] == ["controller.Kp", "controller.law"]
    assert table.attrs["sweep"]["name"] == "api"
    again = lcons.load_sweep(tmp_path / "api")
    pd.testing.assert_frame_equal(again, table)
    with pytest.raises(lcons.LconsError, match="not empty"):
        lcons.sweep(path, output=tmp_path / "api", scheduler=dask_scheduler)
    (tmp_path / "empty").mkdir()
    with pytest.raises(lcons.LconsError, match="not a sweep directory"):
        lcons.load_sweep(tmp_path / "empty")


@pytest.mark.subprocess
def test_api_names_are_lazy_and_listed():
    import subprocess
    import sys

    # import lcons loads neither the API nor what it needs (the command line and workers import lcons)
    loaded = subprocess.run([sys.executable, "-c", "import lcons, sys; print(sorted(m for m in ('lcons.api', 'xarray', "
                             "'lcons.sweep', 'lcons.scenario') if m in sys.modules))"], capture_output=True, text=True)
    assert loaded.stdout.strip() == "[]", loaded
    assert set(lcons.api.__all__) >= {"run", "sweep", "open_trace", "load_sweep", "LconsError"}
    assert {"run", "sweep", "open_trace", "load_sweep", "LconsError"} <= set(dir(lcons))
    with pytest.raises(AttributeError):
        lcons.no_such_name  # noqa: B018


@pytest.mark.parametrize("call, message", [
    (lambda: lcons.run(5), "scenario: a file's path or a mapping of its keys, got int"),
    (lambda: lcons.run(OBJ2, set="controller.Kp=2"), "set: a mapping of key paths to values"),
    (lambda: lcons.sweep(ROOT / "configs" / "sweeps" / "gains-obj2.yaml", max_members=0), "max_members: a positive count"),
    (lambda: lcons.sweep(ROOT / "configs" / "sweeps" / "gains-obj2.yaml", max_members=5, dry_run=True),
     "gains-obj2.yaml:"),
])
def test_wrong_arguments_are_lcons_errors(call, message):
    with pytest.raises(lcons.LconsError) as caught:
        call()
    assert str(caught.value).startswith(message) or message in str(caught.value), caught.value


def test_load_sweep_and_lcons_plot_refuse_a_broken_sweep_directory_in_the_same_line(tmp_path):
    (tmp_path / "results").mkdir()
    pd.DataFrame({"member": [0]}).to_parquet(tmp_path / "results" / "part-000000000-00000000.parquet")
    (tmp_path / "sweep.yaml").write_text("sweep: {name: s\n")  # a YAML error
    with pytest.raises(lcons.LconsError, match=r"sweep\.yaml: not a sweep record \(") as caught:
        lcons.load_sweep(tmp_path)
    result = runner.invoke(app, ["plot", str(tmp_path)])
    assert result.exit_code == 2 and result.stderr.strip() == str(caught.value)
    (tmp_path / "sweep.yaml").write_text("sweep: {name: s}\nmembers: 1\n")
    (tmp_path / "results" / "part-000000000-00000000.parquet").write_bytes(b"PAR1 not really")
    with pytest.raises(lcons.LconsError, match=r"results: cannot read the result rows \("):
        lcons.load_sweep(tmp_path)
