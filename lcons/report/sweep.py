"""A sweep's sections of a report: its record and axes, every result row in a sortable table, and its figures.

The figures are the ones `lcons plot` draws for the sweep (lcons.plot.sweep, chosen by the same rule:
a text axis compared line by line, else one numeric axis, else a heatmap over two), each also
drawn interactively with plotly.
"""

from __future__ import annotations

import json
import os
import urllib.parse
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import plotly.graph_objects as go
from plotly.subplots import make_subplots

from ..plot.figures import STYLE
from ..plot.sweep import (
    Choice,
    _fractions,
    _unit_of,
    _wide,
    choose,
    label,
    log_scale,
    sweep_figures,
    value_words,
    wilson_interval,
)
from .page import COLORS, Page, Table, escape, finite, key_value_table, plain, png_image, preformatted

# -- the record ---------------------------------------------------------------------------------------------


def _values(series: pd.Series, most: int = 12) -> str:
    values = list(dict.fromkeys(series.dropna().tolist()))
    words = [f"{v:g}" if isinstance(v, float) else str(v) for v in values[:most]]
    return ", ".join(words) + (f", ... ({len(values)} values)" if len(values) > most else "")


def record_html(table: pd.DataFrame, record: dict) -> str:
    """The sweep's facts, then one row per axis: its words, grid or zip, the values in the rows."""
    sweep = record.get("sweep", {})
    rows: list[tuple[str, object]] = [("sweep", sweep.get("name", "")), ("description", sweep.get("description", "")),
                                      ("members", record.get("members", "")), ("result rows", len(table))]
    if "status" in table:
        counts = table["status"].value_counts()
        rows.append(("status", ", ".join(f"{int(c)} {s}" for s, c in counts.items())))
    if "converged" in table:
        rows.append(("converged", f"{int(table['converged'].sum())} of {len(table)}"))
    mc = sweep.get("monte_carlo")
    if mc:
        initial = ", ".join(f"{k} {v}" for k, v in (mc.get("initial") or {}).items())
        rows.append(("Monte Carlo", f"{mc.get('count')} per point, seed {mc.get('seed')}; {initial}"))
    criterion = ", ".join(f"{k} < {v:g}" for k, v in (sweep.get("converged") or {}).items())
    rows += [("converged if", criterion or "the default criterion"), ("base scenario", record.get("base_file", "")),
             ("sweep file", record.get("sweep_file", "")), ("traces kept", sweep.get("keep_traces", False))]
    axes = [(key, "grid") for key in sweep.get("grid", {})] + [(key, "zip") for key in sweep.get("zip", {})]
    axis_rows = "".join(f"<tr><td><code>{escape(k)}</code></td><td>{plain(label(k))}</td><td>{kind}</td>"
                        f"<td>{escape(_values(table[k]) if k in table else '')}</td></tr>" for k, kind in axes)
    axis_table = ('<table class="record"><tr><th>axis</th><th>in words</th><th>kind</th><th>values in the rows</th></tr>'
                  f"{axis_rows}</table>") if axes else '<p class="note">No swept axis.</p>'
    return key_value_table(rows) + "<h3>Axes</h3>" + axis_table


# -- the table -------------------------------------------------------------------------------------------------


def _tokens(series: pd.Series) -> tuple[np.ndarray, str]:
    """A column as JSON tokens, and its kind: numbers to 7 digits (the page shows 6), NaN as null."""
    if pd.api.types.is_bool_dtype(series):
        return np.where(series.to_numpy(dtype=bool), '"true"', '"false"'), "text"
    if pd.api.types.is_integer_dtype(series):
        return series.to_numpy().astype(str), "number"
    if pd.api.types.is_float_dtype(series):
        x = series.to_numpy(dtype=float)
        return np.where(np.isfinite(x), np.char.mod("%.7g", np.nan_to_num(x)), "null"), "number"
    text = [json.dumps(v) if isinstance(v, str) else "null" if v is None or v is pd.NA or (isinstance(v, float) and v != v)
            else json.dumps(str(v)) for v in series.tolist()]
    return np.array(text, dtype=object), "text"


