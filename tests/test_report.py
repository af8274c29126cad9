"""lcons report: one self-contained HTML page of a run or a sweep, opened in a real headless browser.

Runs and sweeps are real (short runs of the shipped configs, small sweeps run in-process). The
browser (Debian's chromium and chromium-driver, through selenium) loads every page with the network
emulated offline and checks that every figure is drawn, that nothing is logged as an error, that a
legend click hides an agent in every panel and that the sweep table sorts, filters and pages; when
the browser is missing these tests skip, except in CI (``CI`` set), where they fail.
"""

from __future__ import annotations

import base64
import html
import html.parser
import http.server
import json
import os
import re
import shutil
import threading
from pathlib import Path

import h5py
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import pytest
import yaml

from lcons.plot.figures import FIGURES
from lcons.plot.sweep import read_sweep_results
from lcons.report import ReportError, ReportWriteError, default_output, write_report
from lcons.report.page import PAGE_SIZES, plain, write_atomically
from lcons.report.trace import MAX_POINTS, decimate
from lcons.runner import run
from lcons.scenario import load_scenario
from lcons.sweep import load_plan
from lcons.sweep.members import run_members
from lcons.sweep.results import SweepDirectory
from lcons.trace import read_trace

ROOT = Path(__file__).resolve().parent.parent
SCRIPT = "<script>alert(1)</script>"

#: the runs reported on: config and overrides (obj2's description carries markup that must come out escaped)
RUNS = {
    "obj2": ("obj2", ["integrator.t_final=2", f"description={SCRIPT} & more"]),
    "obj3": ("obj3", ["integrator.t_final=0.5"]),
    "se3-obj2": ("se3-obj2", ["integrator.t_final=1"]),
    "switching-obj2": ("switching-obj2", ["integrator.t_final=5"]),
}
#: twenty bodies recorded at every step: more agents than a figure draws, more records than it shows
MANY = """\
name: many
group: SO3
objective: 1
agents:
  count: 20
  inertia: [0.23, 0.28, 0.35]
  initial: {random: {seed: 3, max_angle_deg: 90}}
graph: {kind: path}
controller: {Kp: 1.0, KD: 2.0}
integrator: {method: rkmk4, dt: 1.0e-2, t_final: 20.0}
output: {every: 1}
"""
_BASE = ROOT / "configs" / "obj1.yaml"
#: sweeps: two numeric axes with Monte Carlo and kept traces (a heatmap), a law compared (lines), one axis (out of order)
SWEEPS = {
    "heatmap": f"""\
name: heat
description: {SCRIPT} and more
base: {_BASE}
set: {{integrator.t_final: 3, output.every: 50}}
keep_traces: true
grid:
  controller.Kp: [1, 4]
  controller.KD: [1, 3]
monte_carlo: {{count: 2, seed: 0, initial: {{distribution: haar, max_angle_deg: 60}}}}
converged: {{disagreement_deg: 5}}
""",
    "laws": f"""\
name: laws
base: {_BASE}
set: {{integrator.t_final: 3, output.every: 50}}
grid:
  controller.law: [paper, chordal]
  monte_carlo.initial.max_angle_deg: [30, 90, 150]
monte_carlo: {{count: 3, seed: 0, initial: {{distribution: haar}}}}
converged: {{disagreement_deg: 5}}
""",
    "axis": f"""\
name: gains
base: {_BASE}
set: {{integrator.t_final: 3, output.every: 50}}
grid:
  controller.Kp: [4, 1, 2]
converged: {{disagreement_deg: 5}}
""",
}
#: rows of the synthetic large sweep: its real rows repeated (not a multiple of the page, so the last page is short)
BIG = 10_037


def _run(directory: Path, config: str, overrides: list[str]) -> Path:
    built = load_scenario(config, overrides)
    summary = run(built, directory, str(config))
    return summary.trace


