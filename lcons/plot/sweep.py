"""Figures of a sweep's result table: a metric against one swept axis, a heatmap over two, and, for
Monte Carlo sweeps, the fraction converged and the fraction certified against the initial spread
(the measured region of convergence next to the paper's certificate), with Wilson 95 % intervals.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import yaml

from .figures import STYLE

Z95 = 1.959963984540054


def wilson_interval(successes, trials, z: float = Z95) -> tuple[np.ndarray, np.ndarray]:
    """Wilson score interval of a binomial proportion (exact-coverage-like even at 0 and n)."""
    k, n = np.asarray(successes, dtype=float), np.asarray(trials, dtype=float)
    with np.errstate(invalid="ignore", divide="ignore"):
        p = k / n
        denom = 1 + z**2 / n
        centre = (p + z**2 / (2 * n)) / denom
        half = z * np.sqrt(p * (1 - p) / n + z**2 / (4 * n**2)) / denom
    return np.clip(centre - half, 0, 1), np.clip(centre + half, 0, 1)


class SweepReadError(ValueError):
    """A sweep directory whose rows cannot be read (one line): a record or a part that is not a
    sweep's, or no rows yet (:class:`NoResults`)."""


class NoResults(SweepReadError):
    """A sweep directory without result rows (yet)."""


def _one_line(exc: Exception) -> str:
    return " ".join(str(exc).split())


def _checked_record(record, path: Path) -> dict:
    """``record`` if it has the shape lcons writes (lcons.sweep.results.sweep_record), else SweepReadError."""
    def wrong(what: str) -> SweepReadError:
        return SweepReadError(f"{path}: not a sweep record ({what})")

    if not isinstance(record, dict) or not isinstance(record.get("sweep"), dict):
        raise wrong("no 'sweep' mapping")
    sweep = record["sweep"]
    for key in ("grid", "zip", "set", "converged", "monte_carlo"):
        if sweep.get(key) is not None and not isinstance(sweep[key], dict):
            raise wrong(f"sweep.{key} is not a mapping")
    if any(not isinstance(v, (int, float)) or isinstance(v, bool) for v in (sweep.get("converged") or {}).values()):
        raise wrong("sweep.converged holds a value that is not a number")
    if sweep.get("monte_carlo") and not isinstance(sweep["monte_carlo"].get("initial") or {}, dict):
        raise wrong("sweep.monte_carlo.initial is not a mapping")
    if not isinstance(record.get("members", 0), int) or isinstance(record.get("members"), bool):
        raise wrong("members is not a count")
    return record


def read_sweep_results(directory: Path) -> tuple[pd.DataFrame, dict]:
    """The result table (one row per member, by member) and the recorded sweep; SweepReadError (one
    line) where either cannot be read (the one reader: lcons plot, lcons report, lcons.load_sweep)."""
    import pyarrow as pa

    path = directory / "sweep.yaml"
    try:
        record = _checked_record(yaml.safe_load(path.read_text(encoding="utf-8")), path)
    except yaml.YAMLError as exc:
        raise SweepReadError(f"{path}: not a sweep record ({_one_line(exc)})") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise SweepReadError(f"{path}: cannot read it ({_one_line(exc)})") from None
    if not list((directory / "results").glob("part-*.parquet")):
        raise NoResults(f"{directory}: no result rows yet; run or resume the sweep first")
    try:
        table = pd.read_parquet(directory / "results")
    except (OSError, pa.ArrowException) as exc:
        raise SweepReadError(f"{directory / 'results'}: cannot read the result rows ({_one_line(exc)})") from None
    if table.empty or "member" not in table:
        raise NoResults(f"{directory}: no result rows yet; run or resume the sweep first")
    return table.sort_values("member").reset_index(drop=True), record


def _axes(record: dict) -> list[str]:
    sweep = record["sweep"]
    return list(sweep.get("grid", {})) + list(sweep.get("zip", {}))


def _fractions(groups) -> pd.DataFrame:
    out = groups.agg(n=("converged", "size"), converged=("converged", "sum"), certified=("certified", "sum"))
    out["p_converged"] = out["converged"] / out["n"]
    out["p_certified"] = out["certified"] / out["n"]
    return out


