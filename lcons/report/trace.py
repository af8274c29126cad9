"""A run's sections of a report: its record, interactive time series and graph, its scenario and its static figures.

Series are decimated by a uniform stride to at most MAX_POINTS records (the last always kept) and
drawn for at most lcons.plot.figures.MAX_LINES agents, one legend entry per agent for all panels;
the page says what it left out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import matplotlib.pyplot as plt
import numpy as np
import plotly.graph_objects as go
import yaml
from plotly.subplots import make_subplots

from ..plot.figures import (
    FIGURES,
    MAX_GRAPH_NODES,
    MAX_LINES,
    MAX_SWITCH_LINES,
    STYLE,
    _component_units,
    _group,
    _twist_panels,
    _up_fraction,
    graph_layout,
)
from ..trace import Trace
from ..trace.variables import BY_PATH
from .page import COLORS, Page, escape, finite, finite32, key_value_table, plain, png_image, positive, preformatted

#: the most records a series of the page shows (a uniform stride over the run, plus its last record)
MAX_POINTS = 2000

#: the run record's attributes, in the order and the words the page shows them; others follow by name
RECORD = (
    ("name", "scenario"), ("scenario_file", "scenario file"), ("law", "law"), ("group", "group"),
    ("objective", "objective"), ("theorem", "theorem"), ("integrator", "integrator"), ("dt", "time step [s]"),
    ("adaptive", "adaptive"), ("backend", "backend"), ("status", "status"), ("message", "message"),
    ("started_utc", "started"), ("finished_utc", "finished"), ("wall_time_s", "wall time [s]"), ("n_records", "records"),
    ("lcons_version", "lcons"), ("git_commit", "git commit"), ("python_version", "Python"), ("numpy_version", "NumPy"),
    ("scipy_version", "SciPy"), ("h5py_version", "h5py"), ("numba_version", "Numba"), ("host", "host"),
)
#: attributes not shown in the record table (the scenario has a section of its own)
_NOT_IN_RECORD = {"config", "created"}


@dataclass(frozen=True)
class Decimation:
    """Which records a series shows: ``index`` into the run's ``total`` records, every ``stride``-th and the last."""

    index: np.ndarray
    total: int
    stride: int

    @property
    def note(self) -> str:
        if self.stride == 1:
            return f"all {self.total} records shown"
        return f"every {_ordinal(self.stride)} of {self.total} records shown (and the last)"


def _ordinal(k: int) -> str:
    suffix = "th" if 10 <= k % 100 <= 20 else {1: "st", 2: "nd", 3: "rd"}.get(k % 10, "th")
    return f"{k}{suffix}"


