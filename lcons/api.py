"""lcons from Python (a notebook): run a scenario, run a sweep, open what they wrote, as xarray and pandas.

Each function is what a command does, over the same library code, so its numbers are the
command's; every input problem raises :class:`LconsError`, whose text is the command's one line
(``FILE:LINE: key.path: message``). docs/python.md is the user's guide.
"""

from __future__ import annotations

import contextlib
import copy
import tempfile
import warnings
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Mapping

import numpy as np

__all__ = ["LconsError", "LconsWarning", "Run", "load_sweep", "open_trace", "run", "sweep"]


class LconsError(Exception):
    """Bad input or an output that cannot be taken: the one line ``lcons`` would print (exit 2)."""


class LconsWarning(UserWarning):
    """What ``lcons`` prints as ``warning:`` or ``lcons:`` notes on stderr."""


@dataclass(frozen=True)
class Run:
    """What :func:`run` returns: the trace (``xarray.DataTree``, in memory) and the run's summary."""

    trace: Any
    summary: Any  #: lcons.runner.RunSummary: status, final disagreement, settle time, wall time, trace path

    def __iter__(self):  # trace, summary = lcons.run(...)
        return iter((self.trace, self.summary))


def open_trace(path: str | Path, load: bool = False):
    """The trace at ``path`` (a ``trace.h5`` or its run directory) as an ``xarray.DataTree``.

    Groups as in the file (``/agents``, ``/metrics``, ``/graph``, ``/reference``); every variable
    has ``units``, the root the run record (``tree.attrs``). Opened lazily (``load``: read into
    memory and close the file). A file that is not an lcons trace raises :class:`LconsError`.
    """
    import xarray as xr

    from .trace import TraceFormatError, open_checked

    path = Path(path)
    if path.is_dir() and (path / "trace.h5").is_file():
        path = path / "trace.h5"
    try:
        open_checked(path).close()
    except TraceFormatError as exc:
        raise LconsError(str(exc)) from None
    except OSError as exc:
        raise LconsError(f"{path}: {exc.strerror or exc}") from None
    tree = xr.open_datatree(path, engine="h5netcdf")
    for node in tree.subtree:
        for variable in node.variables.values():
            variable.attrs.pop("DIMENSION_LABELS", None)  # HDF5's own bookkeeping, shown as dims already
    if load:
        tree.load()
        tree.close()
    return tree


def load_sweep(directory: str | Path):
    """A sweep's rows (``pandas.DataFrame``, one per member, by member) with its record in ``.attrs``:
    ``sweep`` (the sweep as run), ``axes``, ``members``, ``base_file``, ``sweep_file``, ``directory``."""
    from .plot.sweep import SweepReadError, read_sweep_results

    directory = Path(directory)
    if not (directory / "sweep.yaml").is_file():
        raise LconsError(f"{directory}: not a sweep directory (no sweep.yaml)")
    try:
        table, record = read_sweep_results(directory)
    except SweepReadError as exc:
        raise LconsError(str(exc)) from None
    spec = record.get("sweep", {})
    table.attrs.update(record)
    table.attrs["axes"] = list(spec.get("grid") or {}) + list(spec.get("zip") or {})
    table.attrs["directory"] = str(directory)
    return table


