"""``lcons report PATH``: one self-contained HTML page of a run (a trace, or its directory) or of a sweep directory.

:func:`write_report` decides what PATH is, reads it (one-line :class:`ReportError` when it cannot)
and writes the page whole or not at all; ``page`` assembles it, ``trace`` and ``sweep`` fill it.
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["ReportError", "ReportWriteError", "write_report", "default_output"]

#: the page's name when no output is given
REPORT_NAME = "report.html"


class ReportError(ValueError):
    """PATH cannot be reported on, or the page cannot be written (one line: ``PATH: what is wrong``)."""


class ReportWriteError(ReportError):
    """The page cannot be written where asked (a directory there, no space, no permission): nothing is left."""


def _kind(path: Path) -> tuple[str, Path]:
    """("run", the trace) or ("sweep", the directory) for ``path``, or ReportError (a directory
    holding both sweep.yaml and trace.h5 is taken for the sweep: a run never writes sweep.yaml)."""
    if path.is_dir():
        if (path / "sweep.yaml").is_file():
            return "sweep", path
        if (path / "trace.h5").is_file():
            return "run", path / "trace.h5"
        raise ReportError(f"{path}: neither a run directory (no trace.h5) nor a sweep directory (no sweep.yaml)")
    if path.is_file():
        return "run", path
    raise ReportError(f"{path}: no such file or directory")


def default_output(path: Path) -> Path:
    """Where the page goes without ``-o``: ``report.html`` in a run's or a sweep's directory, beside a trace file."""
    kind, target = _kind(Path(path))
    return (target if kind == "sweep" else target.parent) / REPORT_NAME


def _read_trace(path: Path):
    from ..trace import TraceFormatError, read_trace

    try:
        return read_trace(path)
    except TraceFormatError as exc:  # a foreign file: the reader's own one line of what it lacks
        raise ReportError(str(exc)) from exc
    except OSError as exc:
        raise ReportError(f"{path}: not a readable HDF5 trace ({exc})") from exc


def _read_sweep(directory: Path):
    from ..plot.sweep import SweepReadError, read_sweep_results

    try:
        return read_sweep_results(directory)
    except SweepReadError as exc:
        raise ReportError(str(exc)) from exc


def _check_output(output: Path) -> None:
    """Refuse an output that cannot be written before the page is made (its figures take seconds)."""
    try:
        if output.is_dir():
            raise IsADirectoryError(21, "is a directory")
        parent = next((p for p in output.absolute().parents if p.exists()), None)  # made when the page is written
        if parent is not None and not (parent.is_dir() and os.access(parent, os.W_OK)):
            raise PermissionError(13, "the directory cannot be written" if parent.is_dir() else f"{parent} is not a directory")
    except OSError as exc:
        raise ReportWriteError(f"{output}: cannot write the report: {exc.strerror or exc}") from exc


def write_report(path: Path, output: Path | None = None) -> Path:
    """Write the report of ``path`` (a run directory holding trace.h5, a trace file, or a sweep
    directory holding sweep.yaml) to ``output`` (default :func:`default_output`); return where.

    Raises :class:`ReportError` (one line) for a path that is none of these, a file that is not an
    lcons trace, a sweep without result rows, or a page that cannot be written; nothing is left then.
    """
    from .page import Page, write_atomically

    path = Path(path)
    kind, target = _kind(path)
    output = Path(output) if output is not None else default_output(path)
    data = _read_trace(target) if kind == "run" else _read_sweep(target)
    _check_output(output)
    if kind == "run":
        from .trace import add_run

        page = Page(f"Run {data.attrs.get('name', target.parent.name)}", target, "run")
        add_run(page, data)
    else:
        from .sweep import add_sweep

        table, record = data
        page = Page(f"Sweep {record['sweep'].get('name', target.name)}", target, "sweep")
        add_sweep(page, target, table, record, output)
    try:
        return write_atomically(output, page.render())
    except OSError as exc:
        raise ReportWriteError(f"{output}: cannot write the report: {exc.strerror or exc}") from exc