#: swept keys as axis labels, in words with units (a key not listed is shown as it is)
LABELS = {
    "monte_carlo.initial.max_angle_deg": "maximum initial angle [deg]",
    "monte_carlo.initial.max_omega_deg_s": "maximum initial rate [deg/s]",
    "controller.Kp": "$K_p$",
    "controller.KD": "$K_D$",
    "controller.R_diss": "dissipation $R$",
    "controller.P": "$P$",
    "controller.position_weight": "position weight",
    "controller.law": "law",
    "agents.alpha": "$\\alpha$",
    "agents.inertia": "inertia [kg m$^2$]",
    "group": "group",
    "objective": "objective",
    "integrator.method": "integrator",
    "integrator.t_final": "horizon [s]",
    "integrator.atol": "absolute tolerance",
    "graph.kind": "graph",
    "graph.failures.rate_hz": "link failure rate [Hz]",
    "graph.failures.mean_outage_s": "mean outage [s]",
    "agents.count": "agents",
    "integrator.dt": "time step [s]",
    "integrator.rtol": "relative tolerance",
    "communication.delay.seconds": "communication delay [s]",
    "communication.sample_period_s": "sample period [s]",
    "communication.jitter_s": "sample jitter [s]",
    "communication.noise.attitude_deg": "attitude noise std [deg]",
    "communication.noise.rate_deg_s": "rate noise std [deg/s]",
    "communication.noise.position_m": "position noise std [m]",
    "communication.noise.velocity_m_s": "velocity noise std [m/s]",
    "actuation.saturation.torque": "torque bound [N m]",
    "actuation.saturation.force": "force bound [N]",
}
#: swept keys after which the disagreement does not vanish: figures add its median at the end of the run
NOISE_PREFIX = "communication.noise"


#: a key's last part ends in its unit (lcons's naming rule for scenario keys): the unit as written
_UNIT_SUFFIXES = (("_deg_s", "deg/s"), ("_rad_s", "rad/s"), ("_m_s", "m/s"), ("_n_m", "N m"), ("_deg", "deg"),
                  ("_rad", "rad"), ("_hz", "Hz"), ("_ms", "ms"), ("_s", "s"), ("_m", "m"), ("_n", "N"))


def label(key: str) -> str:
    """The words an axis of ``key`` is labelled with: the table's, else the key's last part in
    words with the unit its name ends in (``...failures.mean_outage_s`` -> ``mean outage [s]``)."""
    if key in LABELS:
        return LABELS[key]
    last = key.rsplit(".", 1)[-1]
    for suffix, unit in _UNIT_SUFFIXES:
        if last.lower().endswith(suffix) and len(last) > len(suffix):
            return f"{last[: -len(suffix)].replace('_', ' ')} [{unit}]"
    return last.replace("_", " ")


def value_words(key: str, value) -> str:
    """How a legend names one value of ``key``: a law by its name and source, a group as written
    (``SO(3)``), a number in ``%g``."""
    if key == "controller.law" and isinstance(value, str):
        from ..objectives import law_title

        return law_title(value)
    if key == "group" and isinstance(value, str):
        from ..groups.registry import REGISTRY

        if value not in REGISTRY.names() or REGISTRY.entry(value).dimensioned:  # R^n's n is another key
            return value
        return REGISTRY.entry(value).group().title or value
    return f"{value:g}" if isinstance(value, float) else str(value)


def _geometric(values) -> bool:
    """Three or more distinct positive values in a geometric progression (a ``logspace`` grid)."""
    v = np.unique(np.asarray(values, dtype=float))
    v = v[np.isfinite(v)]
    if v.size < 3 or v[0] <= 0:
        return False
    ratios = v[1:] / v[:-1]
    return bool(np.allclose(ratios, ratios[0], rtol=1e-6))


def log_scale(values) -> bool:
    """Whether an axis over ``values`` is drawn on a log scale: a logspace grid, or a wide span (the
    static figures' rule and the report's)."""
    return _geometric(values) or _wide(values)


