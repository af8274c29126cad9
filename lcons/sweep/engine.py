"""Where a sweep's tasks run: in the sweep's own process while what is left is short, then on a Dask
cluster (an embedded ``LocalCluster`` or a scheduler's address).

The science is :func:`lcons.sweep.members.run_members`, a plain function of (plan, member ids);
this module only packs members into tasks of about ``TASK_SECONDS`` (Dask costs ~1 ms a task),
keeps every worker busy, writes each finished task's rows as a Parquet part, and stops cleanly on
Ctrl-C (cancelling what is queued, keeping what finished).
"""

from __future__ import annotations

import logging
import os
import secrets
import time
from collections import deque
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Callable

from ..interrupts import deferred, signal_of, stopping
from .members import COLUMNS, base_row, batch_class, batch_size, batching, run_members
from .plan import Plan
from .results import SweepDirectory

if TYPE_CHECKING:
    from ..kernels.warm import SweepKind

#: seconds of work to pack into one task, and the bounds of a task's member count (the tail's
#: tasks shrink towards MIN_TAIL_MEMBERS as the last members are handed out)
TASK_SECONDS, FIRST_TASK_MEMBERS, MAX_TASK_MEMBERS, MIN_TAIL_MEMBERS = 1.0, 2, 4096, 16
#: the first task when members run in batches: one batch of this many (a batch of 32 members of
#: the paper's agents is ~0.1 s; one of 32 x 256 agents, the most a batch holds, a few seconds)
FIRST_BATCH_MEMBERS = 32


@dataclass
class SweepCounts:
    total: int
    already: int = 0  #: rows from an earlier run (--resume)
    completed: int = 0
    diverged: int = 0
    failed: int = 0
    interrupted: bool = False
    signal: int | None = None  #: the stop signal, when interrupted
    dashboard: str | None = None
    workers: int = 0
    parts: list = field(default_factory=list)
    worker_peak_mb: dict = field(default_factory=dict)  #: worker address -> peak resident memory (MiB)
    here_peak_mb: float | None = None  #: this process's peak resident memory (MiB), when tasks ran in it

    @property
    def done(self) -> int:
        return self.already + self.completed + self.diverged + self.failed


def connect(workers: int | None, scheduler: str | None):
    """A Dask client: to ``scheduler`` (or ``DASK_SCHEDULER_ADDRESS``), else to a new local cluster
    of ``workers`` single-threaded processes (default: one per core), forked from the server of
    :func:`start_worker_server` where the platform has one. Returns ``(client, cluster)``."""
    import dask
    from distributed import Client, LocalCluster

    address = scheduler or os.environ.get("DASK_SCHEDULER_ADDRESS")
    if address:
        return Client(address, timeout="30s"), None
    method = "spawn" if start_worker_server() is None else "forkserver"
    # Dask gives its worker processes MALLOC_TRIM_THRESHOLD_ (to hand memory back to the OS), which
    # also stops glibc adapting its mmap threshold: then every numpy temporary of a batch above
    # 128 KiB is mapped and unmapped, and batches ran 30 % slower (docs/decisions.md, Sweeps).
    # Workers import lcons as they start (lcons.sweep.worker): the first result comes ~0.7 s sooner;
    # forked from the server, they have it already. A worker the nanny restarts later is spawned.
    with dask.config.set({"distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None,
                          "distributed.worker.multiprocessing-method": method}):
        cluster = LocalCluster(n_workers=workers or os.cpu_count() or 1, threads_per_worker=1, processes=True,
                               dashboard_address=":0", silence_logs=logging.ERROR, preload=["lcons.sweep.worker"])
    return Client(cluster), cluster


#: what the local workers' fork server imports before it forks any: its SIGINT guard, Dask's worker,
#: and lcons with its kernels loaded (lcons.sweep.worker)
SERVER_PRELOAD = ("lcons.sweep._server", "distributed", "distributed.nanny", "lcons.sweep.worker")
#: when this process started the local workers' fork server (time.perf_counter()), if it has
_server_started: float | None = None


