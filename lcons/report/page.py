"""The page a report is: HTML sections around interactive plotly figures, PNG figures and tables, in one file.

plotly.js is inlined once in the head and every figure is a div plus its JSON, drawn by one script,
so the file opens offline; tables are sorted, filtered and paged by a few lines of plain JavaScript.
"""

from __future__ import annotations

import base64
import html
import io
import json
import os
import re
import secrets
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path

import matplotlib
import matplotlib.colors
import matplotlib.pyplot as plt
import numpy as np
import plotly.graph_objects as go
import plotly.offline

from .. import __version__
from ..plot.figures import STYLE

#: resolution of the embedded PNG figures (the files `lcons plot` writes are 300 dpi: too heavy for a page)
PNG_DPI = 150
#: rows a table shows per page, the first at first: the DOM holds one page, because a browser lays out
#: 1000 rows of a sweep's 27 columns in about 0.5 s and 10^4 in about 9 s (headless Chromium, 2 cores)
PAGE_SIZES = (100, 1000)

#: agents' colours: matplotlib's default cycle, so a figure's agent 3 is the static figure's agent 3
COLORS = tuple(matplotlib.colors.to_hex(c) for c in matplotlib.rcParamsDefault["axes.prop_cycle"].by_key()["color"])

#: a small template of our own: plotly's default one would be repeated, 6 kB of it, in every figure's JSON
TEMPLATE = go.layout.Template(layout=dict(
    font=dict(family="sans-serif", size=12), plot_bgcolor="white", paper_bgcolor="white", colorway=list(COLORS),
    hovermode="closest", margin=dict(l=70, r=20, t=50, b=50),
    xaxis=dict(showgrid=True, gridcolor="#e6e6e6", zeroline=False, showline=True, linecolor="#888", ticks="outside",
               mirror=True, automargin=True),
    yaxis=dict(showgrid=True, gridcolor="#e6e6e6", zeroline=False, showline=True, linecolor="#888", ticks="outside",
               mirror=True, automargin=True, exponentformat="power"),
    legend=dict(groupclick="togglegroup"),
))

#: what every figure is drawn with: no plotly logo nor "share" button (both lead off the page), resizing with the window
PLOT_CONFIG = {"displaylogo": False, "showSendToCloud": False, "modeBarButtonsToRemove": ["sendChartToCloud"],
               "responsive": True, "toImageButtonOptions": {"format": "png", "scale": 2}}

_GREEK = {name: chr(code) for name, code in [
    ("alpha", 0x3B1), ("beta", 0x3B2), ("gamma", 0x3B3), ("delta", 0x3B4), ("epsilon", 0x3B5), ("zeta", 0x3B6),
    ("eta", 0x3B7), ("theta", 0x3B8), ("kappa", 0x3BA), ("lambda", 0x3BB), ("mu", 0x3BC), ("nu", 0x3BD), ("xi", 0x3BE),
    ("pi", 0x3C0), ("rho", 0x3C1), ("sigma", 0x3C3), ("tau", 0x3C4), ("phi", 0x3C6), ("chi", 0x3C7), ("psi", 0x3C8),
    ("omega", 0x3C9), ("Delta", 0x394), ("Sigma", 0x3A3), ("Psi", 0x3A8), ("Omega", 0x3A9)]}
_TEX_WORDS = {**_GREEK, "|": "\u2016", "sum": "\u03a3", "cdot": "\u00b7", "times": "\u00d7"}


def escape(text) -> str:
    """Text from a file or a trace, safe as HTML text and as an attribute value."""
    return html.escape(str(text), quote=True)


def plain(label: str) -> str:
    """A figure label in matplotlib's mathtext (``$\\omega_1$``, ``$K_p$ [1]``) as plotly text: the
    page has no MathJax (it would have to be fetched), so Greek letters become Unicode and
    sub- and superscripts plotly's <sub>/<sup>. Everything else is escaped."""
    def text(part: str) -> str:  # a unit's power (m/s^2) raised; plotly reads &lt; &gt; &amp; but not every entity
        return re.sub(r"\^(-?\d+)", r"<sup>\1</sup>", html.escape(part, quote=False))

    def math(match: re.Match) -> str:
        body = text(match.group(1))
        body = re.sub(r"\\([A-Za-z]+|\|)", lambda m: _TEX_WORDS.get(m.group(1), m.group(1)), body)
        body = re.sub(r"_\{([^}]*)\}|_(\w)", lambda m: f"<sub>{m.group(1) or m.group(2)}</sub>", body)
        return re.sub(r"\^\{([^}]*)\}|\^(\w)", lambda m: f"<sup>{m.group(1) or m.group(2)}</sup>", body)

    parts = re.split(r"(\$[^$]*\$)", str(label))
    return "".join(math(re.match(r"\$(.*)\$", p, re.S)) if p.startswith("$") and len(p) > 1 else text(p) for p in parts)


