"""Figures of a trace, like the paper's: per-component panels, one line per agent, reference dashed.

Each function takes a :class:`lcons.trace.Trace` and returns a matplotlib figure; ``plot_trace``
writes them all, sized for a two-column paper (3.5 in wide). The command line renders with Agg
(``lcons.cli.entry``); a notebook keeps its own backend, so the figures show inline.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import networkx as nx
import numpy as np

from ..groups.registry import REGISTRY
from ..groups.vocabulary import Vocabulary
from ..trace import Trace
from ..trace.variables import BY_PATH

#: more agents than this are not drawn one line each: the first MAX_LINES are, and the title says so
MAX_LINES = 12
#: graphs with more nodes than this are not drawn
MAX_GRAPH_NODES = 200

STYLE = {
    "font.size": 8,
    "axes.labelsize": 8,
    "axes.titlesize": 8,
    "legend.fontsize": 7,
    "xtick.labelsize": 7,
    "ytick.labelsize": 7,
    "lines.linewidth": 1.0,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "savefig.bbox": "tight",
    "savefig.dpi": 300,
}


def _group(trace: Trace):
    """The registered group the trace names (None: a user's group, which the trace describes itself)."""
    v = trace["agents/v"]
    return REGISTRY.from_trace(str(trace.attrs.get("group", "")), v.shape[-1] if np.ndim(v) == 3 else None)


def _angular(trace: Trace) -> bool:
    """Whether the trace's disagreement is an angle (SO(n): rad, drawn in deg)."""
    return trace.units.get("metrics/disagreement") == "rad"


#: units drawn in other units than stored: to the unit and the factor
_SHOWN_AS = {"rad/s": ("deg/s", float(np.rad2deg(1.0))), "rad": ("deg", float(np.rad2deg(1.0)))}


def _component_units(trace: Trace, key: str) -> list[str]:
    m = trace[key].shape[-1]
    return list(trace.component_units.get(key) or [trace.units.get(key, "1")] * m)


def _twist_panels(trace: Trace, key: str) -> tuple[list[str], list[str], list[float]]:
    """Labels, units and scales of the panels of a twist-shaped dataset (``agents/v``, ``agents/u``),
    from the units and symbols the trace stores (a trace that predates stored symbols: its group's)."""
    m = trace[key].shape[-1]
    symbols = trace.component_symbols.get(key)
    if symbols is None:
        group = _group(trace)
        vocabulary = group.vocabulary if group is not None else Vocabulary.dimensionless(m)
        symbols = vocabulary.input_symbols if key.endswith("/u") else vocabulary.velocity_symbols
    shown = [_SHOWN_AS.get(u, (u, 1.0)) for u in _component_units(trace, key)]
    return list(symbols), [u for u, _ in shown], [f for _, f in shown]


def _all_in(trace: Trace, key: str, unit: str) -> bool:
    return set(_component_units(trace, key)) == {unit}


#: a switching graph with more switches than this has its degraded periods shaded instead of each switch drawn
MAX_SWITCH_LINES = 60


def _switching(trace: Trace) -> bool:
    return "graph/schedule/switch_times" in trace


def _mark_switches(trace: Trace, axes) -> str:
    """Mark a switching graph's switches on time axes: a dotted line each, or, past
    MAX_SWITCH_LINES, grey shading where fewer links are up than at best. Returns a title note."""
    if not _switching(trace):
        return ""
    switches = np.asarray(trace["graph/schedule/switch_times"])
    if switches.size <= MAX_SWITCH_LINES:
        for ax in axes:
            for s in switches:
                ax.axvline(s, color="0.45", lw=0.6, ls=":", zorder=0)
        return "; dotted: graph switches" if switches.size else ""
    t, active = trace["time"], np.asarray(trace["metrics/active_edges"])
    down = active < active.max()
    for ax in axes:
        ax.fill_between(t, 0, 1, where=down, step="post", color="0.85", lw=0, zorder=0, transform=ax.get_xaxis_transform())
    return "; shaded: a link down"


def _agents_shown(n: int) -> tuple[int, str]:
    shown = min(n, MAX_LINES)
    return shown, "" if shown == n else f" (first {shown} of {n} agents)"


def _component_panels(trace: Trace, key: str, labels: list[str], unit, scale, title: str, reference: str | None,
                      behind: str | None = None):
    """One panel per component; ``unit`` and ``scale`` are one for all panels or one per panel;
    ``behind``: a dataset of the same shape drawn thin and dashed under each agent's line."""
    data = np.asarray(trace[key])
    if data.ndim == 2:
        data = data[..., None]
    t = trace["time"]
    n = data.shape[1]
    shown, note = _agents_shown(n)
    m = data.shape[2]
    units = list(unit) if isinstance(unit, (list, tuple)) else [unit] * m
    scales = np.asarray(scale, dtype=float) * np.ones(m)
    data = data * scales
    fig, axes = plt.subplots(m, 1, sharex=True, figsize=(3.5, 1.15 * m + 0.7), squeeze=False, layout="constrained")
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    under = None if behind is None or behind not in trace else np.asarray(trace[behind]).reshape(data.shape) * scales
    for k in range(m):
        ax = axes[k, 0]
        for i in range(shown):
            if under is not None:
                ax.plot(t, under[:, i, k], color=colors[i % len(colors)], lw=0.6, ls="--", alpha=0.7)
            ax.plot(t, data[:, i, k], color=colors[i % len(colors)], label=f"agent {i + 1}")
        if reference is not None and reference in trace:
            ref = np.asarray(trace[reference]).reshape(len(t), -1)
            ax.plot(t, ref[:, k] * scales[k], "k--", label="reference")
        ax.set_ylabel(f"{labels[k]} [{units[k]}]")
    axes[-1, 0].set_xlabel("time [s]")
    note += _mark_switches(trace, axes[:, 0])
    axes[0, 0].set_title(title + note)
    handles, names = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, names, loc="outside upper center", ncol=min(len(names), 5), frameon=False, handlelength=1.5,
               columnspacing=1.0)
    fig.align_ylabels(axes[:, 0])
    return fig