def results_table(table: pd.DataFrame, directory: Path, output: Path) -> Table:
    """Every result row, plus a link to the member's kept trace where there is one."""
    columns, kinds, tokens = [], [], []
    for name in table.columns:
        t, kind = _tokens(table[name])
        columns.append(str(name))
        kinds.append(kind)
        tokens.append(t)
    kept = {int(p.parent.name.rpartition("-")[2]): p for p in (directory / "traces").glob("member-*/trace.h5")
            if p.parent.name.rpartition("-")[2].isdigit()}
    if kept and "member" in table:
        base = output.resolve().parent
        links = [kept.get(int(m)) for m in table["member"]]
        tokens.append(np.array(["null" if p is None else json.dumps(urllib.parse.quote(os.path.relpath(p.resolve(), base)))
                                for p in links], dtype=object))
        columns.append("trace")
        kinds.append("link")
    rows = ",".join("[" + ",".join(r) + "]" for r in zip(*tokens))
    return Table(columns, kinds, f"[{rows}]", len(table), [plain_words(c) for c in columns])


def plain_words(key: str) -> str:
    """A column's words for a header's hover text (no markup: a title attribute shows text as it is)."""
    words = label(key)
    return key if words == key else f"{key}: {words.replace('$', '')}"


# -- figures ------------------------------------------------------------------------------------------------------


def static_figures(table: pd.DataFrame, record: dict, choice: Choice) -> str:
    """lcons.plot.sweep's figures for these axes, rendered in memory as PNG."""
    with plt.rc_context(STYLE):
        figures = sweep_figures(table, record, choice)
        return "".join(png_image(fig, f"sweep figure {k + 1}") for k, fig in enumerate(figures.values()))


def _error_bars(frame: pd.DataFrame, column: str) -> tuple[np.ndarray, dict]:
    """A fraction of members and its Wilson 95 % interval as plotly error bars."""
    lo, hi = wilson_interval(frame[column], frame["n"])
    p = (frame[column] / frame["n"]).to_numpy(dtype=float)
    return p, dict(type="data", array=np.maximum(hi - p, 0), arrayminus=np.maximum(p - lo, 0), visible=True)


def heatmap_plot(table: pd.DataFrame, x: str, y: str, monte_carlo: bool) -> go.Figure:
    """Two numeric axes: the median settle time over the grid, and for Monte Carlo the fraction
    converged beside it; cells as categories (a logspace grid would squeeze its first cells)."""
    panels = [("converged", "mean", "fraction converged")] if monte_carlo else []
    panels.append(("settle_time_s", "median", "median settle time [s]"))
    fig = make_subplots(rows=1, cols=len(panels), subplot_titles=[w for _, _, w in panels], horizontal_spacing=0.18)
    counts = table.groupby([y, x]).size().unstack(x)
    for k, (value, how, words) in enumerate(panels):
        grid = table.groupby([y, x])[value].agg(how).unstack(x).astype(float)
        n = counts.reindex(index=grid.index, columns=grid.columns).to_numpy(dtype=float)
        right = fig.layout[f"xaxis{k + 1 if k else ''}"].domain[1]
        fig.add_trace(go.Heatmap(z=finite(grid.to_numpy()), x=[value_words(x, v) for v in grid.columns],
                                 y=[value_words(y, v) for v in grid.index],
                                 customdata=n, colorscale="Viridis", zmin=0 if value == "converged" else None,
                                 zmax=1 if value == "converged" else None, colorbar=dict(x=right + 0.01),
                                 hovertemplate=f"{plain(label(x))} = %{{x}}<br>{plain(label(y))} = %{{y}}<br>{words} = %{{z:.4g}}"
                                 "<br>%{customdata} members<extra></extra>"), row=1, col=k + 1)
        fig.update_xaxes(title_text=plain(label(x)), type="category", row=1, col=k + 1)
        fig.update_yaxes(title_text=plain(label(y)), type="category", row=1, col=k + 1)
    fig.update_layout(height=460, title=dict(text=f"{len(table)} members; blank: never settled"))
    return fig


