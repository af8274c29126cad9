"""The ``lcons`` command line: thin typer commands over the library API.

Exit codes: 0 ok; 1 the run failed (diverged: the trace is kept, marked so; or the trace could
not be written: nothing is left); 2 usage or input error (one line ``FILE:LINE: key.path:
message``, nothing written), a file that is not an lcons trace, or an output another run holds;
3 ``check`` found a difference; 128 + N stopped by signal N (130 Ctrl-C, 143 SIGTERM, 129 SIGHUP:
the trace so far is kept, marked ``interrupted``).
"""

from __future__ import annotations

import gc
import os
import sys
from pathlib import Path
from typing import List, Optional

import typer

from . import __version__

EXIT_FAILED, EXIT_INPUT, EXIT_DIFFERENT = 1, 2, 3

app = typer.Typer(
    name="lcons",
    help="Consensus of mechanical systems on Lie groups: run scenarios, write HDF5 traces, plot them.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    # help as written: rich's markup (typer's default) reads "[default: ...]" as a tag and drops it
    rich_markup_mode=None,
)


def _print_version(value: bool) -> None:
    if value:
        typer.echo(f"lcons {__version__}")
        raise typer.Exit()


@app.callback(invoke_without_command=True)
def main(
    version: bool = typer.Option(
        False, "--version", callback=_print_version, is_eager=True, help="Print the version and exit."
    ),
) -> None:
    """Consensus of mechanical systems on Lie groups."""


def _fail(message: str, code: int = EXIT_INPUT) -> None:
    typer.echo(message, err=True)
    raise typer.Exit(code)


def _load(config: Path, overrides: list[str]):
    from .scenario.source import ScenarioError, load_source

    try:
        source = load_source(config)  # a hostile file is refused before the numerics are imported (~0.7 s)
        from .scenario.build import build_overridden

        return build_overridden(source, overrides)
    except ScenarioError as exc:
        _fail(str(exc))