def _view_panels(trace: Trace, view: str, labels: list[str]):
    """A view of the agents' elements (``agents/<view>``: a row of lcons.trace.variables) against time."""
    key = f"agents/{view}"
    return _component_panels(trace, key, labels, trace.units.get(key, "1"), 1.0, BY_PATH[key].label, f"reference/{view}")


def attitude_figure(trace: Trace):
    """Euler angles (SO(3), SE(3)), headings (SO(2), SE(2)) or positions (R^n) against time."""
    if "agents/euler_deg" in trace:
        return _view_panels(trace, "euler_deg", ["$\\phi$", "$\\theta$", "$\\psi$"])
    if "agents/heading_deg" in trace:
        return _view_panels(trace, "heading_deg", ["heading"])
    group = _group(trace)
    if group is None or not group.parts.positions_are_coordinates:
        return None  # a group whose elements are not positions: nothing more to draw (velocities and metrics are)
    m = trace["agents/v"].shape[2]
    pos = np.asarray(trace["agents/g"])[..., :-1, -1]
    view = Trace(trace.path, {"time": trace["time"], "agents/x": pos, **(
        {"reference/x": np.asarray(trace["reference/g"])[..., :-1, -1]} if "reference/g" in trace else {})}, {}, trace.attrs)
    return _component_panels(view, "agents/x", [f"$x_{k + 1}$" for k in range(m)], trace.units.get("agents/g", "1"), 1.0,
                             BY_PATH["agents/position"].label, "reference/x")


def position_figure(trace: Trace):
    """Positions of SE(n) bodies against time (m); None for other groups."""
    if "agents/position" not in trace:
        return None
    k = trace["agents/position"].shape[2]
    return _view_panels(trace, "position", ["$x$", "$y$", "$z$"][:k])