def start_worker_server(kinds: list[SweepKind] | None = None) -> float | None:
    """Start, if it is not running, the process local workers are forked from (multiprocessing's fork
    server), which imports :data:`SERVER_PRELOAD` in the background: a worker then starts in ~0.1 s
    with lcons and its kernels loaded (those of ``kinds`` of runs, a sweep's first point's, when given,
    else lcons.kernels.warm.load_for_sweep's default), where a spawned one imports them itself
    (~2.4 s), and closes at once. A server keeps the kinds it started with: a later sweep of another
    kind in this process has its workers load theirs on first use. The server has Dask's worker
    environment (one BLAS thread, a fixed hash seed; not MALLOC_TRIM_THRESHOLD_, see :func:`connect`)
    and lives until this process ends (a notebook's next sweep forks from it at once; it holds the
    lcons of its start). Returns the seconds until it is expected ready (:data:`SERVER_START_SECONDS`
    from its start), or None where the platform has no fork server (Windows): workers are then
    spawned."""
    global _server_started
    import multiprocessing
    import signal
    from multiprocessing import forkserver, resource_tracker

    if "forkserver" not in multiprocessing.get_all_start_methods():
        return None
    import dask
    import distributed.utils

    multiprocessing.get_context("forkserver").set_forkserver_preload(list(SERVER_PRELOAD))
    # Dask sets a fork server's preload of its own on its first use, importing pandas and more into this
    # process (0.4 s of a cluster's start) for a list that no longer matters once a server runs: marked
    # done (a private flag; were it renamed, Dask would only spend that time again)
    if hasattr(distributed.utils, "_forkserver_preload_set"):
        distributed.utils._forkserver_preload_set = True
    # the variables a Nanny sets before it starts a worker, as it reads them (the shell's win)
    spawn_env = dask.config.get("distributed.nanny.pre-spawn-environ")
    environ = {key: os.environ.get(key, str(value)) for key, value in spawn_env.items()
               if value is not None and key != "MALLOC_TRIM_THRESHOLD_"}
    if environ.get("PYTHONHASHSEED") in (None, "0"):
        environ["PYTHONHASHSEED"] = "6640"
    environ["LCONS_SWEEP_PID"] = str(os.getpid())  # whom the server lives for (lcons.sweep._server)
    if kinds is not None:
        from ..kernels.warm import SWEEP_KINDS, encode_kinds

        environ[SWEEP_KINDS] = encode_kinds(kinds)
    saved = {key: os.environ.get(key) for key in environ}
    os.environ.update(environ)  # the server's environment is this process's as it starts
    # the server starts with SIGINT blocked (a terminal's Ctrl-C reaches the whole process group, and
    # the interpreter's start-up and its first import take ~0.35 s); the resource tracker first, since
    # starting it unblocks the signals it blocks around its own start
    resource_tracker.ensure_running()
    mask = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT}) if hasattr(signal, "pthread_sigmask") else None
    running = _server_pid()
    try:
        forkserver.ensure_running()  # at once if it is running; a dead one is started again
    finally:
        if mask is not None:
            signal.pthread_sigmask(signal.SIG_SETMASK, mask)
        for key, value in saved.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value
    if _server_started is None or _server_pid() != running:  # started now (a dead one again: not ready)
        _server_started = time.perf_counter()
    return max(0.0, _server_started + SERVER_START_SECONDS - time.perf_counter())


def _server_pid() -> int | None:
    """The fork server's process id, as multiprocessing keeps it (private: None where it has no such
    attribute, and a restarted server is then taken as ready, which only costs waiting for it)."""
    from multiprocessing import forkserver

    return getattr(getattr(forkserver, "_forkserver", None), "_forkserver_pid", None)


