"""A sweep's output directory: the resolved sweep, Parquet part files of result rows, and resuming.

``DIR/sweep.yaml`` records the sweep as run; ``DIR/results/part-*.parquet`` are written one per
finished task, each under a hidden name and renamed into place, so a crash keeps every finished
row and never leaves half a part; ``pandas.read_parquet(DIR / "results")`` reads them as one
table. One sweep at a time holds ``DIR/.sweep.lock`` (an flock, released by the kernel if the
process dies).
"""

from __future__ import annotations

import fcntl
import os
import secrets
import shutil
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq
import yaml

from ..interrupts import deferred
from ..trace.placement import same_file
from .plan import Plan


class SweepDirectoryError(Exception):
    """The output directory cannot take this sweep (one line for the user)."""


class SweepDirectory:
    """``DIR`` held for one sweep: locked, checked for resume or overwrite, written part by part."""

    def __init__(self, path: Path, plan: Plan, resume: bool = False, overwrite: bool = False):
        self.path = Path(path)
        self.results = self.path / "results"
        self.traces = (self.path / "traces").resolve()  # absolute: workers may run elsewhere
        try:
            self.path.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise SweepDirectoryError(f"{self.path}: cannot make the directory ({exc.strerror or exc})") from None
        lock = self.path / ".sweep.lock"
        while True:
            self._lock = os.open(lock, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
            try:
                fcntl.flock(self._lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                os.close(self._lock)
                raise SweepDirectoryError(f"{self.path}: another sweep is running in this directory") from None
            if same_file(self._lock, lock):  # not a lock file its last holder removed meanwhile
                break
            os.close(self._lock)
        self.schema = row_schema(plan)
        try:
            self._prepare(plan, resume, overwrite)
        except OSError as exc:
            self.close()
            raise SweepDirectoryError(f"{self.path}: {exc.strerror or exc}") from None
        except BaseException:
            self.close()
            raise

    def _prepare(self, plan: Plan, resume: bool, overwrite: bool) -> None:
        existing = [p for p in self.path.iterdir() if p.name != ".sweep.lock"]
        is_sweep = (self.path / "sweep.yaml").is_file()
        if existing and not is_sweep:  # never delete, nor write among, files a sweep did not make
            raise SweepDirectoryError(f"{self.path}: not empty and not a sweep directory (no sweep.yaml); choose another -o DIR")
        if existing and overwrite:
            foreign = [p.name for p in existing if not _made_by_sweep(p)]
            if foreign:
                raise SweepDirectoryError(f"{self.path}: holds {foreign[0]!r}, which no sweep wrote; --overwrite removes only "
                                          "a sweep's own files: move it, or choose another -o DIR")
            for p in existing:
                shutil.rmtree(p) if p.is_dir() else p.unlink()
            existing = []
        if existing and not resume:
            raise SweepDirectoryError(f"{self.path}: not empty (a sweep was run here); pass --resume to finish it, "
                                      "--overwrite to start again, or -o DIR")
        if existing:
            recorded = yaml.safe_load((self.path / "sweep.yaml").read_text(encoding="utf-8")) or {}
            now = sweep_record(plan)
            difference = _first_difference(_comparable(recorded.get("sweep")), _comparable(now["sweep"]))
            if difference:
                raise SweepDirectoryError(f"{self.path}: the sweep changed since it was run: {difference}; "
                                          "pass --overwrite or choose another -o DIR")
        self.results.mkdir(exist_ok=True)
        for stale in self.results.glob(".part-*"):  # a part being written when its sweep died
            stale.unlink(missing_ok=True)
        if not (self.path / "sweep.yaml").exists():
            _write_atomically(self.path / "sweep.yaml", yaml.safe_dump(sweep_record(plan), sort_keys=False, allow_unicode=True))

    def done(self) -> dict[int, str]:
        """``member -> uid`` of every row already written (rows of failed tasks are run again)."""
        out: dict[int, str] = {}
        for part in sorted(self.results.glob("part-*.parquet")):
            try:
                columns = pq.read_schema(part).names
                table = pq.read_table(part, columns=["member", "uid", "message"])
            except (pa.ArrowException, OSError) as exc:
                raise SweepDirectoryError(f"{part}: not a readable result part ({exc}); "
                                          "remove it to run its members again") from None
            if columns != self.schema.names:  # one table, one set of columns: readers would drop or mix them
                other = sorted(set(columns) ^ set(self.schema.names))
                raise SweepDirectoryError(f"{part}: written by an lcons whose rows have other columns ({', '.join(other)}); "
                                          "finish the sweep with that version, or start again: --overwrite or another -o DIR")
            for member, uid, message in zip(*(table.column(c).to_pylist() for c in ("member", "uid", "message"))):
                if not (message or "").startswith("task failed:"):
                    out[member] = uid
        return out

    def check_resumable(self, plan: Plan, uid_of) -> dict[int, str]:
        """The finished members, after checking each is still the same scenario (``uid_of(member)``)."""
        done = self.done()
        for member, uid in sorted(done.items()):
            if member >= len(plan):
                raise SweepDirectoryError(f"{self.path}: the sweep changed since it was run: it has {len(plan)} members, "
                                          f"the results have member {member}; pass --overwrite or choose another -o DIR")
            now = uid_of(member)
            if now != uid:
                raise SweepDirectoryError(f"{self.path}: the sweep changed since it was run: member {member} is now a "
                                          f"different scenario (uid {uid} -> {now}); pass --overwrite or choose another -o DIR")
        return done

    def write_part(self, rows: list[dict]) -> Path:
        """One task's rows, as a part file that appears whole or not at all."""
        first = min(r["member"] for r in rows)
        name = f"part-{first:09d}-{secrets.token_hex(4)}.parquet"
        tmp = self.results / f".{name}"
        try:
            with deferred():  # a stop signal waits for the rename: the task's rows are kept whole
                pq.write_table(pa.Table.from_pylist(rows, schema=self.schema), tmp)
                os.replace(tmp, self.results / name)
        except BaseException:  # a full disk mid-write: no debris (and the signal held, raised at the end)
            tmp.unlink(missing_ok=True)
            raise
        return self.results / name

    def close(self) -> None:
        if self._lock >= 0:
            try:
                os.unlink(self.path / ".sweep.lock")
            except OSError:
                pass
            os.close(self._lock)
            self._lock = -1


_TYPES = {"member": pa.int64(), "uid": pa.string(), "seed": pa.int64(), "status": pa.string(), "message": pa.string(),
          "converged": pa.bool_(), "certified": pa.bool_(), "rhs_evaluations": pa.int64(), "backend": pa.string(),
          "batch": pa.int64(), "law": pa.string()}


def row_schema(plan: Plan) -> pa.Schema:
    """One schema for every part file: swept columns typed by their values (numbers as float64)."""
    from .members import COLUMNS

    kinds = {"bool": pa.bool_(), "number": pa.float64(), "text": pa.string(), "json": pa.string()}
    fields = [pa.field("member", pa.int64()), pa.field("uid", pa.string())]
    fields += [pa.field(key, kinds[plan.axis_kind(key)]) for key in plan.axes]
    fields += [pa.field(c, _TYPES.get(c, pa.float64())) for c in COLUMNS]
    return pa.schema(fields)


def sweep_record(plan: Plan) -> dict:
    """What ``DIR/sweep.yaml`` holds: the sweep as validated, and where it came from."""
    return {
        "sweep": plan.spec.model_dump(mode="json", exclude_none=True),
        "sweep_file": str(Path(plan.sweep_file).resolve()),
        "base_file": plan.base_file,
        "members": len(plan),
    }


#: what a sweep writes in its directory (and --overwrite may remove)
_SWEEP_FILES = ("sweep.yaml", "results", "traces")


def _made_by_sweep(p: Path) -> bool:
    """What lcons writes into a sweep directory: the sweep's own files, its figures, its report."""
    return p.name in _SWEEP_FILES or p.name == "report.html" or (
        p.name.startswith("sweep-") and p.suffix in (".png", ".pdf", ".svg"))


def _comparable(value):
    """The recorded sweep less what does not change a row (its description)."""
    if isinstance(value, dict):
        return {k: _comparable(v) for k, v in value.items() if k != "description"}
    return value


def _first_difference(old, new, where: str = "") -> str:
    """``key: old -> new`` for the first key where two recorded sweeps differ, or ``""``."""
    if isinstance(old, dict) and isinstance(new, dict):
        for key in list(old) + [k for k in new if k not in old]:
            found = _first_difference(old.get(key), new.get(key), f"{where}.{key}" if where else str(key))
            if found:
                return found
        return ""
    return "" if old == new else f"{where or 'the sweep'}: {old!r} -> {new!r}"


def _write_atomically(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.{secrets.token_hex(4)}")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)
