"""Writing and reading traces: the HDF5 layout of SPEC section 6, streamed and written atomically.

:class:`TraceWriter` appends records as a run produces them (buffered, resizable chunked
datasets), so memory does not grow with the horizon. It writes to a hidden temporary file
beside its destination and renames it into place only in :meth:`TraceWriter.finish`, so a crash
never leaves a file that looks complete. Every dataset is gzip-compressed, chunked along time,
carries a ``units`` attribute, and has ``/time`` attached as the dimension scale of its first axis.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np

#: datasets that do not run along the time axis
TIMELESS = frozenset({"graph/edges"})
#: bytes per chunk to aim for: large enough for gzip, small enough to read a time window cheaply
_CHUNK_BYTES = 1 << 20
#: bytes of buffered records before they are written out
_BUFFER_BYTES = 1 << 26


class TraceWriter:
    """Stream records into ``path`` (via a temporary file); :meth:`finish` makes it visible."""

    def __init__(self, path: str | Path, units: dict[str, str]):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.tmp = self.path.with_name(f".{self.path.name}.partial-{os.getpid()}")
        self.units = units
        self._file = h5py.File(self.tmp, "w")
        self._buffer: dict[str, list[np.ndarray]] = {}
        self._buffered_bytes = 0
        self.n_records = 0

    # -- writing --------------------------------------------------------------------------------
    def write_static(self, key: str, value: np.ndarray) -> None:
        """A dataset with no time axis (``/graph/edges``)."""
        arr = np.asarray(value)
        ds = self._file.create_dataset(key, data=arr)
        ds.attrs["units"] = self.units.get(key, "1")

    def append(self, record: dict[str, np.ndarray]) -> None:
        """One record: a value per time-indexed dataset (``time`` a scalar)."""
        for key, value in record.items():
            arr = np.asarray(value)
            self._buffer.setdefault(key, []).append(arr)
            self._buffered_bytes += arr.nbytes
        self.n_records += 1
        if self._buffered_bytes >= _BUFFER_BYTES:
            self.flush()

    def append_block(self, block: dict[str, np.ndarray]) -> None:
        """Many records at once, each array with the time axis first."""
        self.flush()
        for key, arr in block.items():
            self._write(key, np.asarray(arr))
        if block:
            self.n_records += len(next(iter(block.values())))

    def flush(self) -> None:
        for key, rows in self._buffer.items():
            if rows:
                self._write(key, np.stack(rows))
        self._buffer = {k: [] for k in self._buffer}
        self._buffered_bytes = 0

    def _write(self, key: str, block: np.ndarray) -> None:
        if key not in self._file:
            row = block.shape[1:]
            per_row = max(block.dtype.itemsize * int(np.prod(row, dtype=np.int64)), 1)
            chunk_rows = int(max(1, min(4096, _CHUNK_BYTES // per_row)))
            ds = self._file.create_dataset(
                key, shape=(0,) + row, maxshape=(None,) + row, dtype=block.dtype,
                chunks=(chunk_rows,) + row, compression="gzip", compression_opts=4, shuffle=True,
            )
            ds.attrs["units"] = self.units.get(key, "1")
        ds = self._file[key]
        start = ds.shape[0]
        ds.resize(start + block.shape[0], axis=0)
        ds[start:] = block

    # -- closing --------------------------------------------------------------------------------
    def finish(self, attrs: dict[str, object]) -> Path:
        """Flush, attach the time scale, write root attributes, and rename into place."""
        try:
            # an interrupt can land inside append(): keep only the records that are whole
            for key, rows in self._buffer.items():
                written = self._file[key].shape[0] if key in self._file else 0
                del rows[max(self.n_records - written, 0):]
            self.flush()
            f = self._file
            if "time" in f:
                f["time"].make_scale("time")
                def attach(name, obj):
                    if isinstance(obj, h5py.Dataset) and name != "time" and name not in TIMELESS and obj.ndim >= 1:
                        obj.dims[0].attach_scale(f["time"])
                        obj.dims[0].label = "time"
                f.visititems(attach)
            for key, value in attrs.items():
                if value is not None:
                    f.attrs[key] = value
            f.close()
            os.replace(self.tmp, self.path)
        except BaseException:
            self.abort()
            raise
        return self.path

    def abort(self) -> None:
        """Drop the temporary file: nothing that looks like a trace is left."""
        try:
            self._file.close()
        finally:
            self.tmp.unlink(missing_ok=True)

    def __enter__(self) -> "TraceWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is not None and self.tmp.exists():
            self.abort()


def write_trace(path: str | Path, datasets: dict[str, np.ndarray], units: dict[str, str], attrs: dict[str, object]) -> Path:
    """Write whole arrays (keys are HDF5 paths) with ``units`` and root ``attrs`` to ``path``."""
    writer = TraceWriter(path, units)
    try:
        for key in TIMELESS & datasets.keys():
            writer.write_static(key, datasets[key])
        writer.append_block({k: v for k, v in datasets.items() if k not in TIMELESS})
    except BaseException:
        writer.abort()
        raise
    return writer.finish(attrs)


@dataclass
class Trace:
    """A trace read back: datasets by path, their units, and the root attributes."""

    path: Path
    datasets: dict[str, np.ndarray]
    units: dict[str, str]
    attrs: dict[str, object]

    def __getitem__(self, key: str) -> np.ndarray:
        return self.datasets[key]

    def __contains__(self, key: str) -> bool:
        return key in self.datasets


def _attr(value):
    if isinstance(value, bytes):
        return value.decode()
    if isinstance(value, np.generic):
        return value.item()
    return value


def read_trace(path: str | Path) -> Trace:
    """Read every dataset of a trace into memory."""
    path = Path(path)
    datasets: dict[str, np.ndarray] = {}
    units: dict[str, str] = {}
    with h5py.File(path, "r") as f:

        def visit(name, obj):
            if isinstance(obj, h5py.Dataset):
                datasets[name] = obj[()]
                units[name] = _attr(obj.attrs.get("units", "1"))

        f.visititems(visit)
        attrs = {k: _attr(v) for k, v in f.attrs.items()}
    return Trace(path=path, datasets=datasets, units=units, attrs=attrs)