def _sweep(directory: Path, text: str) -> Path:
    """Run a sweep's members in this process (no Dask) into ``directory/out``, as ``lcons sweep`` lays it out."""
    path = directory / "sweep.yaml"
    path.write_text(text)
    plan = load_plan(path)
    out = SweepDirectory(directory / "out", plan)
    try:
        out.write_part(run_members(plan, list(range(len(plan))), str(out.traces) if plan.spec.keep_traces else None))
    finally:
        out.close()
    return directory / "out"


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    """``made(name)``: (the run's or sweep's path, its report), made once per module."""
    cache: dict[str, tuple[Path, Path]] = {}

    def make(name: str) -> tuple[Path, Path]:
        if name not in cache:
            where = tmp_path_factory.mktemp(name)
            if name in RUNS:
                config, overrides = RUNS[name]
                source = _run(where / "run", ROOT / "configs" / f"{config}.yaml", overrides).parent
            elif name == "many":
                (where / "many.yaml").write_text(MANY)
                source = _run(where / "run", where / "many.yaml", [])
            elif name == "big":
                source = _big_sweep(made_sweep=make("heatmap")[0], directory=where / "out")
            else:
                source = _sweep(where, SWEEPS[name])
            cache[name] = source, write_report(source)
        return cache[name]

    return make


def _big_sweep(made_sweep: Path, directory: Path) -> Path:
    """A sweep directory of BIG rows: a real sweep's rows repeated, renumbered as members; one failed
    member's message holds markup (a failure row carries the exception's text, whatever it says)."""
    table, record = read_sweep_results(made_sweep)
    big = table.iloc[np.arange(BIG) % len(table)].reset_index(drop=True).assign(member=np.arange(BIG))
    big.loc[7, ["status", "message"]] = ["failed", f"RuntimeError: </script>{SCRIPT}"]
    (directory / "results").mkdir(parents=True)
    big.to_parquet(directory / "results" / "part-000000000-00000000.parquet")
    (directory / "sweep.yaml").write_text(yaml.safe_dump({**record, "members": BIG}, sort_keys=False))
    return directory


# -- reading pages without a browser ---------------------------------------------------------------------


class _Tags(html.parser.HTMLParser):
    """Every start tag with its attributes, and the text of every <script>, by id (or class)."""

    def __init__(self):
        super().__init__()
        self.tags: list[tuple[str, dict]] = []
        self.scripts: list[tuple[dict, str]] = []
        self._open: dict | None = None

    def handle_starttag(self, tag, attrs):
        self.tags.append((tag, dict(attrs)))
        if tag == "script":
            self._open = dict(attrs)
            self.scripts.append((self._open, ""))

    def handle_data(self, data):
        if self._open is not None:
            attrs, text = self.scripts[-1]
            self.scripts[-1] = (attrs, text + data)

    def handle_endtag(self, tag):
        if tag == "script":
            self._open = None


def parse(page: Path) -> _Tags:
    tags = _Tags()
    tags.feed(page.read_text(encoding="utf-8"))
    return tags


def _strict(text: str):
    """JSON as a browser's JSON.parse reads it: NaN or Infinity are errors."""
    def refuse(name):
        raise ValueError(f"{name} in JSON")

    return json.loads(text, parse_constant=refuse)


def figure_specs(page: Path) -> list[dict]:
    tags = parse(page)
    return [_strict(text) for attrs, text in tags.scripts if attrs.get("id", "").endswith("-spec")]


def _array(value) -> np.ndarray:
    """A plotly array as the page holds it: a typed base64 block, or a list."""
    if isinstance(value, dict):
        return np.frombuffer(base64.b64decode(value["bdata"]), dtype=np.dtype(value["dtype"]))
    return np.asarray(value, dtype=float)


def table_rows(page: Path) -> tuple[dict, list[list], dict]:
    """The sortable table's columns, rows and element attributes."""
    tags = parse(page)
    box = next(attrs for tag, attrs in tags.tags if "lcons-table" in attrs.get("class", ""))
    meta = next(_strict(text) for attrs, text in tags.scripts if attrs.get("class") == "meta")
    rows = next(_strict(text) for attrs, text in tags.scripts if attrs.get("class") == "data")
    return meta, rows, box


# -- fast: the pieces -------------------------------------------------------------------------------------


def test_decimation_keeps_the_last_record_with_the_finest_stride_under_the_limit():
    assert decimate(10001).note == "every 6th of 10001 records shown (and the last)"  # every 5th would be 2001
    assert decimate(MAX_POINTS).note == f"all {MAX_POINTS} records shown"
    assert decimate(1).index.tolist() == [0]
    for total in range(2, 3000, 7):
        for limit in (2, 3, 50, 1000):
            d = decimate(total, limit)
            steps = np.diff(d.index)
            assert len(d.index) <= limit and d.index[0] == 0 and d.index[-1] == total - 1, (total, limit)
            assert np.all(steps[:-1] == d.stride) and 0 < steps[-1] <= d.stride, (total, limit)
            if d.stride > 1:  # the finest stride: one finer would show too many
                finer = np.arange(0, total, d.stride - 1)
                assert len(finer) + (finer[-1] != total - 1) > limit, (total, limit)