def finite(values) -> np.ndarray:
    """Floats for a figure: inf (a diverged run) becomes NaN, which plotly draws as a gap."""
    x = np.asarray(values, dtype=float)
    return np.where(np.isfinite(x), x, np.nan)


def finite32(values) -> np.ndarray:
    """:func:`finite` in float32 (the page shows 4 digits; it halves a figure's data): values past
    float32's range (a diverging run's 1e300) are gaps too, not infinities."""
    with np.errstate(over="ignore", invalid="ignore"):
        x = np.asarray(values, dtype=float).astype(np.float32)
    return np.where(np.isfinite(x), x, np.float32(np.nan))


def positive(values) -> np.ndarray:
    """Values for a log axis: zeros and negatives (round-off) are left out, as gaps."""
    x = finite(values)
    with np.errstate(invalid="ignore"):
        return np.where(x > 0, x, np.nan)


def png_image(fig, alt: str) -> str:
    """A matplotlib figure as an embedded PNG (rendered in memory, under lcons.plot's STYLE), closed."""
    buffer = io.BytesIO()
    try:
        with plt.rc_context(STYLE):
            fig.savefig(buffer, format="png", dpi=PNG_DPI)
    finally:
        plt.close(fig)
    data = base64.b64encode(buffer.getvalue()).decode("ascii")
    return f'<img class="static" alt="{escape(alt)}" src="data:image/png;base64,{data}">'


def key_value_table(rows: list[tuple[str, object]]) -> str:
    """A two-column table of a record (names and values escaped)."""
    body = "".join(f"<tr><th>{escape(k)}</th><td>{escape(_cell(v))}</td></tr>" for k, v in rows)
    return f'<table class="record">{body}</table>'


def _cell(value) -> str:
    if isinstance(value, float):
        return f"{value:.6g}"
    return "" if value is None else str(value)


def preformatted(text: str) -> str:
    return f"<pre>{escape(text)}</pre>"


def _script_json(value) -> str:
    """JSON inside a <script> element: '<', '>' and '&' only occur in strings, where \\u escapes mean the same."""
    text = value if isinstance(value, str) else json.dumps(value, allow_nan=False, separators=(",", ":"))
    return text.replace("<", "\\u003c").replace(">", "\\u003e").replace("&", "\\u0026")


@dataclass
class Table:
    """Rows for the sortable table: columns, a kind per column ("number", "text" or "link") and the
    rows as JSON text (a list of lists; numbers, strings, null), so 10^4 rows need not be HTML."""

    columns: list[str]
    kinds: list[str]
    rows_json: str
    count: int
    titles: list[str] = field(default_factory=list)  #: hover text of each header (the key's words)


