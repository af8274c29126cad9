"""Mapping a sweep's members over a Dask cluster: an embedded ``LocalCluster`` or a scheduler's address.

The science is :func:`lcons.sweep.members.run_members`, a plain function of (plan, member ids);
this module only packs members into tasks of about ``TASK_SECONDS`` (Dask costs ~1 ms a task),
keeps every worker busy, writes each finished task's rows as a Parquet part, and stops cleanly on
Ctrl-C (cancelling what is queued, keeping what finished).
"""

from __future__ import annotations

import logging
import os
import secrets
from collections import deque
from dataclasses import dataclass, field
from typing import Callable

from ..interrupts import signal_of, stopping
from .members import COLUMNS, base_row, batch_class, batch_size, batching, run_members
from .plan import Plan
from .results import SweepDirectory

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

    @property
    def done(self) -> int:
        return self.already + self.completed + self.diverged + self.failed


def connect(workers: int | None, scheduler: str | None):
    """A Dask client: to ``scheduler`` (or ``DASK_SCHEDULER_ADDRESS``), else to a new local cluster
    of ``workers`` single-threaded processes (default: one per core). Returns ``(client, cluster)``."""
    import dask
    from distributed import Client, LocalCluster

    address = scheduler or os.environ.get("DASK_SCHEDULER_ADDRESS")
    if address:
        return Client(address, timeout="30s"), None
    # Dask gives its worker processes MALLOC_TRIM_THRESHOLD_ (to hand memory back to the OS), which
    # also stops glibc adapting its mmap threshold: then every numpy temporary of a batch above
    # 128 KiB is mapped and unmapped, and batches ran 30 % slower (docs/decisions.md, Sweeps).
    # Workers import lcons as they start (lcons.sweep.worker): the first result comes ~0.7 s sooner.
    with dask.config.set({"distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None}):
        cluster = LocalCluster(n_workers=workers or os.cpu_count() or 1, threads_per_worker=1, processes=True,
                               dashboard_address=":0", silence_logs=logging.ERROR, preload=["lcons.sweep.worker"])
    return Client(cluster), cluster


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
    """Run every member of ``plan`` without a row in ``directory``; rows are written as tasks finish."""
    done = directory.check_resumable(plan, lambda m: plan.uid(plan.member(m)))
    todo = deque(i for i in range(len(plan)) if i not in done)
    counts = SweepCounts(total=len(plan), already=len(done))
    if not todo:
        return counts
    from distributed import as_completed

    client, cluster = connect(workers, scheduler)
    pending: dict = {}
    quiet = _QuietOnceStopping()
    for name in _TEARDOWN_LOGGERS:
        logging.getLogger(name).addFilter(quiet)
    try:
        counts.dashboard = client.dashboard_link
        counts.workers = len(client.scheduler_info().get("workers", {})) or 1
        if on_start is not None:
            on_start(counts)
        plan_future = client.scatter(plan, broadcast=True, hash=False)
        traces = str(directory.traces) if plan.spec.keep_traces else None
        token = secrets.token_hex(4)
        batched = batching(plan)
        #: seconds per member in the last task of members in batches (True) and alone (False): batches
        #: get cheaper per member as they grow, and one kind's cost says nothing of the other's (a
        #: link-failure study batches its static point's members and runs the others alone)
        per_member: dict[bool, float] = {}
        queue = as_completed()

        def submit(workers: int) -> None:
            together = batched and batch_class(plan, todo[0] // plan.count) is not None
            # a first task of a few members alone (their cost is unknown), or one small batch
            first = max(FIRST_TASK_MEMBERS, min(FIRST_BATCH_MEMBERS, batch_size(plan, todo[0] // plan.count))) \
                if together else FIRST_TASK_MEMBERS
            # batched members cost less each the more of them run together: a task of batches never shrinks
            # below the first batch, or a slow law's cost measured alone would keep its tasks alone (one
            # member at a time, measured: 4 s each against 0.2-0.5 s in a batch of 26)
            size = task_size(per_member.get(together), first, first if together else 1, len(todo), workers, together)
            ids = [todo.popleft() for _ in range(min(size, len(todo)))]
            # pure=False and the member ids in the key: identical-looking tasks must not be merged
            future = client.submit(run_task, plan_future, ids, traces, key=f"lcons-members-{ids[0]}-{ids[-1]}-{token}",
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
            counts.parts.append(directory.write_part(rows))
            timed = [row["wall_time_s"] for row in rows if row.get("wall_time_s")]
            for row in rows:
                status = row["status"] if row["status"] in ("completed", "diverged") else "failed"
                setattr(counts, status, getattr(counts, status) + 1)
            if timed:  # a failed task's rows have no times: keep the last estimate, do not size the next at 4096
                per_member[together] = sum(timed) / len(timed)
            if on_progress is not None:
                on_progress(counts)
            fill()
    except KeyboardInterrupt as exc:
        counts.interrupted = True
        counts.signal = signal_of(exc)
        client.cancel([f for f, *_ in pending.values()], force=True)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
        for name in _TEARDOWN_LOGGERS:
            logging.getLogger(name).removeFilter(quiet)
    return counts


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