def _fraction_panel(ax, x, frame: pd.DataFrame, xlabel: str):
    series = [("converged", "converged", "o-")]
    if frame["certified"].sum() > 0:  # none anywhere (a switching graph: no theorem) would be a line of zeros
        series.append(("certified", "certified (in $S^k$)", "s--"))
    for column, label, style in series:
        lo, hi = wilson_interval(frame[column], frame["n"])
        p = frame[column] / frame["n"]
        ax.errorbar(x, p, yerr=[np.maximum(p - lo, 0), np.maximum(hi - p, 0)], fmt=style, ms=3, capsize=2, label=label)
    ax.set_ylim(-0.03, 1.03)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("fraction of members")
    ax.legend(loc="best")


def axis_figure(table: pd.DataFrame, axis: str, monte_carlo: bool):
    """One swept axis: fractions and settle times (Monte Carlo), or the settle time, against it."""
    if monte_carlo:
        fig, (ax, ax_t) = plt.subplots(2, 1, sharex=True, figsize=(3.5, 4.2), layout="constrained")
        frame = _fractions(table.groupby(axis))
        x = frame.index.to_numpy(dtype=float)
        _fraction_panel(ax, x, frame, "")
        ax.set_title(f"{len(table)} members, {int(frame['n'].iloc[0])} per point; 95 % Wilson intervals")
        settled = table[np.isfinite(table["settle_time_s"])].groupby(axis)["settle_time_s"]
        quartiles = [0.25, 0.5, 0.75]
        q = settled.quantile(quartiles).unstack() if len(settled) else pd.DataFrame(columns=quartiles)
        q = q.reindex(index=frame.index, columns=quartiles).astype(float)  # points where no one settled: gaps
        ax_t.plot(x, q[0.5], "o-", ms=3, label="median")
        ax_t.fill_between(x, q[0.25], q[0.75], alpha=0.25, lw=0, label="quartiles")
        ax_t.set_xlabel(label(axis))
        ax_t.set_ylabel("settle time [s]")
        ax_t.set_title("members that settled")
        ax_t.legend(loc="best")
        if log_scale(x):
            ax_t.set_xscale("log")
        return fig
    fig, ax = plt.subplots(figsize=(3.5, 2.6), layout="constrained")
    frame = table.sort_values(axis)
    ax.plot(frame[axis], frame["settle_time_s"], "o-", ms=3)
    if log_scale(frame[axis]):
        ax.set_xscale("log")
    ax.set_xlabel(label(axis))
    ax.set_ylabel("settle time [s]")
    ax.set_title("settle time (missing: never settled)")
    return fig


def heatmap_figure(table: pd.DataFrame, x: str, y: str, monte_carlo: bool):
    """Two swept axes: the median settle time over the grid, and for Monte Carlo the fraction
    converged beside it (the settle time over the members that settled)."""
    panels = [("converged", "mean", "fraction converged")] if monte_carlo else []
    panels.append(("settle_time_s", "median", "median settle time [s]"))
    fig, axs = plt.subplots(1, len(panels), figsize=(3.5 * len(panels), 2.8), layout="constrained", squeeze=False)
    for ax, (value, how, words) in zip(axs[0], panels):
        grid = table.groupby([y, x])[value].agg(how).unstack(x)
        mesh = ax.imshow(grid.to_numpy(dtype=float), origin="lower", aspect="auto", cmap="viridis")
        ax.grid(False)
        ax.set_xticks(range(len(grid.columns)), [f"{v:g}" for v in grid.columns], rotation=45)
        ax.set_yticks(range(len(grid.index)), [f"{v:g}" for v in grid.index])
        ax.set_xlabel(label(x))
        ax.set_ylabel(label(y))
        fig.colorbar(mesh, ax=ax, label=words)
        ax.set_title(f"{len(table)} members" if value == "converged" else "blank: never settled")
    return fig