def test_figure_labels_become_plotly_text_and_other_text_is_escaped():
    assert plain("$\\omega_1$ [deg/s]") == "\u03c9<sub>1</sub> [deg/s]"
    assert plain("$K_p$") == "K<sub>p</sub>" and plain("$\\|Mv' - b\\|$") == "\u2016Mv' - b\u2016"
    assert plain("$\\sum V_2$ & <b>") == "\u03a3 V<sub>2</sub> &amp; &lt;b&gt;"
    assert plain("a <script>") == "a &lt;script&gt;"


def test_a_page_is_written_whole_or_not_at_all(tmp_path):
    page = tmp_path / "report.html"
    page.write_text("old")
    with pytest.raises(UnicodeEncodeError):
        write_atomically(page, "x" * 100_000 + "\ud800")  # fails half-way: a lone surrogate has no UTF-8
    assert page.read_text() == "old" and sorted(p.name for p in tmp_path.iterdir()) == ["report.html"]
    write_atomically(page, "new")
    assert page.read_text() == "new" and sorted(p.name for p in tmp_path.iterdir()) == ["report.html"]


def _not_hdf5(path: Path) -> str:
    path.write_text("name: a scenario, not a trace\n")
    return f"{path}: not an lcons trace: not an HDF5 file"


def _hdf5_not_a_trace(path: Path) -> str:
    with h5py.File(path, "w") as f:
        f["x"] = [1.0]
    return f"{path}: not an lcons trace: "


def _truncated(path: Path) -> str:
    with h5py.File(path, "w") as f:
        f["x"] = np.arange(10_000.0)
    os.truncate(path, 4000)  # an HDF5 signature, then nothing readable
    return f"{path}: not a readable HDF5 trace (Unable to"


def _sweep_without_rows(path: Path) -> str:
    (path / "results").mkdir(parents=True)
    (path / "sweep.yaml").write_text(yaml.safe_dump({"sweep": {"name": "s"}, "members": 3}))
    return f"{path}: no result rows yet; run or resume the sweep first"


def _sweep_of_no_rows(path: Path) -> str:
    _sweep_without_rows(path)
    pd.DataFrame({"member": pd.Series([], dtype="int64")}).to_parquet(path / "results" / "part-000000000-00000000.parquet")
    return f"{path}: no result rows yet; run or resume the sweep first"


def _not_a_sweep_record(path: Path) -> str:
    (path / "results").mkdir(parents=True)
    (path / "results" / "part-000000000-00000000.parquet").write_bytes(b"")
    (path / "sweep.yaml").write_text("just: [a list\n")
    return f"{path / 'sweep.yaml'}: not a sweep record ("


def _edited_record(sweep: dict, members=3, what=""):
    """A sweep directory with one real-looking row whose record was edited by hand."""
    def make(path: Path) -> str:
        (path / "results").mkdir(parents=True)
        pd.DataFrame({"member": [0], "status": ["completed"]}).to_parquet(path / "results" / "part-000000000-00000000.parquet")
        (path / "sweep.yaml").write_text(yaml.safe_dump({"sweep": {"name": "s", **sweep}, "members": members}))
        return f"{path / 'sweep.yaml'}: not a sweep record ({what})"
    return make


@pytest.mark.parametrize("make, name", [
    (_edited_record({"converged": {"disagreement_deg": "x"}}, what="sweep.converged holds a value that is not a number"),
     "criterion"),
    (_edited_record({"monte_carlo": {"initial": [1]}}, what="sweep.monte_carlo.initial is not a mapping"), "initial"),
    (_edited_record({"grid": [1, 2]}, what="sweep.grid is not a mapping"), "grid"),
    (_edited_record({}, members="lots", what="members is not a count"), "members"),
    (lambda p: f"{p}: no such file or directory", "missing"),
    (lambda p: p.mkdir() or f"{p}: neither a run directory (no trace.h5) nor a sweep directory (no sweep.yaml)", "empty"),
    (_not_hdf5, "notes.yaml"),
    (_hdf5_not_a_trace, "data.h5"),
    (_truncated, "cut.h5"),
    (_sweep_without_rows, "sweep"),
    (_sweep_of_no_rows, "empty-part"),
    (_not_a_sweep_record, "broken"),
])
def test_what_is_not_a_run_or_a_sweep_is_one_line_and_nothing_is_written(tmp_path, make, name):
    path = tmp_path / name
    expected = make(path)
    with pytest.raises(ReportError) as error:
        write_report(path)
    message = str(error.value)
    assert not isinstance(error.value, ReportWriteError)
    assert "\n" not in message and message.startswith(expected), message
    assert not list(tmp_path.rglob("*.html")) and not list(tmp_path.rglob(".*.tmp"))
    with pytest.raises(ReportError):  # and a directory for the page is made only when there is a page
        write_report(path, tmp_path / "new" / "sub" / "r.html")
    assert not (tmp_path / "new").exists()