@dataclass
class Page:
    """A report page under construction: sections in order, figures numbered as they are added."""

    title: str
    source: Path
    kind: str  #: "run" or "sweep"
    sections: list[tuple[str, str, str]] = field(default_factory=list)  #: (anchor, heading, HTML)
    _figures: int = 0
    _tables: int = 0

    def section(self, heading: str, body: str) -> None:
        anchor = re.sub(r"[^a-z0-9]+", "-", heading.lower()).strip("-") or f"s{len(self.sections)}"
        self.sections.append((anchor, heading, body))

    def figure(self, fig: go.Figure, caption: str = "") -> str:
        """An interactive figure: a div and its JSON (plotly escapes '<' in it), drawn by the page's script."""
        self._figures += 1
        fig_id = f"figure-{self._figures}"
        fig.update_layout(template=TEMPLATE)
        spec = fig.to_json(validate=False)  # numpy arrays as typed base64 ("bdata"): small, and NaN is no JSON issue
        note = f'<p class="caption">{caption}</p>' if caption else ""
        return (f'<div class="figure"><div class="lcons-plot" id="{fig_id}" data-spec="{fig_id}-spec"></div>{note}'
                f'<script type="application/json" id="{fig_id}-spec">{_script_json(spec)}</script></div>')

    def table(self, table: Table, caption: str = "") -> str:
        """The sortable, filterable, paged table: the rows as JSON, rendered by the page's script."""
        self._tables += 1
        table_id = f"table-{self._tables}"
        meta = {"columns": table.columns, "kinds": table.kinds, "titles": table.titles or table.columns}
        note = f'<p class="caption">{caption}</p>' if caption else ""
        sizes = "".join(f'<option value="{k}">{k}</option>' for k in PAGE_SIZES)
        return (f'<div class="lcons-table" id="{table_id}" data-rows="{table.count}" data-page="{PAGE_SIZES[0]}">{note}'
                '<div class="controls"><input type="search" class="filter" placeholder="filter rows: words all in a row" '
                f'aria-label="filter rows"> <label>rows per page <select class="page-size">{sizes}</select></label> '
                '<button type="button" class="previous">previous</button> <button type="button" class="next">next</button> '
                '<span class="status"></span></div><div class="scroll"><table class="rows"><thead></thead><tbody></tbody>'
                f'</table></div><script type="application/json" class="meta">{_script_json(meta)}</script>'
                f'<script type="application/json" class="data">{_script_json(table.rows_json)}</script></div>')

    def render(self) -> str:
        written = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M:%S UTC")
        contents = "".join(f'<li><a href="#{a}">{escape(h)}</a></li>' for a, h, _ in self.sections)
        body = "".join(f'<section id="{a}"><h2>{escape(h)}</h2>{b}</section>' for a, h, b in self.sections)
        plotly_js = plotly.offline.get_plotlyjs().replace("</script", "<\\/script")  # (it has none: kept so)
        return (f'<!DOCTYPE html><html lang="en"><head><meta charset="utf-8"><title>{escape(self.title)}</title>'
                f'<meta name="viewport" content="width=device-width, initial-scale=1"><style>{_CSS}</style>'
                f"<script>{plotly_js}</script></head><body><header><h1>{escape(self.title)}</h1>"
                f'<p class="meta">{escape(self.kind)} report of <code>{escape(self.source)}</code>, written {written} by '
                f"lcons {escape(__version__)}</p><nav><ol>{contents}</ol></nav></header><main>{body}</main>"
                f"<script>{_SCRIPT}</script></body></html>")