def _plain(value):
    """numpy scalars and arrays as Python numbers and lists (the scenario schema's types)."""
    if isinstance(value, Mapping):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return _plain(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    return value


def _overrides(overrides) -> Mapping[str, Any]:
    if overrides is None:
        return {}
    if not isinstance(overrides, Mapping):
        raise LconsError(f"set: a mapping of key paths to values ({{'controller.Kp': 2.0}}), got {type(overrides).__name__}")
    return overrides


def _built(scenario: str | Path | Mapping, overrides: Mapping[str, Any] | None):
    from .scenario import ScenarioError, load_source
    from .scenario.build import build
    from .scenario.schema import schema_has_path
    from .scenario.source import Source, apply_value

    if not isinstance(scenario, (str, Path, Mapping)):
        raise LconsError(f"scenario: a file's path or a mapping of its keys, got {type(scenario).__name__}")
    overrides = _overrides(overrides)
    try:
        if isinstance(scenario, Mapping):
            source = Source(file="<scenario>", data=copy.deepcopy(_plain(dict(scenario))), lines={})
        else:
            source = load_source(scenario)
        for key, value in overrides.items():
            apply_value(source, key, _plain(value), schema_has_path)
        return build(source), source.file
    except ScenarioError as exc:
        raise LconsError(str(exc)) from None


def run(scenario: str | Path | Mapping, set: Mapping[str, Any] | None = None, output: str | Path | None = None,
        overwrite: bool = False) -> Run:
    """Run ``scenario`` (a YAML file or a mapping of the same keys) as ``lcons run`` does.

    ``set``: overrides by key path (``{"integrator.dt": 5e-4}``, values as Python objects).
    ``output``: a directory to keep ``trace.h5`` in; None writes nothing lasting (the trace is
    written to a temporary directory, read into memory and removed: the same file ``lcons run``
    writes, so the same numbers). Returns ``Run(trace, summary)``; a diverged or interrupted run
    is returned too, its status in ``summary.status``.
    """
    from .runner import run as run_scenario
    from .trace import OutputConflict

    built, file = _built(scenario, set)
    for warning in built.warnings:
        warnings.warn(warning, LconsWarning, stacklevel=2)

    def notice(message: str) -> None:
        warnings.warn(message, LconsWarning, stacklevel=3)

    with (tempfile.TemporaryDirectory(prefix="lcons-run-") if output is None else contextlib.nullcontext(output)) as out:
        try:
            summary = run_scenario(built, Path(out), file, overwrite=overwrite, notify=notice)
        except OutputConflict as exc:
            raise LconsError(str(exc)) from None
        trace = open_trace(summary.trace, load=output is None) if summary.trace is not None else None
        if output is None:
            summary = replace(summary, trace=None, in_memory=trace is not None)  # the file is gone with its directory
    return Run(trace, summary)


def _override_strings(overrides: Mapping[str, Any] | None) -> list[str]:
    """``{key: value}`` as the command's ``--set key=value`` (the value in YAML's flow style)."""
    import yaml

    out = []
    for key, value in _overrides(overrides).items():
        text = yaml.safe_dump(_plain(value), default_flow_style=True, allow_unicode=True).strip()
        out.append(f"{key}={text.removesuffix('...').strip()}")
    return out


def sweep(config: str | Path, output: str | Path | None = None, set: Mapping[str, Any] | None = None,
          workers: int | None = None, scheduler: str | None = None, resume: bool = False, overwrite: bool = False,
          dry_run: bool = False, max_members: int | None = None):
    """Run a sweep file as ``lcons sweep`` does; returns :func:`load_sweep` of its directory.

    The options are the command's: ``output`` (default ``results/sweeps/<name>``), ``set``
    (sweep or scenario keys), ``workers``, ``scheduler`` (a Dask address), ``resume``,
    ``overwrite``, ``max_members`` (default 10^7); ``dry_run`` returns the members (index, uid,
    axis values, seed) and runs nothing. A sweep stopped by Ctrl-C keeps its finished rows and returns them.
    """
    import pandas as pd

    from .scenario import ScenarioError
    from .sweep import MAX_MEMBERS, load_plan
    from .sweep.engine import run_sweep
    from .sweep.plan import default_directory, member_rows
    from .sweep.results import SweepDirectory, SweepDirectoryError

    if resume and overwrite:
        raise LconsError("resume and overwrite: choose one")
    if max_members is not None and (not isinstance(max_members, int) or max_members < 1):
        raise LconsError(f"max_members: a positive count, got {max_members!r}")
    try:
        plan = load_plan(config, _override_strings(set), MAX_MEMBERS if max_members is None else max_members)
    except ScenarioError as exc:
        raise LconsError(str(exc)) from None
    if dry_run:
        return pd.DataFrame(list(member_rows(plan)), columns=["member", "uid", *plan.axes, "seed"])
    out_dir = Path(output) if output is not None else default_directory(plan)
    try:
        directory = SweepDirectory(out_dir, plan, resume=resume, overwrite=overwrite)
    except SweepDirectoryError as exc:
        raise LconsError(str(exc)) from None
    try:
        counts = run_sweep(plan, directory, workers, scheduler)
    except SweepDirectoryError as exc:
        raise LconsError(str(exc)) from None
    finally:
        directory.close()
    if counts.interrupted:
        warnings.warn("interrupted: finished members are kept; sweep(..., resume=True) runs the rest", LconsWarning,
                      stacklevel=2)
    return load_sweep(out_dir)