def decimate(total: int, limit: int = MAX_POINTS) -> Decimation:
    """The smallest uniform stride that shows at most ``limit`` of ``total`` records, the last included."""
    def count(stride: int) -> int:
        return -(-total // stride) + (1 if (total - 1) % stride else 0)

    stride = max(1, -(-total // max(limit - 1, 1)))
    while stride > 1 and count(stride - 1) <= limit:  # the estimate can be one too coarse
        stride -= 1
    while count(stride) > limit:
        stride += 1
    index = np.arange(0, total, stride)
    if index[-1] != total - 1:
        index = np.append(index, total - 1)
    return Decimation(index, total, stride)


# -- the record ---------------------------------------------------------------------------------------


def _description(trace: Trace) -> str:
    try:
        config = yaml.safe_load(str(trace.attrs.get("config", ""))) or {}
    except yaml.YAMLError:
        return ""
    return str(config.get("description", "")) if isinstance(config, dict) else ""


def record_rows(trace: Trace) -> list[tuple[str, object]]:
    """The run record as (words, value) rows: the known attributes in order, then the rest by name,
    and what the datasets say (agents, span, final disagreement)."""
    attrs = trace.attrs
    rows = [(words, attrs[key]) for key, words in RECORD if key in attrs]
    known = {key for key, _ in RECORD} | _NOT_IN_RECORD
    rows += [(key, attrs[key]) for key in sorted(attrs) if key not in known]
    t = np.asarray(trace["time"])
    d = float(trace["metrics/disagreement"][-1])
    angular = trace.units.get("metrics/disagreement") == "rad"
    rows += [("agents", trace["agents/v"].shape[1]), ("recorded span [s]", f"{t[0]:g} to {t[-1]:g}"),
             ("final disagreement" + (" [deg]" if angular else ""), math.degrees(d) if angular else d),
             ("trace file", str(trace.path))]
    return rows


# -- time series ----------------------------------------------------------------------------------------


def _agents_note(n: int) -> tuple[int, str]:
    shown = min(n, MAX_LINES)
    return shown, f"first {shown} of {n} agents drawn" if shown < n else f"{n} agents"


def _switches(trace: Trace) -> tuple[np.ndarray, str]:
    """A switching graph's switch times to mark, and what the caption says of them."""
    if "graph/schedule/switch_times" not in trace:
        return np.empty(0), ""
    switches = np.asarray(trace["graph/schedule/switch_times"], dtype=float)
    if switches.size > MAX_SWITCH_LINES:  # as the static figures: too many lines to read; the metrics show links up
        return np.empty(0), f"{switches.size} graph switches (not marked: see links up)"
    return switches, "dotted: graph switches" if switches.size else ""


def _panels(t: np.ndarray, data: np.ndarray, labels: list[str], units: list[str], title: str, caption: list[str],
            reference: np.ndarray | None = None, behind: np.ndarray | None = None, switches=()) -> tuple[go.Figure, str]:
    """One panel per component of ``data`` (records x agents x components, decimated and scaled),
    one line per agent, each agent one legend group (a click hides it in every panel)."""
    _, n, m = data.shape
    fig = make_subplots(rows=m, cols=1, shared_xaxes=True, vertical_spacing=min(0.06, 0.3 / m))
    # float32: the page shows 4 digits; it halves the largest part of the file
    t, data = finite32(t), finite32(data)
    for k in range(m):
        row = dict(row=k + 1, col=1)
        axis = f"{plain(labels[k])} [{plain(units[k])}]"
        hover = f"<br>t = %{{x:.4g}} s<br>%{{y:.4g}}<extra>{axis}</extra>"
        for i in range(n):
            color, group = COLORS[i % len(COLORS)], f"agent {i + 1}"
            if behind is not None:
                fig.add_trace(go.Scatter(x=t, y=finite32(behind[:, i, k]), mode="lines", legendgroup=group,
                                         showlegend=False, name=f"{group} commanded", opacity=0.7,
                                         line=dict(color=color, width=1, dash="dash"),
                                         hovertemplate=f"{group} commanded{hover}"), **row)
            fig.add_trace(go.Scatter(x=t, y=data[:, i, k], mode="lines", name=group, legendgroup=group, showlegend=k == 0,
                                     line=dict(color=color, width=1.5),
                                     hovertemplate=f"{group}{hover}"), **row)
        if reference is not None:
            fig.add_trace(go.Scatter(x=t, y=finite32(reference[:, k]), mode="lines", name="reference",
                                     legendgroup="reference", showlegend=k == 0, line=dict(color="black", width=1.5, dash="dash"),
                                     hovertemplate=f"reference{hover}"), **row)
        fig.update_yaxes(title_text=axis, **row)
    for s in switches:
        fig.add_vline(x=float(s), line=dict(color="#777", width=1, dash="dot"), row="all", col=1)
    fig.update_xaxes(title_text="time [s]", row=m, col=1)
    fig.update_layout(title=dict(text=plain(title)), height=110 + 170 * m,
                      legend=dict(orientation="h", yanchor="bottom", y=1.0, x=0, xanchor="left"), margin=dict(t=90))
    return fig, "; ".join(c for c in caption if c)


def _element_series(trace: Trace) -> list[tuple[str, str, list[str], list[str], np.ndarray | None]]:
    """The agents' elements to draw against time: (title, dataset or "positions", labels, units, reference)."""
    out = []
    if "agents/euler_deg" in trace:
        out.append((BY_PATH["agents/euler_deg"].label, "agents/euler_deg", ["$\\phi$", "$\\theta$", "$\\psi$"], ["deg"] * 3,
                    trace.datasets.get("reference/euler_deg")))
    if "agents/heading_deg" in trace:
        out.append((BY_PATH["agents/heading_deg"].label, "agents/heading_deg", ["heading"], ["deg"],
                    trace.datasets.get("reference/heading_deg")))
    if "agents/position" in trace:
        k = trace["agents/position"].shape[2]
        out.append((BY_PATH["agents/position"].label, "agents/position", ["$x$", "$y$", "$z$"][:k],
                    [trace.units.get("agents/position", "m")] * k, trace.datasets.get("reference/position")))
    if not out:
        group = _group(trace)
        if group is not None and group.parts.positions_are_coordinates:  # R^n: the element is a translation
            m = trace["agents/v"].shape[2]
            ref = np.asarray(trace["reference/g"])[..., :-1, -1] if "reference/g" in trace else None
            out.append((BY_PATH["agents/position"].label, "positions", [f"$x_{k + 1}$" for k in range(m)],
                        [trace.units.get("agents/g", "1")] * m, ref))
    return out


def series_figures(trace: Trace, dec: Decimation) -> list[tuple[go.Figure, str]]:
    """Elements (attitudes, headings, positions), velocities and inputs against time, each with its caption."""
    t = np.asarray(trace["time"])[dec.index]
    n = trace["agents/v"].shape[1]
    shown, agents = _agents_note(n)
    switches, switch_note = _switches(trace)
    common = [dec.note, agents, switch_note]
    out = []
    for title, key, labels, units, ref in _element_series(trace):
        data = np.asarray(trace["agents/g"])[dec.index, :shown, :-1, -1] if key == "positions" else \
            np.asarray(trace[key])[dec.index, :shown]
        data = data.reshape(len(dec.index), shown, -1)
        ref = None if ref is None else np.asarray(ref)[dec.index].reshape(len(dec.index), -1)
        out.append(_panels(t, finite(data), labels, units, title, common + ["reference dashed" if ref is not None else ""],
                           finite(ref) if ref is not None else None, switches=switches))
    labels, units, scales = _twist_panels(trace, "agents/v")  # rad/s drawn in deg/s, as the static figures
    v = np.asarray(trace["agents/v"])[dec.index, :shown] * scales
    ref = np.asarray(trace["reference/v"])[dec.index] * scales if "reference/v" in trace else None
    title = "Body angular velocities" if set(_component_units(trace, "agents/v")) == {"rad/s"} else "Body velocities"
    out.append(_panels(t, finite(v), labels, units, title, common + ["reference dashed" if ref is not None else ""],
                       finite(ref) if ref is not None else None, switches=switches))
    labels, units, scales = _twist_panels(trace, "agents/u")
    u = np.asarray(trace["agents/u"])[dec.index, :shown] * scales
    kinds = set(_component_units(trace, "agents/u"))
    title = "Control torques" if kinds == {"N m"} else "Control forces and torques" if kinds == {"N", "N m"} else "Control inputs"
    behind, note = None, ""
    if "agents/u_commanded" in trace and not np.array_equal(trace["agents/u_commanded"], trace["agents/u"]):
        behind, note = finite(np.asarray(trace["agents/u_commanded"])[dec.index, :shown] * scales), "applied; dashed: commanded"
    out.append(_panels(t, finite(u), labels, units, title, common + [note], behind=behind, switches=switches))
    return out


def metrics_figure(trace: Trace, dec: Decimation) -> tuple[go.Figure, str]:
    """Disagreement, Lyapunov function (each agent's too, where recorded) and objective II's coupling
    residual on log axes (values that are not positive are gaps), and the links up of a switching graph."""
    t = np.asarray(trace["time"])[dec.index]
    rows = ["disagreement", "lyapunov"] + (["residual"] if "metrics/coupling_residual" in trace else []) + \
        (["links"] if "metrics/active_edges" in trace else [])
    fig = make_subplots(rows=len(rows), cols=1, shared_xaxes=True, vertical_spacing=0.05)
    at = {name: dict(row=k + 1, col=1) for k, name in enumerate(rows)}

    def line(y, name, row, color="black", show=True, shape="linear"):  # show: a legend entry (one-line panels: none)
        fig.add_trace(go.Scatter(x=t, y=y, mode="lines", name=name, legendgroup=name, showlegend=show,
                                 line=dict(color=color, width=1.5, shape=shape),
                                 hovertemplate=f"{name}<br>t = %{{x:.4g}} s<br>%{{y:.4g}}<extra></extra>"), **at[row])

    label = BY_PATH["metrics/disagreement"].label
    d = np.asarray(trace["metrics/disagreement"])[dec.index]
    if trace.units.get("metrics/disagreement") == "rad":
        line(positive(np.rad2deg(d)), "disagreement", "disagreement", show=False)
        fig.update_yaxes(title_text=f"{label} [deg]", type="log", **at["disagreement"])
    else:  # a twist's norm mixes m and rad: no one unit to print
        line(positive(d), "disagreement", "disagreement", show=False)
        fig.update_yaxes(title_text=label, type="log", **at["disagreement"])
    unit = trace.units.get("metrics/lyapunov", "1")
    shown, agents = _agents_note(trace["agents/v"].shape[1])
    if "metrics/lyapunov_agent" in trace:
        per_agent = np.asarray(trace["metrics/lyapunov_agent"])[dec.index]
        for i in range(shown):
            line(positive(per_agent[:, i]), f"agent {i + 1}", "lyapunov", COLORS[i % len(COLORS)])
    total = "V<sub>1</sub>" if int(trace.attrs.get("objective", 0)) == 1 else "\u03a3 V<sub>2</sub>"
    line(positive(np.asarray(trace["metrics/lyapunov"])[dec.index]), total, "lyapunov")
    fig.update_yaxes(title_text=f"{BY_PATH['metrics/lyapunov'].label} [{plain(unit)}]", type="log", **at["lyapunov"])
    if "residual" in at:
        line(positive(np.asarray(trace["metrics/coupling_residual"])[dec.index]), "coupling residual", "residual", show=False)
        units = trace.units["metrics/coupling_residual"]
        fig.update_yaxes(title_text=f"{plain(BY_PATH['metrics/coupling_residual'].label)} [{plain(units)}]", type="log",
                         **at["residual"])
    if "links" in at:
        line(finite(np.asarray(trace["metrics/active_edges"])[dec.index]), "links up", "links", show=False, shape="hv")
        fig.update_yaxes(title_text=BY_PATH["metrics/active_edges"].label, rangemode="tozero", **at["links"])
    switches, switch_note = _switches(trace)
    for s in switches:
        fig.add_vline(x=float(s), line=dict(color="#777", width=1, dash="dot"), row="all", col=1)
    fig.update_xaxes(title_text="time [s]", **at[rows[-1]])
    fig.update_layout(title=dict(text="Disagreement and Lyapunov function"), height=110 + 200 * len(rows),
                      legend=dict(orientation="h", yanchor="bottom", y=1.0, x=0, xanchor="left"), margin=dict(t=90))
    notes = [dec.note, "log axes: values that are not positive are left out"]
    notes += [agents + " (each agent's V2)"] if "metrics/lyapunov_agent" in trace else []
    return fig, "; ".join(n for n in notes + [switch_note] if n)


# -- the graph ------------------------------------------------------------------------------------------


def graph_figure(trace: Trace) -> tuple[go.Figure | None, str]:
    """The graph drawn with plotly (nodes, edges, arrows when directed; a switching graph's links by the
    fraction of the run they were up), or None and why when it has too many nodes."""
    n = trace["agents/v"].shape[1]
    directed = "reference/g" in trace
    if n + directed > MAX_GRAPH_NODES:
        return None, f"{n} agents: the graph is not drawn (more than {MAX_GRAPH_NODES} nodes)"
    G, pos, labels = graph_layout(trace)
    fig = go.Figure()
    up = _up_fraction(trace) if "graph/schedule/links" in trace else None
    xy = np.array([pos[v] for v in G.nodes])
    edges = list(G.edges)
    if up is None:
        ends = np.array([[pos[a], pos[b]] for a, b in edges], dtype=float).reshape(-1, 2, 2)
        seg = np.concatenate([ends, np.full((len(ends), 1, 2), np.nan)], axis=1)  # a gap after each edge: one trace
        fig.add_trace(go.Scatter(x=seg[..., 0].ravel(), y=seg[..., 1].ravel(), mode="lines", line=dict(color="#444", width=1.5),
                                 hoverinfo="skip", showlegend=False, name="links"))
    else:  # each link its own width and dash: its share of the run up
        for a, b in edges:
            f = up.get((a, b), up.get((b, a), 1.0))
            fig.add_trace(go.Scatter(x=[pos[a][0], pos[b][0]], y=[pos[a][1], pos[b][1]], mode="lines", showlegend=False,
                                     line=dict(color=f"rgba(60,60,60,{0.35 + 0.65 * f:.2f})", width=1 + 3 * f,
                                               dash="solid" if f >= 1.0 else "dash"),
                                     name=f"{labels[a]}-{labels[b]}", hoverinfo="text",
                                     hovertext=f"link {labels[a]}\u2013{labels[b]}: up {f:.0%} of the run"))
    if directed:  # an arrow per arc, stopping at the nodes' rims
        fig.update_layout(annotations=[dict(x=pos[b][0], y=pos[b][1], ax=pos[a][0], ay=pos[a][1], xref="x", yref="y",
                                            axref="x", ayref="y", text="", showarrow=True, arrowhead=2, arrowsize=1.2,
                                            arrowwidth=1.5, arrowcolor="#444", standoff=15, startstandoff=15)
                                       for a, b in edges])
    receives = {v: sorted(labels[u] for u in (G.predecessors(v) if directed else G.neighbors(v))) for v in G.nodes}
    hover = [(f"agent {labels[v]}" if labels[v] != "r" else "reference") + ": receives from " +
             (", ".join(receives[v]) or "no one") for v in G.nodes]
    fig.add_trace(go.Scatter(x=xy[:, 0], y=xy[:, 1], mode="markers+text", text=[labels[v] for v in G.nodes],
                             textposition="middle center", hovertext=hover, hoverinfo="text", showlegend=False, name="nodes",
                             marker=dict(size=26, color=["#d9d9d9" if labels[v] == "r" else "white" for v in G.nodes],
                                         line=dict(color="black", width=1.2))))
    fig.update_xaxes(visible=False)
    fig.update_yaxes(visible=False)
    title = "Union graph; width: time up, dashed: failed" if up is not None else "Communication graph"
    fig.update_layout(title=dict(text=title + (" (r: reference)" if directed else "")), height=380,
                      margin=dict(l=20, r=20, t=60, b=20))
    return fig, f"{G.number_of_nodes()} nodes, {G.number_of_edges()} {'arcs' if directed else 'edges'}"


# -- the page ---------------------------------------------------------------------------------------------


def static_figures(trace: Trace) -> str:
    """lcons plot's figures (lcons.plot.figures.FIGURES), rendered in memory as PNG."""
    images = []
    with plt.rc_context(STYLE):
        for name, make in FIGURES.items():
            fig = make(trace)
            if fig is not None:
                images.append(png_image(fig, name))
    return "".join(images)


def add_run(page: Page, trace: Trace) -> None:
    """Every section of a run's report."""
    description = _description(trace)
    intro = f'<p class="description">{escape(description)}</p>' if description else ""
    page.section("Run", intro + key_value_table(record_rows(trace)))
    dec = decimate(len(trace["time"]))
    figures = series_figures(trace, dec) + [metrics_figure(trace, dec)]
    page.section("Time series", '<p class="note">Drag to zoom, double-click to reset; click an agent in a legend to hide '
                 "it in every panel of that figure.</p>" + "".join(page.figure(f, escape(c)) for f, c in figures))
    fig, note = graph_figure(trace)
    page.section("Graph", page.figure(fig, escape(note)) if fig is not None else f'<p class="note">{escape(note)}</p>')
    page.section("Scenario", '<p class="note">The scenario as resolved and run (the trace\'s <code>config</code>).</p>'
                 + preformatted(str(trace.attrs.get("config", ""))))
    page.section("Static figures", '<p class="note">The figures of <code>lcons plot</code>, every record.</p>'
                 + static_figures(trace))