def write_atomically(path: Path, text: str) -> Path:
    """Write ``text`` to ``path`` whole or not at all: a hidden file beside it, then a rename."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{secrets.token_hex(4)}.tmp")
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)  # the umask applies, as to any new file
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


_CSS = """
body{font-family:system-ui,sans-serif;margin:0 auto;max-width:1200px;padding:0 1.5em 3em;color:#222;line-height:1.4}
h1{font-size:1.6em;margin-bottom:.2em}h2{font-size:1.25em;border-bottom:1px solid #ccc;padding-bottom:.2em;margin-top:2em}
p.meta{color:#666;margin-top:0}nav ol{columns:3;font-size:.9em}code,pre{font-family:ui-monospace,monospace;font-size:.85em}
pre{background:#f6f6f6;border:1px solid #ddd;padding:.8em;overflow:auto;max-height:40em}
table.record{border-collapse:collapse;font-size:.9em}table.record th{text-align:left;padding:.15em 1em .15em 0;
vertical-align:top;color:#555;font-weight:normal;white-space:nowrap}
table.record td{padding:.15em 1em .15em 0;word-break:break-word}
.figure{margin:1em 0 2em}.caption{color:#555;font-size:.9em;margin:.3em 0}.note{color:#555;font-size:.9em}
img.static{max-width:100%;margin:.5em 1em .5em 0;vertical-align:top;border:1px solid #eee}
.lcons-table .controls{margin:.5em 0;font-size:.9em}.lcons-table .filter{width:22em}.lcons-table .status{color:#555}
.lcons-table .scroll{overflow:auto;max-height:45em;border:1px solid #ddd}
table.rows{border-collapse:collapse;font-size:.8em;white-space:nowrap}
table.rows th{position:sticky;top:0;background:#eee;cursor:pointer;padding:.3em .6em;text-align:left;user-select:none}
table.rows th[aria-sort=ascending]::after{content:" \\25B2"}table.rows th[aria-sort=descending]::after{content:" \\25BC"}
table.rows td{padding:.15em .6em;border-top:1px solid #eee}
table.rows td.number{text-align:right;font-variant-numeric:tabular-nums}
table.rows tr:hover td{background:#f3f7ff}
"""

#: draws every figure, then makes every table sortable (header click: ascending, then descending),
#: filterable (every word of the box in some cell of the row) and paged (the DOM holds one page: fast at 10^4 rows)
_SCRIPT = r"""
(function () {
  "use strict";
  var config = %CONFIG%;
  document.querySelectorAll(".lcons-plot").forEach(function (div) {
    try {
      var spec = JSON.parse(document.getElementById(div.dataset.spec).textContent);
      Plotly.newPlot(div, spec.data, spec.layout, config);
    } catch (err) {
      console.error("lcons report: figure " + div.id + " not drawn: " + err);
    }
  });
  function show(value) {
    if (value === null) return "";
    if (typeof value === "number") {
      if (Number.isInteger(value) && Math.abs(value) < 1e15) return String(value);
      return String(Number(value.toPrecision(6)));
    }
    return String(value);
  }
  function compare(a, b, numeric) {
    if (a === b) return 0;
    if (a === null) return 1;  // blanks last, either way round
    if (b === null) return -1;
    if (numeric) return a - b;
    return String(a).localeCompare(String(b), undefined, {numeric: true});
  }
  document.querySelectorAll(".lcons-table").forEach(function (box) {
    var meta = JSON.parse(box.querySelector("script.meta").textContent);
    var rows = JSON.parse(box.querySelector("script.data").textContent);
    var numeric = meta.kinds.map(function (k) { return k === "number"; });
    var text = rows.map(function (r) { return r.map(show).join("\u0001").toLowerCase(); });
    var order = rows.map(function (_, i) { return i; });
    var shown = order, page = 0, size = Number(box.dataset.page), sorted = -1, direction = 1;
    var head = box.querySelector("thead"), body = box.querySelector("tbody"), status = box.querySelector(".status");
    var tr = document.createElement("tr");
    meta.columns.forEach(function (name, c) {
      var th = document.createElement("th");
      th.textContent = name;
      th.title = meta.titles[c] + " (click to sort)";
      th.addEventListener("click", function () { sort(c); });
      tr.appendChild(th);
    });
    head.appendChild(tr);
    function sort(c) {
      direction = sorted === c ? -direction : 1;
      sorted = c;
      order.sort(function (i, j) {
        var r = compare(rows[i][c], rows[j][c], numeric[c]);
        if (rows[i][c] !== null && rows[j][c] !== null) r *= direction;
        return r || i - j;
      });
      head.querySelectorAll("th").forEach(function (th, k) {
        if (k === c) th.setAttribute("aria-sort", direction > 0 ? "ascending" : "descending");
        else th.removeAttribute("aria-sort");
      });
      filter();
    }
    function filter() {
      var words = box.querySelector(".filter").value.toLowerCase().split(/\s+/).filter(Boolean);
      shown = words.length ? order.filter(function (i) {
        return words.every(function (w) { return text[i].indexOf(w) >= 0; });
      }) : order.slice();
      page = 0;
      render();
    }
    function render() {
      var per = size, pages = Math.max(1, Math.ceil(shown.length / per));
      page = Math.min(Math.max(page, 0), pages - 1);
      var from = page * per, to = Math.min(shown.length, from + per);
      var fragment = document.createDocumentFragment();
      for (var k = from; k < to; k++) {
        var row = rows[shown[k]], line = document.createElement("tr");
        for (var c = 0; c < row.length; c++) {
          var td = document.createElement("td");
          if (numeric[c]) td.className = "number";
          if (meta.kinds[c] === "link" && row[c] !== null) {
            var a = document.createElement("a");
            a.href = row[c];
            a.textContent = "trace";
            td.appendChild(a);
          } else {
            td.textContent = show(row[c]);
          }
          line.appendChild(td);
        }
        fragment.appendChild(line);
      }
      body.replaceChildren(fragment);
      status.textContent = (shown.length ? "rows " + (from + 1) + "\u2013" + to + " of " + shown.length : "no rows") +
        (shown.length < rows.length ? " (filtered from " + rows.length + ")" : "") +
        (pages > 1 ? ", page " + (page + 1) + " of " + pages : "");
      box.dataset.shown = String(shown.length);
    }
    box.querySelector(".filter").addEventListener("input", filter);
    box.querySelector(".page-size").addEventListener("change", function (e) {
      size = Number(e.target.value);
      render();
    });
    box.querySelector(".previous").addEventListener("click", function () { page -= 1; render(); });
    box.querySelector(".next").addEventListener("click", function () { page += 1; render(); });
    filter();
  });
})();
""".replace("%CONFIG%", json.dumps(PLOT_CONFIG))