# -- slow: pages of real runs and sweeps, read as text ------------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize("name", list(RUNS))
def test_a_run_report_is_one_self_contained_page_of_every_section(made, name):
    source, page = made(name)
    assert page == source / "report.html" == default_output(source)
    text = page.read_text(encoding="utf-8")
    tags = parse(page)
    trace = read_trace(source / "trace.h5")
    # offline: plotly.js inline exactly once, no script or stylesheet from anywhere else, images inline
    assert text.count("plotly.js v") == 1 and all("src" not in attrs for tag, attrs in tags.tags if tag == "script")
    urls = [attrs.get(a, "") for tag, attrs in tags.tags if tag in ("script", "link", "img", "iframe") for a in ("src", "href")]
    assert not [u for u in urls if re.match(r"\s*(https?:)?//", u)], urls
    assert all(attrs["src"].startswith("data:image/png;base64,") for tag, attrs in tags.tags if tag == "img")
    # the record: what was run, by what, when, how it ended
    for key in ("name", "law", "group", "objective", "lcons_version", "git_commit", "started_utc", "status", "message",
                "numpy_version"):
        assert f"<td>{trace.attrs[key]}</td>" in text, key
    # every static figure lcons plot draws, and the interactive ones: elements, velocities, inputs, metrics, graph
    static = 0
    for make in FIGURES.values():
        fig = make(trace)
        static += fig is not None
        plt.close(fig)
    assert sum(tag == "img" for tag, _ in tags.tags) == static
    specs = figure_specs(page)
    views = sum(k in trace for k in ("agents/euler_deg", "agents/heading_deg", "agents/position"))
    assert len(specs) == views + 4
    titles = [s["layout"]["title"]["text"] for s in specs]
    assert titles[views:] == ["Body angular velocities" if trace.units["agents/v"] == "rad/s" else "Body velocities",
                              "Control torques" if trace.units["agents/u"] == "N m" else "Control forces and torques",
                              "Disagreement and Lyapunov function", titles[-1]]
    assert titles[-1].startswith("Union graph" if "graph/schedule/links" in trace else "Communication graph")
    # one trace per agent per panel, each agent one legend group shown once
    n, m = trace["agents/v"].shape[1:]
    velocity = specs[views]["data"]
    agents = [d for d in velocity if d["legendgroup"].startswith("agent")]
    assert len(agents) == n * m and sum(d["showlegend"] for d in agents) == n
    assert {d["legendgroup"] for d in agents} == {f"agent {i + 1}" for i in range(n)}
    # rad/s shown in deg/s, as the static figure
    first = next(d for d in velocity if d["legendgroup"] == "agent 1")
    v = np.asarray(trace["agents/v"])[:, 0, 0]
    factor = np.rad2deg(1.0) if trace.component_units.get("agents/v", ["rad/s"])[0] == "rad/s" else 1.0
    np.testing.assert_allclose(_array(first["y"]), v * factor, rtol=1e-6, atol=1e-6 * np.abs(v * factor).max())
    # log axes for the metrics; the scenario as run, in a <pre>
    metrics = specs[views + 2]["layout"]
    assert metrics["yaxis"]["type"] == metrics["yaxis2"]["type"] == "log"
    assert [html.unescape(p) for p in re.findall(r"<pre>(.*?)</pre>", text, re.S)] == [trace.attrs["config"]]
    nodes = next(d for d in specs[-1]["data"] if d["name"] == "nodes")["text"]
    assert nodes == [str(i + 1) for i in range(n)] + (["r"] if "reference/g" in trace else [])
    assert any(d["name"] == "reference" for d in specs[0]["data"]) == ("reference/g" in trace)
    if "graph/schedule/switch_times" in trace:  # the switches marked in every panel of the time series
        panels = len({d["yaxis"] for d in specs[0]["data"]})
        assert len(specs[0]["layout"]["shapes"]) == len(trace["graph/schedule/switch_times"]) * panels > 0