def task_size(per_member: float | None, first: int, floor: int, remaining: int, workers: int,
              batched: bool = False) -> int:
    """Members in the next task: ``first`` until a cost is measured, then about ``TASK_SECONDS`` of
    them, never fewer than ``floor`` (a batch's first size) nor more than ``MAX_TASK_MEMBERS``; near the
    end smaller, so that the workers finish together (guided self-scheduling: half a worker's share
    of what remains; a whole share when members run in batches, where a task of half as many members
    costs about as much: measured, 49 members of gains-obj2 in tasks of 16 took 5.9 s, of 25 4.x s)."""
    size = first if per_member is None else int(min(MAX_TASK_MEMBERS, max(floor, TASK_SECONDS / max(per_member, 1e-6))))
    return min(size, max(MIN_TAIL_MEMBERS, -(-remaining // (workers if batched else 2 * workers))))


def run_sweep(plan: Plan, directory: SweepDirectory, workers: int | None = None, scheduler: str | None = None,
              on_start: Callable[[SweepCounts], None] | None = None,
              on_progress: Callable[[SweepCounts], None] | None = None) -> SweepCounts:
    """Run every member of ``plan`` without a row in ``directory``; rows are written as tasks finish.

    With ``workers`` or a scheduler (``scheduler`` or ``DASK_SCHEDULER_ADDRESS``) the members run on
    that cluster. Otherwise the first tasks run in this process, and a local cluster of one worker
    per core starts only once the rest is estimated at more than :data:`HERE_SECONDS` of work: a
    short sweep does not pay for a cluster's start and stop (:func:`run_here`)."""
    done = directory.check_resumable(plan, lambda m: plan.uid(plan.member(m)))
    todo = deque(i for i in range(len(plan)) if i not in done)
    counts = SweepCounts(total=len(plan), already=len(done))
    if not todo:
        return counts
    tasks = _Tasks(plan, directory, todo, counts, on_progress)
    try:
        if workers is None and not (scheduler or os.environ.get("DASK_SCHEDULER_ADDRESS")):
            if on_start is not None:
                on_start(counts)  # counts.workers == 0: in this process
            on_start = None
            run_here(tasks)
        if todo:
            _run_on_cluster(tasks, workers, scheduler, on_start)
    except KeyboardInterrupt as exc:
        counts.interrupted = True
        counts.signal = signal_of(exc)
    return counts


class _Tasks:
    """What the two places a task runs share: the members left (``todo``, handed out in order), the
    next task's size, and each finished task's rows written as a Parquet part and counted."""

    def __init__(self, plan: Plan, directory: SweepDirectory, todo: deque, counts: SweepCounts,
                 on_progress: Callable[[SweepCounts], None] | None):
        self.plan, self.directory, self.todo, self.counts, self.on_progress = plan, directory, todo, counts, on_progress
        self.traces = str(directory.traces) if plan.spec.keep_traces else None
        self.batched = batching(plan)
        #: seconds per member in the last task of members in batches (True) and alone (False): batches
        #: get cheaper per member as they grow, and one kind's cost says nothing of the other's (a
        #: link-failure study batches its static point's members and runs the others alone)
        self.per_member: dict[bool, float] = {}

    def together(self) -> bool:
        """Whether the next member runs in a batch."""
        return self._together(self.todo[0] // self.plan.count)

    def _together(self, point: int) -> bool:
        return self.batched and batch_class(self.plan, point) is not None

    def floor(self) -> int:
        """The fewest members the next task holds: a first batch's (batches of fewer cost about as much
        and were measured to keep a slow law's tasks alone), or one member alone."""
        if not self.together():
            return 1
        return max(FIRST_TASK_MEMBERS, min(FIRST_BATCH_MEMBERS, batch_size(self.plan, self.todo[0] // self.plan.count)))

    def take(self, workers: int, first_alone: int = FIRST_TASK_MEMBERS, limit: int | None = None,
             one_kind: bool = False) -> tuple[list[int], bool]:
        """The next task's member ids (at most ``limit``), and whether they run in batches; with
        ``one_kind`` (this process's tasks, whose points are built here anyway), members of the first's
        kind only: this process's tasks are sized by what a member of their kind cost here, and in the
        link-failure study a task sized by the static point's batched members (2.5 ms each) ran 326
        members alone after them (~17 ms each) and held this process 6 s while the workers waited. A
        cluster's tasks are not checked: each new point's kind would be built here."""
        together = self.together()
        # a first task of a few members alone (their cost is unknown), or one small batch
        first = self.floor() if together else first_alone
        # batched members cost less each the more of them run together: a task of batches never shrinks
        # below the first batch, or a slow law's cost measured alone would keep its tasks alone (one
        # member at a time, measured: 4 s each against 0.2-0.5 s in a batch of 26)
        size = task_size(self.per_member.get(together), first, first if together else 1, len(self.todo), workers, together)
        if limit is not None:
            size = min(size, limit)
        ids: list[int] = []
        point = None
        while self.todo and len(ids) < size:
            here = self.todo[0] // self.plan.count
            if here != point:
                if ids and one_kind and self._together(here) != together:
                    break
                point = here
            ids.append(self.todo.popleft())
        return ids, together

    def finished(self, rows: list[dict], together: bool) -> None:
        counts = self.counts
        with deferred():  # a stop while the part is written waits for it and its rows' counts (the summary's)
            counts.parts.append(self.directory.write_part(rows))
            for row in rows:
                status = row["status"] if row["status"] in ("completed", "diverged") else "failed"
                setattr(counts, status, getattr(counts, status) + 1)
        timed = [row["wall_time_s"] for row in rows if row.get("wall_time_s")]
        if timed:  # a failed task's rows have no times: keep the last estimate, do not size the next at 4096
            self.per_member[together] = sum(timed) / len(timed)
        if self.on_progress is not None:
            self.on_progress(counts)


#: seconds of work (one core's, estimated) below which a sweep's remaining members run in its own
#: process rather than on a new local cluster, which costs about this much to start and stop (2
#: spawned workers with their preload: 3.0 s to start, 0.8 s to close, measured); with W workers the
#: cluster would finish R seconds of work in about HERE_SECONDS + R / W, so below it this process is sooner
HERE_SECONDS = 4.0
#: seconds the local workers' fork server takes to import Dask's worker and lcons with its kernels
#: (3.4 s measured on the 2-core VM, cached kernels: 1.1 s and 2.4 s): once a cluster is decided, this
#: process runs the tasks that fit in them, and the workers are forked ready (0.2 s for two, against
#: 3.8 s from a cold server and 4.2 s spawned)
SERVER_START_SECONDS = 3.5


def run_here(tasks: _Tasks) -> None:
    """Run tasks in this process while the members left are estimated at :data:`HERE_SECONDS` or less
    (from what the tasks run here cost: kernel loading and point building included, so the estimate
    errs towards a cluster). The first task is one member alone or one first batch, so that a sweep of
    long members does not run two of them on one core before its cluster starts. Once the rest is
    estimated longer, the local workers' fork server starts (:func:`start_worker_server`, told the
    first point's kind of run) and this process goes on with the tasks that fit in the time it takes
    to be ready, by what a member of that kind (in batches, alone) cost here in its last task."""
    kinds = _load_kernels(_first_kinds(tasks.plan, tasks.todo[0] // tasks.plan.count))
    started, ran = time.perf_counter(), 0
    ready = None  # when the fork server will have loaded lcons, once the rest goes to a cluster
    cost: dict[bool, float] = {}  # seconds a member here, by kind, in its last task (wall, all included)
    while tasks.todo:
        limit = None
        if ready is not None:
            per, left = cost.get(tasks.together()), ready - time.perf_counter()
            # a kind not run here yet: one member alone measures it (a batch's first is too long to guess)
            limit = 0 if left <= 0 else 1 if per is None else int(left / per)
            if limit < tasks.floor():
                break
        task_started = time.perf_counter()
        ids, together = tasks.take(1, first_alone=1, limit=limit, one_kind=True)
        rows = run_members(tasks.plan, ids, tasks.traces)
        tasks.counts.here_peak_mb = peak_memory_mb()
        cost[together] = (time.perf_counter() - task_started) / len(ids)
        tasks.finished(rows, together)
        ran += len(ids)
        if ready is None and (time.perf_counter() - started) / ran * len(tasks.todo) > HERE_SECONDS:
            wait = start_worker_server(kinds)
            if wait is None:
                break
            ready = time.perf_counter() + wait
    # the cluster's tasks start from a few members, as with no estimate: a row's time is its
    # integration only, and a member that ended at once (diverged) would size them all at once
    tasks.per_member.clear()


def _first_kinds(plan: Plan, point: int) -> list[SweepKind] | None:
    """The point's kind of run on the compiled kernels (group, objective, method, adaptive or fixed,
    static or switching: lcons.kernels.warm.sweep_kind) as a one-item list; none on numpy; None for a
    bad point (its member's row will say so)."""
    try:
        built = plan.build_point(point)
        if plan.backend(built) != "compiled":
            return []
        from ..kernels.warm import sweep_kind

        return [sweep_kind(built.problem)]
    except Exception:  # noqa: BLE001 - see above
        return None


def _load_kernels(kinds: list[SweepKind] | None) -> list[SweepKind] | None:
    """Load the compiled kernels of ``kinds`` of runs (the first point's) as a worker's preload does
    (lcons.sweep.worker), so that the estimate of what is left does not count their loading (0.6 s).
    Returns the kinds loaded, for the workers' server, or None where they would not load (members
    then load theirs, or fail, on their own)."""
    if not kinds:
        return kinds
    try:
        from ..kernels.warm import load_for_sweep

        load_for_sweep(kinds)
    except Exception:  # noqa: BLE001 - see above: nothing is lost but the loading's head start
        return None
    return kinds


def _run_on_cluster(tasks: _Tasks, workers: int | None, scheduler: str | None,
                    on_start: Callable[[SweepCounts], None] | None) -> None:
    from distributed import as_completed

    plan, todo, counts = tasks.plan, tasks.todo, tasks.counts
    client = cluster = None
    pending: dict = {}
    quiet = _QuietOnceStopping()
    for name in _TEARDOWN_LOGGERS:
        logging.getLogger(name).addFilter(quiet)
    try:
        # a stop while a local cluster starts (~3 s) is raised once it has: then it closes cleanly (stopped
        # half-way, its processes' exit handlers print tracebacks)
        with deferred():
            if not (scheduler or os.environ.get("DASK_SCHEDULER_ADDRESS")):
                # a local cluster: its workers' server is told the sweep's kind (nothing happens if it runs)
                start_worker_server(_first_kinds(plan, todo[0] // plan.count))
            client, cluster = connect(workers, scheduler)
        counts.dashboard = client.dashboard_link
        counts.workers = len(client.scheduler_info().get("workers", {})) or 1
        if on_start is not None:
            on_start(counts)
        elif tasks.on_progress is not None:
            tasks.on_progress(counts)  # the cluster the rest runs on
        plan_future = client.scatter(plan, broadcast=True, hash=False)
        token = secrets.token_hex(4)
        queue = as_completed()

        def submit(workers: int) -> None:
            ids, together = tasks.take(workers)
            # pure=False and the member ids in the key: identical-looking tasks must not be merged
            future = client.submit(run_task, plan_future, ids, tasks.traces, key=f"lcons-members-{ids[0]}-{ids[-1]}-{token}",
                                   pure=False)
            pending[future.key] = (future, ids, together)
            queue.add(future)

        def fill() -> None:  # two tasks per worker in flight, as workers come and go
            workers = max(1, len(client.scheduler_info().get("workers", {})))
            while todo and len(pending) < 2 * workers:
                submit(workers)

        fill()
        for future in queue:
            _, ids, together = pending.pop(future.key)
            try:
                rows, worker, peak = future.result()
                counts.worker_peak_mb[worker] = max(peak, counts.worker_peak_mb.get(worker, 0.0))
            except Exception as exc:  # noqa: BLE001 - e.g. a worker killed twice: its members are failure rows
                rows = [failure_row(plan, i, f"task failed: {type(exc).__name__}: {exc}") for i in ids]
            tasks.finished(rows, together)
            fill()
    except KeyboardInterrupt:
        if client is not None:
            client.cancel([f for f, *_ in pending.values()], force=True)
        raise
    finally:
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()
        for name in _TEARDOWN_LOGGERS:
            logging.getLogger(name).removeFilter(quiet)


#: the loggers whose records a stop signal's teardown may trigger in distributed's and tornado's
#: own threads (seen: a NameError in distributed.utils' cancel callback, logged by tornado while the
#: interrupted wait unwinds, before lcons's handler has run)
_TEARDOWN_LOGGERS = ("tornado.application", "tornado.general", "asyncio", "distributed.utils", "distributed.client")


class _QuietOnceStopping(logging.Filter):
    """Drops records once a stop signal was raised: library noise after the rows are safe, which would
    read as lcons crashing; the user hears lcons's one line only."""

    def filter(self, record: logging.LogRecord) -> bool:
        return not stopping()


def run_task(plan: Plan, indices: list[int], traces_dir: str | None) -> tuple[list[dict], str, float]:
    """What a task runs: the members' rows, and where they ran with that process's peak memory
    (reported with the results, so the end of a sweep needs no round trip to every worker)."""
    from distributed import get_worker

    rows = run_members(plan, indices, traces_dir)
    return rows, get_worker().address, peak_memory_mb()


def failure_row(plan: Plan, index: int, message: str) -> dict:
    member = plan.member(index)
    row = base_row(plan, member)
    try:
        row["uid"] = plan.uid(member, plan.build_point(member.point))
    except Exception:  # noqa: BLE001 - the row says what failed; its uid is then unknown
        pass
    row.update(status="failed", message=message, converged=False)
    return {key: row.get(key) for key in ("member", "uid", *plan.axes, *COLUMNS)}


def peak_memory_mb() -> float:
    """This process's peak resident memory (VmHWM: its own, unlike ru_maxrss after fork), MiB."""
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024
    return float("nan")