def path_figure(trace: Trace):
    """Paths in space: planar with heading marks (SE(2)), 3-D (SE(3)); the reference dashed."""
    if "agents/position" not in trace:
        return None
    p = np.asarray(trace["agents/position"])
    n = p.shape[1]
    shown, note = _agents_shown(n)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    ref = np.asarray(trace["reference/position"]) if "reference/position" in trace else None
    if p.shape[2] == 2:
        fig, ax = plt.subplots(figsize=(3.5, 3.0), layout="constrained")
        heading = np.deg2rad(np.asarray(trace["agents/heading_deg"]))
        marks = np.linspace(0, len(p) - 1, 6).astype(int)
        span = float(np.ptp(p[..., :2])) or 1.0
        for i in range(shown):
            c = colors[i % len(colors)]
            ax.plot(p[:, i, 0], p[:, i, 1], color=c, label=f"agent {i + 1}")
            ax.quiver(p[marks, i, 0], p[marks, i, 1], np.cos(heading[marks, i]), np.sin(heading[marks, i]), color=c,
                      angles="xy", scale_units="xy", scale=12.0 / span, width=0.006)
            ax.plot(p[0, i, 0], p[0, i, 1], "o", color=c, ms=3)
        if ref is not None:
            ax.plot(ref[:, 0], ref[:, 1], "k--", label="reference")
        ax.set_xlabel("$x$ [m]")
        ax.set_ylabel("$y$ [m]")
        ax.set_aspect("equal", adjustable="datalim")
    else:
        fig = plt.figure(figsize=(3.5, 3.2), layout="constrained")
        ax = fig.add_subplot(projection="3d")
        for i in range(shown):
            c = colors[i % len(colors)]
            ax.plot(p[:, i, 0], p[:, i, 1], p[:, i, 2], color=c, label=f"agent {i + 1}")
            ax.plot([p[0, i, 0]], [p[0, i, 1]], [p[0, i, 2]], "o", color=c, ms=3)
        if ref is not None:
            ax.plot(ref[:, 0], ref[:, 1], ref[:, 2], "k--", label="reference")
        ax.set_xlabel("$x$ [m]")
        ax.set_ylabel("$y$ [m]")
        ax.set_zlabel("$z$ [m]")
    ax.set_title("Paths (circles: start)" + note)
    handles, names = ax.get_legend_handles_labels()
    fig.legend(handles, names, loc="outside lower center", ncol=min(len(names), 4), frameon=False, handlelength=1.5,
               columnspacing=1.0)
    return fig


def velocity_figure(trace: Trace):
    """Body velocities: angular in deg/s, linear in m/s on SE(n); R^n's in its unit."""
    labels, units, scales = _twist_panels(trace, "agents/v")
    return _component_panels(trace, "agents/v", labels, units, scales,
                             "Body angular velocities" if _all_in(trace, "agents/v", "rad/s") else "Body velocities",
                             "reference/v")


def input_figure(trace: Trace):
    """Control inputs: torques (N m) and, on SE(n), forces (N)."""
    labels, units, scales = _twist_panels(trace, "agents/u")
    kinds = set(_component_units(trace, "agents/u"))
    title = "Control torques" if kinds == {"N m"} else "Control forces and torques" if kinds == {"N", "N m"} else "Control inputs"
    commanded = "agents/u_commanded"
    if commanded in trace and not np.array_equal(np.asarray(trace[commanded]), np.asarray(trace["agents/u"])):
        title += " (applied; dashed: commanded)"  # the actuators clipped them
        return _component_panels(trace, "agents/u", labels, units, scales, title, None, behind=commanded)
    return _component_panels(trace, "agents/u", labels, units, scales, title, None)


def _positive(x: np.ndarray) -> np.ndarray:
    """Values for a log axis: exact zeros (and negatives from round-off) are left out."""
    x = np.asarray(x, dtype=float)
    return np.where(x > 0, x, np.nan)