@pytest.mark.slow
def test_text_from_files_is_escaped(made):
    for name in ("obj2", "heatmap"):
        text = made(name)[1].read_text(encoding="utf-8")
        assert SCRIPT not in text and "alert(1)" in text
        assert text.count("&lt;script&gt;alert(1)&lt;/script&gt;") >= 2, name  # the description and the file shown


@pytest.mark.slow
def test_a_long_run_of_many_agents_says_what_its_figures_leave_out(made):
    source, page = made("many")
    text = page.read_text(encoding="utf-8")
    assert "every 2nd of 2001 records shown (and the last)" in text
    assert "first 12 of 20 agents drawn" in text
    velocity = figure_specs(page)[1]["data"]
    assert {d["legendgroup"] for d in velocity} == {f"agent {i + 1}" for i in range(12)}
    t = read_trace(source)["time"]
    shown = _array(velocity[0]["x"])
    assert len(shown) == 1001 and shown[-1] == np.float32(t[-1]) and len(t) == 2001


@pytest.mark.slow
@pytest.mark.parametrize("name, kind", [("heatmap", "heatmap"), ("laws", "scatter"), ("axis", "scatter")])
def test_a_sweep_report_draws_what_lcons_plot_draws_for_its_axes(made, name, kind):
    source, page = made(name)
    assert page == source / "report.html"
    table, record = read_sweep_results(source)
    specs = figure_specs(page)
    assert len(specs) == 1 and {d["type"] for d in specs[0]["data"]} == {kind}
    monte_carlo = record["sweep"].get("monte_carlo") is not None
    tags = parse(page)
    assert sum(tag == "img" for tag, _ in tags.tags) == 1 + monte_carlo  # lcons plot's figure, and the spread's
    data = specs[0]["data"]
    if name == "heatmap":  # fraction converged and median settle time over Kp (up) x KD (across)
        assert [d["x"] for d in data] == [["1", "3"]] * 2 and [d["y"] for d in data] == [["1", "4"]] * 2
        fractions = table.groupby(["controller.Kp", "controller.KD"])["converged"].mean().to_numpy()
        np.testing.assert_allclose(_array(data[0]["z"]), fractions)
        assert specs[0]["layout"]["xaxis"]["title"]["text"] == "K<sub>D</sub>"
        assert "K<sub>D</sub> across, K<sub>p</sub> up" in page.read_text()  # the caption in words, escaped once
    elif name == "laws":  # one legend entry per law, a line in each panel, against the numeric axis in words
        assert [d["name"] for d in data if d["showlegend"]] == ["paper (CDC 2025)", "chordal (Sarlette et al. 2009)"]
        scales = {specs[0]["layout"][f"xaxis{k or ''}"].get("type") for k in ("", 2, 3)}
        assert scales == {"linear"}  # one scale for the panels that share the axis, as the static figure's
        assert len(data) == 2 * 3 and specs[0]["layout"]["xaxis3"]["title"]["text"] == "maximum initial angle [deg]"
    else:
        np.testing.assert_allclose(_array(data[0]["x"]), [1, 2, 4])
        np.testing.assert_allclose(np.nan_to_num(_array(data[0]["y"]), nan=-1),
                                   np.nan_to_num(table.sort_values("controller.Kp")["settle_time_s"], nan=-1), rtol=1e-12)
    meta, rows, box = table_rows(page)
    assert int(box["data-rows"]) == len(rows) == len(table)
    assert meta["columns"][:len(table.columns)] == list(table.columns)
    assert [r[0] for r in rows] == table["member"].tolist()


@pytest.mark.slow
def test_a_big_sweeps_rows_are_json_the_page_renders_a_page_at_a_time(made):
    source, page = made("big")
    meta, rows, box = table_rows(page)
    assert int(box["data-rows"]) == len(rows) == BIG and int(box["data-page"]) == PAGE_SIZES[0]
    table, _ = read_sweep_results(source)
    column = meta["columns"].index("final_disagreement_deg")
    np.testing.assert_allclose([r[column] for r in rows], table["final_disagreement_deg"], rtol=1e-6)
    assert rows[7][meta["columns"].index("message")] == f"RuntimeError: </script>{SCRIPT}"
    assert SCRIPT not in page.read_text(encoding="utf-8")
    plotly_js = 5_000_000
    assert page.stat().st_size < plotly_js + 300 * BIG, page.stat().st_size  # the rows, not 10^4 HTML rows of 27 cells