@app.command()
def run(
    config: Path = typer.Argument(..., help="Scenario file (YAML)."),
    output: Optional[Path] = typer.Option(None, "-o", "--output", help="Directory for trace.h5 [default: results/<name>/]."),
    overrides: List[str] = typer.Option([], "--set", help="Override a key: --set integrator.dt=5e-4 (value is YAML)."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace an existing trace.h5 in the output directory."),
) -> None:
    """Run a scenario and write its HDF5 trace."""
    from .interrupts import stop_handlers

    with stop_handlers():  # SIGTERM and SIGHUP stop the run as Ctrl-C does
        _run(config, output, overrides, overwrite)


def _run(config: Path, output: Optional[Path], overrides: list[str], overwrite: bool) -> None:
    import signal

    from .interrupts import signal_of

    built = _load(config, overrides)
    from .runner import default_output_dir
    from .runner import run as run_scenario
    from .trace import OutputConflict, TraceWriteError

    out_dir = output if output is not None else default_output_dir(built)
    target = out_dir / "trace.h5"
    for warning in built.warnings:
        typer.echo(f"warning: {warning}", err=True)
    p = built.problem
    # a rough count of agent-steps: fixed steps, or (adaptive) ~10 stages per record
    steps = p.t_final / p.output_dt * 10 if p.adaptive and p.output_dt else (1e3 if p.adaptive else p.t_final / p.dt)
    def notice(message: str) -> None:
        typer.echo(f"lcons: {message}", err=True)

    progress = None
    if sys.stdout.isatty() and steps * p.law.agents.n > 2e5:
        progress = _progress_bar(built.problem.t_final)
    try:
        if progress is not None:
            with progress as (bar, task):
                summary = run_scenario(built, out_dir, str(config), on_record=lambda t: bar.update(task, completed=t),
                                       overwrite=overwrite, notify=notice)
        else:
            summary = run_scenario(built, out_dir, str(config), overwrite=overwrite, notify=notice)
    except OutputConflict as exc:
        _fail(str(exc))
    except TraceWriteError as exc:
        _fail(str(exc), EXIT_FAILED)
    except OSError as exc:
        _fail(f"{target}: cannot write the trace: {exc.strerror or exc}", EXIT_FAILED)
    except KeyboardInterrupt as exc:
        signum = signal_of(exc)
        _fail(f"{target}: interrupted ({signal.Signals(signum).name}) before the first record; nothing written",
              128 + signum)
    for line in summary.lines():
        typer.echo(line)
    if summary.stopped_by is not None:  # the signal came while the finished trace was being saved
        typer.echo(f"{target}: stopped ({summary.stopped_by}) after the trace was written", err=True)
        raise typer.Exit(128 + signal.Signals[summary.stopped_by])
    if summary.status == "diverged":
        raise typer.Exit(EXIT_FAILED)
    if summary.status == "interrupted":
        raise typer.Exit(128 + signal.Signals[summary.interrupt_signal or "SIGINT"])


class _progress_bar:
    """A rich progress bar over simulated time, as a context manager yielding ``(bar, task)``."""

    def __init__(self, t_final: float):
        from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

        self.bar = Progress(TextColumn("t = {task.completed:.2f} / {task.total:g} s"), BarColumn(), TimeRemainingColumn())
        self.t_final = t_final

    def __enter__(self):
        self.bar.__enter__()
        return self.bar, self.bar.add_task("run", total=self.t_final)

    def __exit__(self, *exc):
        return self.bar.__exit__(*exc)


def _is_sweep(config: Path) -> bool:
    from .scenario.source import ScenarioError, load_source

    try:
        source = load_source(config)
    except ScenarioError as exc:
        _fail(str(exc))  # unreadable either way: said at once, before the numerics are imported
    from .sweep.spec import is_sweep_file

    return is_sweep_file(source)


_WORKERS_HELP = ("A local cluster of N worker processes [default: start in this process; one worker per core "
                 "once the rest is estimated at more than 4 s].")
_MAX_MEMBERS_HELP = "Refuse a sweep of more members [default: 10^7, lcons.sweep.spec.MAX_MEMBERS]."


def _load_plan(config: Path, overrides: list[str], max_members: int | None = None):
    _is_sweep(config)  # a hostile file is refused before the numerics are imported
    from .scenario import ScenarioError
    from .sweep import MAX_MEMBERS, load_plan

    try:
        return load_plan(config, overrides, max_members or MAX_MEMBERS)
    except ScenarioError as exc:
        _fail(str(exc))


@app.command()
def validate(
    config: Path = typer.Argument(..., help="Scenario or sweep file (YAML)."),
    overrides: List[str] = typer.Option([], "--set", help="Override a key, as for run."),
    max_members: Optional[int] = typer.Option(None, "--max-members", min=1, help=_MAX_MEMBERS_HELP),
) -> None:
    """Check a scenario, then show which theorem covers it and whether it starts in the certified set.

    For a sweep file: check every member, then show the member count and the axes."""
    if _is_sweep(config):
        plan = _load_plan(config, overrides, max_members)
        from .sweep import describe

        rows = describe(plan)
        width = max(len(k) for k, _ in rows)
        typer.echo(f"{config}: valid")
        for key, value in rows:
            typer.echo(f"  {key:<{width}}  {value}")
        return
    built = _load(config, overrides)
    from .runner import validation_rows

    rows = validation_rows(built)
    width = max(len(k) for k, _ in rows)
    typer.echo(f"{config}: valid")
    for key, value in rows:
        typer.echo(f"  {key:<{width}}  {value}")
    for warning in built.warnings:
        typer.echo(f"warning: {warning}", err=True)


@app.command()
def sweep(
    config: Path = typer.Argument(..., help="Sweep file (YAML)."),
    output: Optional[Path] = typer.Option(None, "-o", "--output", help="Directory [default: results/sweeps/<name>/]."),
    workers: Optional[int] = typer.Option(None, "--workers", min=1, help=_WORKERS_HELP),
    scheduler: Optional[str] = typer.Option(
        None, "--scheduler", help="A Dask scheduler (tcp://host:8786) [default: $DASK_SCHEDULER_ADDRESS, else a local cluster]."),
    resume: bool = typer.Option(False, "--resume", help="Run only the members without a result row."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Discard the directory's results and start again."),
    overrides: List[str] = typer.Option(
        [], "--set", help="Override a key: a sweep key (monte_carlo.count=10) or a scenario key (integrator.t_final=5)."),
    dry_run: bool = typer.Option(False, "--dry-run", help="List the members (a sample past a screenful) and exit."),
    every: bool = typer.Option(False, "--all", help="With --dry-run: list every member."),
    max_members: Optional[int] = typer.Option(None, "--max-members", min=1, help=_MAX_MEMBERS_HELP),
) -> None:
    """Run every member of a sweep (in this process, then on Dask); one Parquet row per member in DIR/results/."""
    from .interrupts import stop_handlers

    if every and not dry_run:
        _fail("--all lists members: it goes with --dry-run")
    with stop_handlers():
        _sweep(config, output, workers, scheduler, resume, overwrite, overrides, dry_run, max_members, every)


def _sweep(config, output, workers, scheduler, resume, overwrite, overrides, dry_run, max_members, every=False) -> None:
    import signal

    if resume and overwrite:
        _fail("--resume and --overwrite: choose one")
    plan = _load_plan(config, overrides, max_members)
    from .sweep.engine import run_sweep
    from .sweep.plan import default_directory, dry_run_indices, member_rows
    from .sweep.results import SweepDirectory, SweepDirectoryError

    if dry_run:
        indices, note = dry_run_indices(plan, every)
        if note is not None:
            typer.echo(note)
        typer.echo("\t".join(["member", "uid", *plan.axes, "seed"]))
        for row in member_rows(plan, indices):
            typer.echo("\t".join(str(x) for x in row))
        return
    out_dir = output if output is not None else default_directory(plan)
    try:
        directory = SweepDirectory(out_dir, plan, resume=resume, overwrite=overwrite)
    except SweepDirectoryError as exc:
        _fail(str(exc))
    bar = _SweepBar(len(plan))
    try:
        try:
            counts = run_sweep(plan, directory, workers, scheduler, on_start=bar.start, on_progress=bar.update)
        except SweepDirectoryError as exc:
            _fail(str(exc))
        except OSError as exc:
            _fail(f"{out_dir}: {exc.strerror or exc}", EXIT_FAILED)
    finally:
        bar.stop()
        directory.close()
    typer.echo(f"{counts.done} of {counts.total} members have rows ({counts.already} before this run): "
               f"{counts.completed} completed, {counts.diverged} diverged, {counts.failed} failed; results {directory.results}")
    if counts.worker_peak_mb:
        peaks = sorted(counts.worker_peak_mb.values())
        typer.echo(f"peak memory per worker {peaks[0]:.0f}-{peaks[-1]:.0f} MiB")
    if counts.here_peak_mb is not None:
        typer.echo(f"peak memory of this process {counts.here_peak_mb:.0f} MiB")
    if counts.interrupted:
        typer.echo("interrupted: finished members are kept; lcons sweep --resume runs the rest", err=True)
        raise typer.Exit(128 + (counts.signal or signal.SIGINT))
    if counts.failed:
        raise typer.Exit(EXIT_FAILED)


class _SweepBar:
    """Progress of a sweep on stderr: members done, with counts of completed, diverged and failed."""

    def __init__(self, total: int):
        self.total = total
        self.progress = None
        self.task = None
        self.workers = 0

    def start(self, counts) -> None:
        self.workers = counts.workers
        if counts.workers:
            typer.echo(f"lcons: {counts.total - counts.already} members on {counts.workers} workers; "
                       f"dashboard {counts.dashboard}", err=True)
        else:
            from .sweep.engine import HERE_SECONDS

            typer.echo(f"lcons: {counts.total - counts.already} members, starting in this process (a local cluster "
                       f"starts if the rest is estimated at more than {HERE_SECONDS:g} s)", err=True)
        if sys.stderr.isatty():
            from rich.console import Console
            from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

            self.progress = Progress(BarColumn(), MofNCompleteColumn(), TextColumn("{task.description}"), TimeRemainingColumn(),
                                     console=Console(stderr=True))
            self.progress.start()
            self.task = self.progress.add_task("", total=counts.total, completed=counts.already)

    def update(self, counts) -> None:
        if counts.workers != self.workers:  # the rest on a local cluster
            self.workers = counts.workers
            line = (f"lcons: the other {counts.total - counts.done} members on {counts.workers} workers; "
                    f"dashboard {counts.dashboard}")
            if self.progress is not None:
                self.progress.console.print(line, highlight=False, markup=False)
            else:
                typer.echo(line, err=True)
        if self.progress is not None:
            self.progress.update(self.task, completed=counts.done,
                                 description=f"{counts.completed} completed, {counts.diverged} diverged, {counts.failed} failed")

    def stop(self) -> None:
        if self.progress is not None:
            self.progress.stop()


def _read(path: Path):
    from .trace import TraceFormatError, read_trace

    if not path.is_file():
        _fail(f"{path}: no such file" if not path.exists() else f"{path}: not a file")
    try:
        return read_trace(path)
    except TraceFormatError as exc:
        _fail(str(exc))
    except OSError as exc:
        _fail(f"{path}: not a readable HDF5 trace ({exc})")


@app.command()
def check(
    trace: Path = typer.Argument(..., help="Trace to check."),
    reference: Path = typer.Argument(..., help="Reference trace: every dataset in it is compared."),
    rtol: float = typer.Option(1e-9, "--rtol", help="Relative tolerance."),
    atol: float = typer.Option(1e-12, "--atol", help="Absolute tolerance."),
) -> None:
    """Compare a trace with a reference, dataset by dataset (time exactly); exit 3 if they differ."""
    import numpy as np

    from .trace import compare_traces

    if rtol < 0 or atol < 0:
        _fail("--rtol and --atol must be non-negative")
    results = compare_traces(_read(trace), _read(reference), rtol, atol)
    width = max((len(r.name) for r in results), default=4)
    for r in results:
        mark = "ok  " if r.ok else "DIFF"
        if not np.isfinite(r.tolerance_ratio) and r.note:
            detail = r.note
        elif r.max_abs == 0:
            detail = "identical"
        else:
            detail = f"max |a-b| {r.max_abs:.3g}; worst at {r.where}: {r.tolerance_ratio:.3g} x tolerance"
        typer.echo(f"{mark} {r.name:<{width}}  {detail}")
    bad = [r for r in results if not r.ok]
    typer.echo(f"{len(results) - len(bad)} of {len(results)} datasets agree (rtol {rtol:g}, atol {atol:g})")
    if bad:
        raise typer.Exit(EXIT_DIFFERENT)


@app.command()
def plot(
    traces: List[Path] = typer.Argument(
        None, help="Traces, or sweep directories, to plot [default: the newest trace under results/]."),
    output: Optional[Path] = typer.Option(None, "-o", "--output", help="Directory for the figures [default: beside each trace]."),
    fmt: str = typer.Option("png", "--format", help="png, pdf or svg."),
) -> None:
    """Draw the paper's figures for one or more traces."""
    from .plot import plot_trace

    if fmt not in ("png", "pdf", "svg"):
        _fail(f"--format: {fmt!r} is not one of png, pdf, svg")
    if not traces:
        found = sorted(Path("results").glob("**/trace.h5"), key=lambda p: p.stat().st_mtime)
        if not found:
            _fail("results/: no trace.h5 to plot; run a scenario first or name a trace")
        traces = [found[-1]]
    for path in traces:
        if path.is_dir() and (path / "sweep.yaml").is_file():
            from .plot.sweep import SweepReadError, plot_sweep

            try:
                for written in plot_sweep(path, output, fmt):
                    typer.echo(str(written))
            except SweepReadError as exc:
                _fail(str(exc))
            continue
        trace = _read(path)
        out_dir = output if output is not None else path.parent
        if output is not None and len(traces) > 1:
            out_dir = output / path.parent.name
        for written in plot_trace(trace, out_dir, fmt):
            typer.echo(str(written))


@app.command()
def report(
    path: Path = typer.Argument(..., help="A run directory (holding trace.h5), a trace, or a sweep directory "
                                          "(holding sweep.yaml)."),
    output: Optional[Path] = typer.Option(None, "-o", "--output",
                                          help="The page (default: report.html in the run's or the sweep's directory)."),
) -> None:
    """Write one self-contained HTML page of a run or a sweep: its record, interactive figures, tables; it opens offline."""
    from .report import ReportError, ReportWriteError, write_report

    try:
        written = write_report(path, output)
    except ReportWriteError as exc:
        _fail(str(exc), EXIT_FAILED)
    except ReportError as exc:
        _fail(str(exc))
    typer.echo(str(written))


def _member_trace(directory: Path, member: Optional[int]) -> Path:
    """The kept trace of ``member`` of the sweep in ``directory`` (default: the first kept one)."""
    kept = sorted((directory / "traces").glob("member-*/trace.h5"))
    if not kept:
        _fail(f"{directory}: the sweep kept no traces (keep_traces: true, or failed, in its sweep file keeps them)")
    if member is None:
        return kept[0]
    path = directory / "traces" / f"member-{member:07d}" / "trace.h5"
    if not path.is_file():
        numbers = [int(p.parent.name.removeprefix("member-")) for p in kept]
        shown = ", ".join(str(k) for k in numbers[:8]) + (", ..." if len(numbers) > 8 else "")
        _fail(f"{directory}: member {member} has no kept trace; {len(numbers)} members have one: {shown}")
    return path


@app.command()
def animate(
    path: Path = typer.Argument(..., help="A trace, its run directory, or a sweep directory (see --member)."),
    output: Optional[Path] = typer.Option(None, "-o", "--output",
                                          help="FILE.mp4 or FILE.gif [default: animation.mp4 beside the trace]."),
    fps: float = typer.Option(30.0, "--fps", help="Frames per second of video."),
    speed: Optional[float] = typer.Option(None, "--speed", help="Seconds of run per second of video "
                                          "[default: the whole run in about 10 s of video, or in --frames frames]."),
    frames: Optional[int] = typer.Option(None, "--frames",
                                         help="Frames [default: as fps and speed give; with --speed: at most]."),
    member: Optional[int] = typer.Option(None, "--member", min=0,
                                         help="Of a sweep directory: the member whose kept trace to animate "
                                              "[default: the first]."),
) -> None:
    """Animate a trace: the bodies shaped by their inertia, the links up at each instant, a clock."""
    from .interrupts import stop_handlers

    if path.is_dir() and (path / "sweep.yaml").is_file():
        path = _member_trace(path, member)
    elif member is not None:
        _fail(f"{path}: --member is for a sweep directory")
    elif path.is_dir():
        path = path / "trace.h5"
    with stop_handlers():
        _animate(path, output, fps, speed, frames)


def _animate(path: Path, output: Optional[Path], fps: float, speed: Optional[float], frames: Optional[int]) -> None:
    import signal

    from .interrupts import signal_of
    from .plot.animate import AnimationError, animate_trace

    trace = _read(path)
    output = output if output is not None else path.parent / "animation.mp4"
    bar = None
    try:
        if sys.stderr.isatty():
            from rich.console import Console
            from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeRemainingColumn

            bar = Progress(BarColumn(), MofNCompleteColumn(), TimeRemainingColumn(), console=Console(stderr=True))
            bar.start()
            task = bar.add_task("frames", total=None)
        done = animate_trace(trace, output, fps, speed, frames,
                             on_frame=(lambda k, n: bar.update(task, completed=k, total=n)) if bar is not None else None,
                             notify=lambda message: typer.echo(f"lcons: {message}", err=True))
    except AnimationError as exc:
        _fail(str(exc))
    except OSError as exc:
        _fail(f"{output}: cannot write the animation: {exc.strerror or exc}", EXIT_FAILED)
    except KeyboardInterrupt as exc:
        signum = signal_of(exc)
        _fail(f"{output}: interrupted ({signal.Signals(signum).name}); nothing written", 128 + signum)
    finally:
        if bar is not None:
            bar.stop()
    typer.echo(f"{done.path}: {done.frames} frames, {done.width} x {done.height}, {done.fps:.4g} fps ({done.format})")


def entry() -> None:
    """Console-script entry point; ``LCONS_DEBUG=1`` shows tracebacks of unexpected errors."""
    # headless figures: set here, not where lcons.plot is imported, so that a notebook keeps its inline backend
    os.environ.setdefault("MPLBACKEND", "Agg")
    try:
        app(prog_name="lcons")
    except Exception as exc:  # pragma: no cover - last resort, keep one line for users
        if os.environ.get("LCONS_DEBUG"):
            raise
        typer.echo(f"lcons: internal error: {exc.__class__.__name__}: {exc} (set LCONS_DEBUG=1 for a traceback)", err=True)
        sys.exit(EXIT_FAILED)
    finally:
        # the interpreter's last garbage collection walks every object numba, Dask and pandas made: a
        # sweep's exit took ~0.6 s, ~0.2 s with them frozen (measured). Everything lcons writes is
        # closed by now; atexit handlers still run, and objects still go as their references do
        gc.freeze()