def metrics_figure(trace: Trace):
    """Disagreement and Lyapunov function on log scales, and objective II's coupling residual."""
    t = trace["time"]
    panels = ["disagreement", "lyapunov"] + (["residual"] if "metrics/coupling_residual" in trace else [])
    panels += ["links"] if "metrics/active_edges" in trace else []
    fig, axes = plt.subplots(len(panels), 1, sharex=True, figsize=(3.5, 1.3 * len(panels) + 0.4), squeeze=False,
                             layout="constrained")
    ax = axes[0, 0]
    label = BY_PATH["metrics/disagreement"].label
    if _angular(trace):
        ax.semilogy(t, _positive(np.rad2deg(trace["metrics/disagreement"])), "k")
        ax.set_ylabel(f"{label} [deg]")
    else:
        ax.semilogy(t, _positive(trace["metrics/disagreement"]), "k")
        ax.set_ylabel(label)
    ax.set_title("Disagreement and Lyapunov function" + _mark_switches(trace, axes[:, 0]))
    ax = axes[1, 0]
    objective = int(trace.attrs.get("objective", 0))
    unit = trace.units.get("metrics/lyapunov", "1")
    if "metrics/lyapunov_agent" in trace:
        per_agent = trace["metrics/lyapunov_agent"]
        shown, _ = _agents_shown(per_agent.shape[1])
        for i in range(shown):
            ax.semilogy(t, _positive(per_agent[:, i]), lw=0.8, label=f"$V_2$ agent {i + 1}")
    ax.semilogy(t, _positive(trace["metrics/lyapunov"]), "k", label="$V_1$" if objective == 1 else "$\\sum V_2$")
    ax.set_ylabel(f"{BY_PATH['metrics/lyapunov'].label} [{unit}]")
    ax.legend(loc="upper right", ncol=2)
    if "residual" in panels:
        ax = axes[2, 0]
        ax.semilogy(t, _positive(trace["metrics/coupling_residual"]), "k")
        ax.set_ylabel(f"{BY_PATH['metrics/coupling_residual'].label} [{trace.units['metrics/coupling_residual']}]")
    if "links" in panels:
        ax = axes[-1, 0]
        ax.step(t, trace["metrics/active_edges"], "k", where="post")
        ax.set_ylabel(BY_PATH["metrics/active_edges"].label)
        ax.set_ylim(bottom=0)
    axes[-1, 0].set_xlabel("time [s]")
    fig.align_ylabels(axes[:, 0])
    return fig


def graph_layout(trace: Trace) -> tuple[nx.Graph, dict[int, tuple[float, float]], dict[int, str]]:
    """The communication graph as figures draw it: arcs along the information flow, nodes in layers by
    hops from agent 1 (objective III: from the reference, node ``n``, labelled ``r``), the root on top;
    returns the graph, the positions and the labels (agents numbered from 1)."""
    edges = np.asarray(trace["graph/edges"])
    n = trace["agents/v"].shape[1]
    directed = "reference/g" in trace
    G = nx.DiGraph() if directed else nx.Graph()
    G.add_nodes_from(range(n + (1 if directed else 0)))
    G.add_edges_from((int(j), int(i)) for i, j in edges)  # row (i, j): i receives from j
    root = n if directed else 0
    depth = nx.single_source_shortest_path_length(G.to_undirected() if directed else G, root)
    for v in G.nodes:
        G.nodes[v]["layer"] = depth.get(v, max(depth.values()) + 1)
    pos = nx.multipartite_layout(G, subset_key="layer", align="horizontal")
    pos = {v: (float(x), -float(y)) for v, (x, y) in pos.items()}
    labels = {v: ("r" if directed and v == n else str(v + 1)) for v in G.nodes}
    return G, pos, labels