@pytest.mark.slow
def test_an_output_that_cannot_be_written_is_one_line_and_leaves_nothing(made, tmp_path, monkeypatch):
    import lcons.report.trace

    source, _ = made("obj2")
    blocker = tmp_path / "file"
    blocker.write_text("")
    (tmp_path / "dir.html").mkdir()
    with monkeypatch.context() as m:  # refused before the page is made: its figures take seconds
        m.setattr(lcons.report.trace, "add_run", lambda page, trace: pytest.fail("the page was made"))
        for output in (blocker / "report.html", tmp_path / "dir.html"):
            with pytest.raises(ReportWriteError) as error:
                write_report(source, output)
            assert str(error.value).startswith(f"{output}: cannot write the report: ") and "\n" not in str(error.value)

    def full(src, dst):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "replace", full)  # the page fails as it is placed: nothing is left, not even the hidden file
    with pytest.raises(ReportWriteError, match=f"^{re.escape(str(tmp_path / 'r.html'))}: cannot write the report: No space left"):
        write_report(source, tmp_path / "r.html")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["dir.html", "file"] and not any((tmp_path / "dir.html").iterdir())


# -- slow: in a headless browser, offline -----------------------------------------------------------------------

CHROMIUM, CHROMEDRIVER = "/usr/bin/chromium", "/usr/bin/chromedriver"
_INSTALL = "apt-get install chromium chromium-driver (Debian's packages), pip install selenium (the test extra)"


def _no_browser(why: str):
    if os.environ.get("CI"):  # CI installs the browser (.ci/run): without it the reports were not checked
        pytest.fail(f"{why}: {_INSTALL}")
    pytest.skip(f"{why}: {_INSTALL}")


@pytest.fixture(scope="module")
def browser():
    """One headless Chromium for the module, its network emulated offline for every page it loads."""
    try:
        from selenium import webdriver
        from selenium.common.exceptions import WebDriverException
    except ImportError:
        _no_browser("selenium is not installed")
    binary = CHROMIUM if Path(CHROMIUM).exists() else shutil.which("chromium")
    driver_path = CHROMEDRIVER if Path(CHROMEDRIVER).exists() else shutil.which("chromedriver")
    if binary is None or driver_path is None:
        _no_browser("no chromium or chromedriver")
    opts = webdriver.ChromeOptions()
    opts.binary_location = binary
    for arg in ("--headless=new", "--no-sandbox", "--disable-dev-shm-usage", "--window-size=1280,1000"):
        opts.add_argument(arg)
    opts.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    try:
        driver = webdriver.Chrome(options=opts, service=webdriver.ChromeService(executable_path=driver_path))
    except WebDriverException as exc:
        _no_browser(f"chromium did not start ({exc.msg})")
    try:
        driver.set_page_load_timeout(60)
        driver.execute_cdp_cmd("Network.enable", {})
        driver.execute_cdp_cmd("Network.emulateNetworkConditions",
                               {"offline": True, "latency": 0, "downloadThroughput": -1, "uploadThroughput": -1})
        yield driver
    finally:
        driver.quit()


def open_page(driver, page: Path) -> list[dict]:
    """Load ``page``; fail on any error the browser logs; return what every figure drew."""
    from selenium.webdriver.support.ui import WebDriverWait

    driver.get_log("browser")  # what earlier pages logged
    driver.get(page.as_uri())
    WebDriverWait(driver, 30).until(lambda d: d.execute_script("return document.readyState") == "complete")
    severe = [e for e in driver.get_log("browser") if e["level"] == "SEVERE"]
    assert severe == [], severe
    return driver.execute_script("""
        return [...document.querySelectorAll('.lcons-plot')].map(div => ({
            id: div.id, plotly: div.classList.contains('js-plotly-plot'), svg: div.querySelectorAll('svg.main-svg').length,
            traces: (div.data || []).length,
            scatter: div.querySelectorAll('.scatterlayer .trace').length,
            heatmap: div.querySelectorAll('.heatmaplayer .hm').length,
            lines: [...div.querySelectorAll('.scatterlayer .trace path.js-line')]
                .filter(p => (p.getAttribute('d') || '').length > 1).length,
            marks: div.querySelectorAll('.scatterlayer .trace .point, .heatmaplayer .hm image').length}));""")