def comparison_plot(table: pd.DataFrame, lines: list[str], axis: str | None, monte_carlo: bool, unit: str | None,
                    steady: bool) -> go.Figure:
    """One line per combination of the ``lines`` axes against the numeric ``axis`` (or at each value):
    fraction converged with Wilson intervals (Monte Carlo), median settle time, median peak |u|, and
    with a noise axis the median final disagreement; a legend click hides a line in every panel."""
    key = pd.Series([", ".join(value_words(k, v) for k, v in zip(lines, row)) for row in table[lines].itertuples(index=False)]
                    if lines else "all",
                    index=table.index)  # as the static figure words its legend
    values = list(dict.fromkeys(key))  # in the sweep's order
    panels = (["converged"] if monte_carlo else []) + ["settle_time_s", "peak_torque"] + \
        (["final_disagreement_deg"] if steady else [])
    titles = {"converged": "fraction converged", "settle_time_s": "median settle time [s]",
              "peak_torque": "median peak |u|" + (f" [{unit}]" if unit else ""),
              "final_disagreement_deg": "median final disagreement [deg]"}
    fig = make_subplots(rows=len(panels), cols=1, shared_xaxes=True, vertical_spacing=0.06)
    for k, value in enumerate(values):
        rows = table[key == value]
        by = rows[axis] if axis is not None else pd.Series(value, index=rows.index)
        groups = rows.groupby(by)
        x = groups.size().index.to_numpy(dtype=float) if axis is not None else np.array([value])
        style = dict(mode="lines+markers" if axis is not None else "markers", name=plain(value), legendgroup=value,
                     line=dict(color=COLORS[k % len(COLORS)]), marker=dict(size=7))
        for p, panel in enumerate(panels):
            if panel == "converged":
                y, error = _error_bars(_fractions(groups), "converged")
                extra = dict(error_y=error)
            else:
                finite_rows = rows[np.isfinite(rows[panel])] if panel in rows else rows.iloc[:0]
                y = finite_rows.groupby(by[finite_rows.index])[panel].median().reindex(groups.size().index).to_numpy(dtype=float)
                extra = {}
            fig.add_trace(go.Scatter(x=x, y=finite(y), showlegend=p == 0, **style, **extra,
                                     hovertemplate=f"{plain(value)}<br>%{{x}}: %{{y:.4g}}<extra>{titles[panel]}</extra>"),
                          row=p + 1, col=1)
    for p, panel in enumerate(panels):
        fig.update_yaxes(title_text=plain(titles[panel]), row=p + 1, col=1)
        if panel == "converged":
            fig.update_yaxes(range=[-0.03, 1.03], row=p + 1, col=1)
        if panel == "final_disagreement_deg" or (panel == "peak_torque" and _wide(table.get("peak_torque", []))):
            fig.update_yaxes(type="log", row=p + 1, col=1)
    if axis is not None:
        fig.update_xaxes(type="log" if log_scale(table[axis]) else "linear")  # every panel: they share the axis
        fig.update_xaxes(title_text=plain(label(axis)), row=len(panels), col=1)
    else:
        fig.update_xaxes(title_text=plain(", ".join(lines)), type="category", row=len(panels), col=1)
    legend = ", ".join(plain(label(a)) for a in lines)
    fig.update_layout(height=120 + 220 * len(panels), legend=dict(title=dict(text=legend)),
                      title=dict(text=f"{len(table)} members" + ("; 95 % Wilson intervals" if monte_carlo else "")))
    return fig