def graph_figure(trace: Trace):
    """The communication graph, agents numbered from 1, the reference as ``r``; None if too large."""
    n = trace["agents/v"].shape[1]
    directed = "reference/g" in trace
    if n + directed > MAX_GRAPH_NODES:
        return None
    G, pos, labels = graph_layout(trace)
    fig, ax = plt.subplots(figsize=(3.0, 2.4))
    colors = ["0.85" if labels[v] == "r" else "white" for v in G.nodes]
    title = "Communication graph" + (" (r: reference)" if directed else "")
    draw = dict(arrows=directed, arrowsize=10)
    if _switching(trace):  # the union graph, each link drawn by the fraction of the run it was up
        up = _up_fraction(trace)
        edgelist = list(up)
        draw.update(edgelist=edgelist, width=[0.6 + 1.8 * up[e] for e in edgelist],
                    style=["solid" if up[e] >= 1.0 else "dashed" for e in edgelist],
                    edge_color=[str(0.6 * (1.0 - up[e])) for e in edgelist])
        title = "Union graph; width: time up, dashed: failed" + (" (r: reference)" if directed else "")
    nx.draw_networkx(G, pos, ax=ax, labels=labels, node_color=colors, edgecolors="k", node_size=320, font_size=8, **draw)
    if _switching(trace) and len(G.edges) <= 30:
        nx.draw_networkx_edge_labels(G, pos, ax=ax, font_size=6, rotate=False, label_pos=0.3,
                                     bbox=dict(boxstyle="round,pad=0.1", fc="white", ec="none", alpha=0.7),
                                     edge_labels={e: f"{f:.0%}" for e, f in _up_fraction(trace).items() if f < 1.0})
    ax.set_title(title)
    ax.axis("off")
    return fig


def links_up_at(trace: Trace, t: float) -> np.ndarray:
    """The links (indices into ``graph/schedule/links``) of a switching graph up at record time ``t``,
    from the trace's up-intervals ``[up_from, up_to)``; at the run's last record, an interval that
    ends there counts as up (it ends because the run does, as ``metrics/active_edges`` says)."""
    link, start, end = (np.asarray(trace[f"graph/schedule/{k}"]) for k in ("up_link", "up_from", "up_to"))
    last = float(trace["time"][-1])
    up = (start <= t) & ((t < end) | ((end >= last) & (t >= last)))
    return np.unique(link[up].astype(int))


def _up_fraction(trace: Trace) -> dict[tuple[int, int], float]:
    """Fraction of the recorded run each link of a switching graph was up, keyed as the graph
    figure draws it (sender, receiver), from the trace's up-intervals."""
    t = trace["time"]
    t0, t1 = float(t[0]), float(t[-1])
    links = np.asarray(trace["graph/schedule/links"])
    link, start, end = (np.asarray(trace[f"graph/schedule/{k}"]) for k in ("up_link", "up_from", "up_to"))
    span = max(t1 - t0, 1e-300)
    up = np.zeros(len(links))
    np.add.at(up, link.astype(int), np.clip(np.minimum(end, t1) - np.maximum(start, t0), 0.0, None))
    return {(int(a), int(b)): float(min(u / span, 1.0)) for (a, b), u in zip(links, up)}


FIGURES = {
    "attitude": attitude_figure,
    "position": position_figure,
    "path": path_figure,
    "velocity": velocity_figure,
    "input": input_figure,
    "metrics": metrics_figure,
    "graph": graph_figure,
}


def plot_trace(trace: Trace, out_dir: Path, fmt: str = "png") -> list[Path]:
    """Write every figure of ``trace`` into ``out_dir`` as ``<name>.<fmt>``; return the paths."""
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    with plt.rc_context(STYLE):
        for name, make in FIGURES.items():
            fig = make(trace)
            if fig is None:
                continue
            path = out_dir / f"{name}.{fmt}"
            fig.savefig(path, format=fmt)
            plt.close(fig)
            written.append(path)
    return written