def _wide(values) -> bool:
    """Positive values spanning more than 30x: drawn on a log scale."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    return v.size > 1 and np.min(v) > 0 and np.max(v) > 30 * np.min(v)


def input_unit(group) -> str:
    """The unit of ``|u|`` on ``group`` (its vocabulary's, or the parts' where they differ)."""
    units = tuple(dict.fromkeys(group.vocabulary.input))
    return units[0] if len(units) == 1 else " and ".join(units) + " mixed"


def comparison_figure(table: pd.DataFrame, lines: list[str], axis: str | None, monte_carlo: bool,
                      unit: str | None = None, steady: bool = False):
    """One line per combination of the ``lines`` axes (a text axis such as ``controller.law``, and any
    axis zipped or crossed with it): the fraction converged (Wilson intervals, Monte Carlo), the
    median settle time and the median peak torque, against the numeric ``axis`` (or at each value);
    ``steady``: also the median final disagreement (a noisy loop's steady state), on a log scale."""
    text = "_line"
    table = table.assign(_line=[", ".join(value_words(k, v) for k, v in zip(lines, row))
                                for row in table[lines].itertuples(index=False)])
    values = list(dict.fromkeys(table[text]))  # in the sweep's order
    panels = (["converged"] if monte_carlo else []) + ["settle_time_s", "peak_torque"] + \
        (["final_disagreement_deg"] if steady else [])
    peaks: list[float] = []
    fig, axs = plt.subplots(len(panels), 1, sharex=True, figsize=(3.5, 1.5 * len(panels) + 0.7), squeeze=False,
                            layout="constrained")
    for k, value in enumerate(values):
        rows = table[table[text] == value]
        groups = rows.groupby(axis) if axis is not None else rows.assign(_all=0).groupby("_all")
        x = groups.size().index.to_numpy(dtype=float) if axis is not None else np.array([float(k)])
        style = dict(marker="os^vD<>"[k % 7], ms=3, label=str(value))
        for ax, panel in zip(axs[:, 0], panels):
            if panel == "converged":
                frame = _fractions(groups)
                lo, hi = wilson_interval(frame["converged"], frame["n"])
                p = frame["converged"] / frame["n"]
                ax.errorbar(x, p, yerr=[np.maximum(p - lo, 0), np.maximum(hi - p, 0)], capsize=2, **style)
                ax.set_ylim(-0.03, 1.03)
                ax.set_ylabel("fraction converged")
            else:
                finite = rows[np.isfinite(rows[panel])] if panel in rows else rows.iloc[:0]
                med = (finite.groupby(axis) if axis is not None else finite.assign(_all=0).groupby("_all"))[panel].median()
                med = med.reindex(groups.size().index).astype(float)
                ax.plot(x, med.to_numpy(), "-" if axis is not None else "", **style)
                if panel == "peak_torque":
                    peaks.extend(med.to_numpy().tolist())
                peak = "median peak |u|" + (f" [{unit}]" if unit else "")
                ax.set_ylabel({"settle_time_s": "median settle time [s]", "peak_torque": peak,
                               "final_disagreement_deg": "median final\ndisagreement [deg]"}[panel])
    for ax, panel in zip(axs[:, 0], panels):
        if (panel == "peak_torque" and _wide(peaks)) or panel == "final_disagreement_deg":  # the medians drawn
            ax.set_yscale("log")
    if axis is not None:
        axs[-1, 0].set_xlabel(label(axis))
        if log_scale(table[axis]):
            axs[-1, 0].set_xscale("log")
    else:
        axs[-1, 0].set_xticks(range(len(values)), [str(v) for v in values])
        axs[-1, 0].set_xlabel(", ".join(label(k) for k in lines))
    axs[0, 0].legend(loc="best", title=", ".join(label(k) for k in lines))
    axs[0, 0].set_title(f"{len(table)} members" + ("; 95 % Wilson intervals" if monte_carlo else ""))
    return fig


def spread_figure(table: pd.DataFrame, bins: int = 12):
    """Monte Carlo: fractions converged and certified against the measured initial spread."""
    ok = table[np.isfinite(table["initial_spread_deg"])]
    edges = np.linspace(0, float(ok["initial_spread_deg"].max()) * (1 + 1e-9), bins + 1)
    which = np.clip(np.digitize(ok["initial_spread_deg"], edges) - 1, 0, bins - 1)
    frame = _fractions(ok.assign(bin=which).groupby("bin"))
    centres = 0.5 * (edges[:-1] + edges[1:])[frame.index.to_numpy()]
    fig, ax = plt.subplots(figsize=(3.5, 2.6), layout="constrained")
    _fraction_panel(ax, centres, frame, "initial spread: max edge distance [deg]")
    ax.set_title("region of convergence against the certificate")
    return fig


def _unit_of(record: dict) -> str | None:
    """The input unit of the sweep's base scenario's group (None where it cannot be told)."""
    from ..scenario.build import group_of

    base = record.get("base_file")
    try:
        group = group_of(yaml.safe_load(Path(base).read_text()), base) if base else None
    except (OSError, yaml.YAMLError):
        return None
    return None if group is None else input_unit(group)


@dataclass(frozen=True)
class Choice:
    """Which figures a sweep's axes call for (lcons plot's and lcons report's one rule)."""

    monte_carlo: bool
    numeric: list[str]  #: swept numeric axes with more than one value (a text or list axis has no scale)
    texts: list[str]  #: swept text axes with more than one value
    x: str | None  #: a comparison's numeric axis (the one with most values)
    lines: list[str]  #: a comparison's line axes
    steady: bool  #: a noise axis: the steady disagreement is a panel too

    @property
    def kind(self) -> str:
        """``comparison`` (a text axis such as the law: one line per value), ``axis``, ``heatmap`` or ``none``."""
        if self.texts:
            return "comparison"
        return "axis" if len(self.numeric) == 1 else "heatmap" if len(self.numeric) >= 2 else "none"


def choose(table: pd.DataFrame, record: dict) -> Choice:
    """The figures for ``table``'s swept axes: laws (or another text axis) compared, one line per
    combination, against the longest numeric axis; else one axis; else a heatmap over the first two."""
    swept = [a for a in _axes(record) if a in table.columns and table[a].nunique() > 1]
    numeric = [a for a in swept if pd.api.types.is_numeric_dtype(table[a]) and not pd.api.types.is_bool_dtype(table[a])]
    texts = [a for a in swept if pd.api.types.is_string_dtype(table[a]) or table[a].dtype == object]
    x = max(numeric, key=lambda a: table[a].nunique()) if texts and numeric else None
    lines = [a for a in swept if a != x] if texts else []
    return Choice(record["sweep"].get("monte_carlo") is not None, numeric, texts, x, lines,
                  any(a.startswith(NOISE_PREFIX) for a in _axes(record)))


def sweep_figures(table: pd.DataFrame, record: dict, choice: Choice | None = None) -> dict[str, plt.Figure]:
    """The figures the sweep's axes call for, by file name (without suffix), drawn under STYLE's context."""
    c = choice if choice is not None else choose(table, record)
    figures = {}
    if c.kind == "comparison":
        name = "sweep-" + "-".join(c.texts) + (f"-{c.x}" if c.x else "")
        figures[name] = comparison_figure(table, c.lines, c.x, c.monte_carlo, _unit_of(record), c.steady)
    elif c.kind == "axis":
        figures["sweep-" + c.numeric[0]] = axis_figure(table, c.numeric[0], c.monte_carlo)
    elif c.kind == "heatmap":
        figures[f"sweep-{c.numeric[0]}-{c.numeric[1]}"] = heatmap_figure(table, c.numeric[1], c.numeric[0], c.monte_carlo)
    if c.monte_carlo:
        figures["sweep-initial-spread"] = spread_figure(table)
    return figures


def plot_sweep(directory: Path, out_dir: Path | None = None, fmt: str = "png") -> list[Path]:
    """Every figure the sweep's axes call for, written beside its results (or into ``out_dir``)."""
    table, record = read_sweep_results(directory)
    out_dir = directory if out_dir is None else out_dir
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    with plt.rc_context(STYLE):
        for name, fig in sweep_figures(table, record).items():
            path = out_dir / f"{name}.{fmt}"
            fig.savefig(path, format=fmt)
            plt.close(fig)
            written.append(path)
    return written