def axis_plot(table: pd.DataFrame, axis: str, monte_carlo: bool) -> go.Figure:
    """One numeric axis: fractions converged and certified with Wilson intervals and the settle time's
    median and quartiles over the members that settled (Monte Carlo), or each member's settle time."""
    log = "log" if log_scale(table[axis]) else "linear"
    if not monte_carlo:
        frame = table.sort_values(axis)
        fig = go.Figure(go.Scatter(x=frame[axis].to_numpy(dtype=float), y=finite(frame["settle_time_s"]), mode="lines+markers",
                                   name="settle time", hovertemplate="%{x}: %{y:.4g} s<extra></extra>"))
        fig.update_xaxes(title_text=plain(label(axis)), type=log)
        fig.update_yaxes(title_text="settle time [s]")
        fig.update_layout(height=420, title=dict(text="settle time (gaps: never settled)"))
        return fig
    fig = make_subplots(rows=2, cols=1, shared_xaxes=True, vertical_spacing=0.08)
    frame = _fractions(table.groupby(axis))
    x = frame.index.to_numpy(dtype=float)
    series = [("converged", "converged")]
    if frame["certified"].sum() > 0:  # none anywhere (a switching graph: no theorem) would be a line of zeros
        series.append(("certified", "certified (in S<sup>k</sup>)"))
    for k, (column, words) in enumerate(series):
        p, error = _error_bars(frame, column)
        fig.add_trace(go.Scatter(x=x, y=p, error_y=error, mode="lines+markers", name=words, line=dict(color=COLORS[k]),
                                 hovertemplate=f"{words}<br>%{{x}}: %{{y:.3f}}<extra></extra>"), row=1, col=1)
    settled = table[np.isfinite(table["settle_time_s"])].groupby(axis)["settle_time_s"]
    q = settled.quantile([0.25, 0.5, 0.75]).unstack() if len(settled) else pd.DataFrame(columns=[0.25, 0.5, 0.75])
    q = q.reindex(index=frame.index, columns=[0.25, 0.5, 0.75]).astype(float)
    band = dict(mode="lines", line=dict(width=0, color=COLORS[2]), legendgroup="quartiles", hoverinfo="skip")
    fig.add_trace(go.Scatter(x=x, y=finite(q[0.25]), showlegend=False, name="lower quartile", **band), row=2, col=1)
    fig.add_trace(go.Scatter(x=x, y=finite(q[0.75]), fill="tonexty", fillcolor="rgba(44,160,44,0.25)", name="quartiles", **band),
                  row=2, col=1)
    fig.add_trace(go.Scatter(x=x, y=finite(q[0.5]), mode="lines+markers", name="median settle time", line=dict(color=COLORS[2]),
                             hovertemplate="%{x}: %{y:.4g} s<extra>median</extra>"), row=2, col=1)
    fig.update_yaxes(title_text="fraction of members", range=[-0.03, 1.03], row=1, col=1)
    fig.update_yaxes(title_text="settle time [s]", row=2, col=1)
    fig.update_xaxes(type=log)
    fig.update_xaxes(title_text=plain(label(axis)), row=2, col=1)
    fig.update_layout(height=620, title=dict(text=f"{len(table)} members, {int(frame['n'].iloc[0])} per point; "
                                                  "95 % Wilson intervals; settle times of the members that settled"))
    return fig


def interactive_figures(table: pd.DataFrame, record: dict, choice: Choice) -> list[tuple[go.Figure, str]]:
    """The plotly figures for ``choice``, each with its caption as HTML (axes in words: plain(label(key)))."""
    if choice.kind == "comparison":
        note = f"one line per {', '.join(plain(label(k)) for k in choice.lines)}" + (
            f" against {plain(label(choice.x))}" if choice.x else "")
        return [(comparison_plot(table, choice.lines, choice.x, choice.monte_carlo, _unit_of(record), choice.steady), note)]
    if choice.kind == "axis":
        return [(axis_plot(table, choice.numeric[0], choice.monte_carlo), f"against {plain(label(choice.numeric[0]))}")]
    if choice.kind == "heatmap":
        x, y = choice.numeric[1], choice.numeric[0]
        pooled = [a for a in choice.numeric if a not in (x, y)]
        note = f"{plain(label(x))} across, {plain(label(y))} up" + (
            f"; pooled over {', '.join(plain(label(a)) for a in pooled)}" if pooled else "")
        return [(heatmap_plot(table, x, y, choice.monte_carlo), note)]
    return []


# -- the page -------------------------------------------------------------------------------------------------------


def add_sweep(page: Page, directory: Path, table: pd.DataFrame, record: dict, output: Path) -> None:
    """Every section of a sweep's report (``table`` and ``record`` as lcons.plot.sweep.read_sweep_results gives them)."""
    page.section("Sweep", record_html(table, record))
    choice = choose(table, record)
    figures = interactive_figures(table, record, choice)
    body = "".join(page.figure(f, c) for f, c in figures) or \
        '<p class="note">No swept axis has more than one value in the rows: nothing to draw against.</p>'
    page.section("Figures", '<p class="note">Hover for values; drag to zoom, double-click to reset; a legend click hides '
                 "a line in every panel.</p>" + body)
    missing = int(record.get("members", len(table)) or 0) - len(table)
    caption = (f"{len(table)} rows" + (f" ({missing} members have no row yet)" if missing > 0 else "") +
               ". Click a header to sort (again: descending); the box keeps the rows holding every word typed.")
    page.section("Results", page.table(results_table(table, directory, output), escape(caption)))
    page.section("Sweep file", '<p class="note">The sweep as recorded (<code>sweep.yaml</code>).</p>' +
                 preformatted((directory / "sweep.yaml").read_text(encoding="utf-8", errors="replace")))
    page.section("Static figures", '<p class="note">The figures of <code>lcons plot</code> for this sweep.</p>' +
                 (static_figures(table, record, choice) or '<p class="note">None for these axes.</p>'))