def assert_drawn(figures: list[dict], specs: list[dict]):
    """Every figure drawn: a plotly div with an SVG, each trace of its spec in its layer, some line or mark drawn."""
    assert len(figures) == len(specs), figures
    for f, spec in zip(figures, specs):
        kinds = [d["type"] for d in spec["data"]]
        assert f["plotly"] and f["svg"] > 0 and f["traces"] == len(kinds), f
        assert (f["scatter"], f["heatmap"]) == (kinds.count("scatter"), kinds.count("heatmap")), (f, kinds)
        assert f["lines"] + f["marks"] > 0, f


@pytest.mark.slow
@pytest.mark.parametrize("name", list(RUNS) + ["heatmap", "laws"])
def test_every_figure_of_a_report_is_drawn_offline_without_errors(made, browser, name):
    _, page = made(name)
    assert_drawn(open_page(browser, page), figure_specs(page))


@pytest.mark.slow
def test_the_browser_is_offline(browser, tmp_path):
    """The pages of these tests are loaded offline: a server that answers online is not reached."""
    hits = []

    class Handler(http.server.BaseHTTPRequestHandler):
        def do_GET(self):
            hits.append(self.path)
            self.send_response(200)
            self.end_headers()

        def log_message(self, *args):
            pass

    server = http.server.HTTPServer(("127.0.0.1", 0), Handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        (tmp_path / "blank.html").write_text("<!DOCTYPE html><title>blank</title>")
        browser.get((tmp_path / "blank.html").as_uri())  # a file's origin, as a report's
        browser.set_script_timeout(20)
        url = f"http://127.0.0.1:{server.server_port}/probe"
        fetch = "const done = arguments[arguments.length - 1]; fetch(arguments[0], {mode: 'no-cors'})" \
                ".then(() => done('reached'), e => done(String(e)));"
        assert browser.execute_async_script(fetch, url) != "reached" and hits == []
        browser.execute_cdp_cmd("Network.emulateNetworkConditions",
                                {"offline": False, "latency": 0, "downloadThroughput": -1, "uploadThroughput": -1})
        try:  # the probe itself works: online, the same fetch reaches the server
            assert browser.execute_async_script(fetch, url) == "reached" and hits == ["/probe"]
        finally:
            browser.execute_cdp_cmd("Network.emulateNetworkConditions",
                                    {"offline": True, "latency": 0, "downloadThroughput": -1, "uploadThroughput": -1})
    finally:
        server.shutdown()
        server.server_close()
        browser.get_log("browser")  # the refused fetch was logged: not the next page's error


@pytest.mark.slow
def test_a_legend_click_hides_an_agent_in_every_panel(made, browser):
    from selenium.webdriver.support.ui import WebDriverWait

    source, page = made("obj2")
    open_page(browser, page)
    velocity = browser.find_element("id", "figure-2")
    entries = velocity.find_elements("css selector", ".legend .traces")
    names = [e.find_element("css selector", ".legendtext").text for e in entries]
    assert names == ["agent 1", "agent 2", "agent 3", "agent 4"]
    browser.execute_script("arguments[0].scrollIntoView({block: 'center'})", velocity)
    entries[1].find_element("css selector", ".legendtoggle").click()
    visible = "return document.getElementById('figure-2').data.map(d => [d.legendgroup, d.visible === 'legendonly'])"
    WebDriverWait(browser, 5).until(lambda d: any(hidden for _, hidden in d.execute_script(visible)))
    state = browser.execute_script(visible)
    assert [group for group, hidden in state if hidden] == ["agent 2"] * 3  # its line in each of the three panels
    assert len(state) == 4 * 3


def _column(browser, table_id: str, index: int) -> list[str]:
    cells = f"[...document.querySelectorAll('#{table_id} tbody tr')].map(r => r.cells[{index}].textContent)"
    return browser.execute_script(f"return {cells}")


def _header(browser, table_id: str, index: int):
    return browser.find_element("css selector", f"#{table_id} thead th:nth-child({index + 1})")


def _sorted_by(browser, table_id: str, index: int) -> list[float]:
    """Click a header (in the page: one round trip, not a selenium call per cell) and read that column back."""
    cells = browser.execute_script(f"""document.querySelector('#{table_id} thead th:nth-child({index + 1})').click();
        return [...document.querySelectorAll('#{table_id} tbody tr')].map(r => r.cells[{index}].textContent)""")
    return [float(v) if v else np.nan for v in cells]


@pytest.mark.slow
def test_the_sweep_table_sorts_filters_and_links_kept_traces_in_a_browser(made, browser):
    source, page = made("heatmap")
    open_page(browser, page)
    table, _ = read_sweep_results(source)
    meta, _, _ = table_rows(page)
    assert len(_column(browser, "table-1", 0)) == len(table) == 8  # every row, on one page
    _header(browser, "table-1", 0).click()  # a user's click: ascending (as the rows came)
    _header(browser, "table-1", 0).click()
    assert [int(v) for v in _column(browser, "table-1", 0)] == table["member"].tolist()[::-1]
    for column, (name, kind) in enumerate(zip(meta["columns"], meta["kinds"])):  # numbers by value: 0.5 > 0.25, 1e-05 < 0.001
        if kind != "number":
            continue
        ascending = _sorted_by(browser, "table-1", column)
        np.testing.assert_allclose(ascending, np.sort(table[name].to_numpy(dtype=float)), rtol=1e-5, err_msg=name)
        descending = _sorted_by(browser, "table-1", column)  # again: descending, blanks still last
        finite = np.isfinite(ascending)
        np.testing.assert_allclose(descending, np.r_[np.asarray(ascending)[finite][::-1], [np.nan] * (~finite).sum()],
                                   rtol=1e-5, err_msg=name)
    seed = str(table["seed"].iloc[0])
    box = browser.find_element("css selector", "#table-1 .filter")
    box.send_keys(f"{seed} Completed")  # every word, in any cell, any case
    members = [int(v) for v in _column(browser, "table-1", 0)]
    assert sorted(members) == table.loc[table["seed"].astype(str) == seed, "member"].tolist() and len(members) == 4
    status = browser.find_element("css selector", "#table-1 .status").text
    assert status == f"rows 1\u20134 of 4 (filtered from {len(table)})"
    links = browser.execute_script("return [...document.querySelectorAll('#table-1 tbody a')].map(a => a.href)")
    assert len(links) == 4 and all(Path(re.sub("^file://", "", link)).is_file() for link in links)
    assert {Path(re.sub("^file://", "", link)).parent.name for link in links} == {f"member-{m:07d}" for m in members}


@pytest.mark.slow
def test_a_big_sweep_table_pages_sorts_and_filters_in_a_browser(made, browser):
    source, page = made("big")
    assert_drawn(open_page(browser, page), figure_specs(page))
    table, _ = read_sweep_results(source)
    pages = -(-BIG // PAGE_SIZES[0])
    status = browser.find_element("css selector", "#table-1 .status")
    assert len(_column(browser, "table-1", 0)) == PAGE_SIZES[0] and status.text == f"rows 1\u2013100 of {BIG}, page 1 of {pages}"
    _header(browser, "table-1", 0).click()
    _header(browser, "table-1", 0).click()  # member, descending: the last members first
    assert [int(v) for v in _column(browser, "table-1", 0)] == list(range(BIG - 1, BIG - 101, -1))
    browser.find_element("css selector", "#table-1 .next").click()
    assert _column(browser, "table-1", 0)[0] == str(BIG - 101) and status.text.endswith(f"page 2 of {pages}")
    seed = str(table["seed"].iloc[0])
    box = browser.find_element("css selector", "#table-1 .filter")
    box.send_keys(seed)
    expected = int((table["seed"].astype(str) == seed).sum())
    assert status.text.startswith(f"rows 1\u2013100 of {expected} (filtered from {BIG})")
    box.clear()
    box.send_keys("runtimeerror ALERT(1)")  # any case; the message with markup is text in its cell
    message = _column(browser, "table-1", table_rows(page)[0]["columns"].index("message"))
    assert status.text == f"rows 1\u20131 of 1 (filtered from {BIG})" and message == [f"RuntimeError: </script>{SCRIPT}"]


def test_values_past_float32_are_gaps_not_infinities():
    import warnings

    from lcons.report.page import finite32

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # numpy's overflow warning would be a failure
        shown = finite32([1e300, -1e300, np.inf, np.nan, 1.5, 3e38])
    assert shown.dtype == np.float32 and np.isnan(shown[:4]).all()
    assert shown[4] == 1.5 and np.isclose(shown[5], 3e38, rtol=1e-7)
