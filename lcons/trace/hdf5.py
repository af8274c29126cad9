"""Writing and reading traces: the HDF5 layout of lcons.trace.variables, streamed, placed atomically, checked on reading.

:class:`TraceWriter` appends records as a run produces them (buffered, resizable chunked
datasets), so memory does not grow with the horizon. It writes through a :class:`FileSink` into
a locked partial file (:class:`~lcons.trace.placement.Claim`) and places it only in
:meth:`TraceWriter.finish`, after naming every dimension, so a crash, a signal or a full disk never
leaves a file that looks complete. Every dataset is gzip-compressed, chunked along time and carries
a ``units`` attribute (and, for twist-shaped vectors, ``component_units`` and ``component_symbols``:
one string per entry of the ``component`` dimension, the unit and the symbol figures label it with).
:func:`read_trace` refuses files that are
not lcons traces.
"""

from __future__ import annotations

import errno
import os
from dataclasses import dataclass, field
from pathlib import Path

import h5py
import numpy as np

from ..interrupts import deferred
from .layout import LAYOUT_VERSION, TraceFormatError, check_trace, layout_version
from .placement import Claim
from .sink import FileSink
from .variables import COORDINATE_DESCRIPTIONS, COORDINATE_LABELS, TIMELESS, dimensions


def _set_units(ds, unit: str) -> None:
    ds.attrs["units"] = str(unit)
    per_component = getattr(unit, "per_component", None)
    if per_component:
        ds.attrs["component_units"] = np.array(per_component, dtype=h5py.string_dtype())
    symbols = getattr(unit, "symbols", None)
    if symbols:
        ds.attrs["component_symbols"] = np.array(symbols, dtype=h5py.string_dtype())

#: bytes per chunk to aim for: large enough for gzip, small enough to read a time window cheaply
_CHUNK_BYTES = 1 << 20
#: bytes of buffered records before they are written out
_BUFFER_BYTES = 1 << 26


class TraceWriteError(OSError):
    """The trace could not be written (disk full, quota, file size limit, directory removed)."""

    def __init__(self, path: Path, cause: OSError):
        super().__init__(cause.errno, f"{path}: cannot write the trace: {cause.strerror or cause}")
        self.path = path
        self.cause = cause

    def __str__(self) -> str:
        return self.strerror


class TraceWriter:
    """Stream records towards ``path``; :meth:`finish` makes the complete file appear there.

    ``coordinates`` gives labels of named dimensions (e.g. ``{"component": ["x", "y", "z"]}``);
    unlabelled ones are 0-based indices. Without ``overwrite`` an existing file or a live run
    writing ``path`` raises :class:`~lcons.trace.placement.OutputConflict` here, before any work.
    """

    def __init__(self, path: str | Path, units: dict[str, str], coordinates: dict[str, list] | None = None,
                 overwrite: bool = False):
        self.path = Path(path)
        self.units = units
        self.coordinates = dict(coordinates or {})
        self._buffer: dict[str, list[np.ndarray]] = {}
        self._buffered_bytes = 0
        self.n_records = 0
        self._file: h5py.File | None = None
        self.placed = False  #: whether finish() put the complete file at ``path``
        self.claim: Claim | None = None
        self.sink: FileSink | None = None
        try:
            with deferred():  # a signal while claiming is raised below, inside the try: nothing is left
                self.claim = Claim(self.path, overwrite)
                self.sink = FileSink(self.claim.fd)
                self._file = h5py.File(self.sink, "w")
            self._check()
        except BaseException:
            self.abort()
            raise

    @property
    def partial(self) -> Path:
        """The hidden file being written (gone once the trace is placed or dropped)."""
        return self.claim.partial

    def _check(self) -> None:
        if self.sink.error is None and os.fstat(self.claim.fd).st_nlink == 0:
            # the partial file was removed (with its directory, say): writing on is writing nowhere
            self.sink.error = FileNotFoundError(errno.ENOENT, os.strerror(errno.ENOENT))
        if self.sink.error is not None:
            raise TraceWriteError(self.path, self.sink.error)

    # -- writing --------------------------------------------------------------------------------
    def write_static(self, key: str, value: np.ndarray) -> None:
        """A dataset with no time axis (``/graph/edges``)."""
        arr = np.asarray(value)
        with deferred():
            ds = self._file.create_dataset(key, data=arr)
            _set_units(ds, self.units.get(key, "1"))
            del ds  # closed inside the block (see _write)
        self._check()

    def append(self, record: dict[str, np.ndarray]) -> None:
        """One record: a value per time-indexed dataset (``time`` a scalar)."""
        for key, value in record.items():
            arr = np.asarray(value)
            self._buffer.setdefault(key, []).append(arr)
            self._buffered_bytes += arr.nbytes
        self.n_records += 1
        if self._buffered_bytes >= _BUFFER_BYTES:
            self.flush()

    def append_records(self, columns: dict[str, np.ndarray]) -> None:
        """Many records at once, each array with the record axis first: as many :meth:`append` calls
        of the rows (buffered alike), without a call each."""
        for key, column in columns.items():
            arr = np.asarray(column)
            self._buffer.setdefault(key, []).extend(arr)
            self._buffered_bytes += arr.nbytes
        if columns:
            self.n_records += len(next(iter(columns.values())))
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
        with deferred():
            if key not in self._file:
                row = block.shape[1:]
                per_row = max(block.dtype.itemsize * int(np.prod(row, dtype=np.int64)), 1)
                chunk_rows = int(max(1, min(4096, _CHUNK_BYTES // per_row)))
                ds = self._file.create_dataset(
                    key, shape=(0,) + row, maxshape=(None,) + row, dtype=block.dtype,
                    chunks=(chunk_rows,) + row, compression="gzip", compression_opts=4, shuffle=True,
                )
                _set_units(ds, self.units.get(key, "1"))
            ds = self._file[key]
            start = ds.shape[0]
            ds.resize(start + block.shape[0], axis=0)
            ds[start:] = block
            # closed here, inside the block: closing a dataset writes its cached chunks through HDF5's
            # callbacks into Python (FileSink), and a stop signal raised there, in h5py's deallocator
            # once the block had ended, was lost and crashed the process (SIGSEGV; tests/test_trace.py)
            del ds
        self._check()

    # -- closing --------------------------------------------------------------------------------
    def finish(self, attrs: dict[str, object]) -> Path:
        """Flush, name the dimensions, write root attributes, close, sync, and place the file."""
        try:
            # an interrupt can land inside append(): keep only the records that are whole
            with deferred():  # each dataset opened and closed inside the block (see _write)
                for key, rows in self._buffer.items():
                    written = self._file[key].shape[0] if key in self._file else 0
                    del rows[max(self.n_records - written, 0):]
            self.flush()
            with deferred():
                self._name_dimensions()
                for key, value in attrs.items():
                    if value is not None:
                        self._file.attrs[key] = value
                self._file.attrs["layout_version"] = LAYOUT_VERSION
                self._file.close()
                self._file = None
            self._check()
            self.sink.sync()
            self._check()
            path = self.claim.place()
            self.placed = True
            return path
        except BaseException:
            self.abort()
            raise

    def _name_dimensions(self) -> None:
        """Coordinate variables in every group and a named dimension scale on every axis (netCDF-4 style)."""
        f = self._file
        datasets: list[tuple[str, h5py.Dataset]] = []
        f.visititems(lambda name, obj: datasets.append((name, obj)) if isinstance(obj, h5py.Dataset) else None)
        sizes: dict[tuple[str, str], int] = {}
        for key, ds in datasets:
            group = key.rpartition("/")[0]
            for name, size in zip(dimensions(key, ds.ndim), ds.shape):
                if sizes.setdefault((group, name), size) != size:
                    raise ValueError(f"dimension {name!r} of {key} has length {size}, elsewhere in /{group} {sizes[group, name]}")
        for (group, name), size in sizes.items():
            path = f"{group}/{name}" if group else name
            if path not in f:
                scale = f.create_dataset(path, data=self._coordinate(name, size))
                scale.attrs["units"] = self.units.get("time", "s") if name == "time" else "1"
            scale = f[path]
            scale.make_scale(name)
            scale.attrs["description"] = COORDINATE_DESCRIPTIONS.get(name, f"axis {name}")
        for key, ds in datasets:
            group = key.rpartition("/")[0]
            for axis, name in enumerate(dimensions(key, ds.ndim)):
                scale = f[f"{group}/{name}" if group else name]
                if scale != ds:
                    ds.dims[axis].attach_scale(scale)
                    ds.dims[axis].label = name

    def _coordinate(self, name: str, size: int) -> np.ndarray:
        if name == "time":
            return self._file["time"][()]
        labels = self.coordinates.get(name, COORDINATE_LABELS.get(name))
        if labels is not None and len(labels) == size:
            return np.array([str(x) for x in labels], dtype=h5py.string_dtype())
        return np.arange(size, dtype=np.int64)

    def abort(self) -> None:
        """Drop the partial file: nothing that looks like a trace is left."""
        if self._file is not None:
            try:
                with deferred():
                    self._file.close()  # writes after a failure go to memory: this cannot fail on I/O
            except Exception:  # noqa: BLE001 - cleanup must not mask the error being handled
                pass
            self._file = None
        if self.sink is not None:
            self.sink.release()
        if self.claim is not None:
            self.claim.discard()

    def __enter__(self) -> "TraceWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is not None and self.claim.fd >= 0:
            self.abort()


def write_trace(path: str | Path, datasets: dict[str, np.ndarray], units: dict[str, str], attrs: dict[str, object],
                coordinates: dict[str, list] | None = None, overwrite: bool = False) -> Path:
    """Write whole arrays (keys are HDF5 paths) with ``units`` and root ``attrs`` to ``path``."""
    writer = TraceWriter(path, units, coordinates, overwrite)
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
    """A trace read back: datasets by path (coordinates apart), their units, and the root attributes."""

    path: Path
    datasets: dict[str, np.ndarray]
    units: dict[str, str]
    attrs: dict[str, object]
    #: coordinate variables other than ``/time``, by path (``agents/agent``, ``graph/end``, ...)
    coordinates: dict[str, np.ndarray] = field(default_factory=dict)
    layout_version: int = LAYOUT_VERSION
    #: per-component units and figure symbols of twist-shaped datasets, where the file states them
    component_units: dict[str, tuple[str, ...]] = field(default_factory=dict)
    component_symbols: dict[str, tuple[str, ...]] = field(default_factory=dict)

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


def open_checked(path: str | Path) -> h5py.File:
    """Open ``path`` read-only after checking it is an lcons trace this lcons reads.

    Raises :class:`TraceFormatError` (not HDF5, not a trace, newer layout) or ``FileNotFoundError``.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(2, "no such file", str(path))
    try:
        is_hdf5 = h5py.is_hdf5(path)
    except OSError:
        is_hdf5 = False
    if not is_hdf5:
        raise TraceFormatError(path, "not an lcons trace: not an HDF5 file")
    f = h5py.File(path, "r")
    try:
        check_trace(f, path)
    except BaseException:
        f.close()
        raise
    return f


def read_trace(path: str | Path) -> Trace:
    """Read every dataset of a checked trace into memory."""
    path = Path(path)
    datasets: dict[str, np.ndarray] = {}
    coordinates: dict[str, np.ndarray] = {}
    units: dict[str, str] = {}
    per_component: dict[str, dict[str, tuple[str, ...]]] = {"component_units": {}, "component_symbols": {}}
    with open_checked(path) as f:

        def visit(name, obj):
            if isinstance(obj, h5py.Dataset):
                value = obj.asstr()[()] if h5py.check_string_dtype(obj.dtype) else obj[()]
                (coordinates if obj.is_scale and name != "time" else datasets)[name] = value
                if name in datasets:
                    units[name] = _attr(obj.attrs.get("units", "1"))
                    for key, found in per_component.items():
                        if key in obj.attrs:
                            found[name] = tuple(_attr(x) for x in obj.attrs[key])

        f.visititems(visit)
        attrs = {k: _attr(v) for k, v in f.attrs.items()}
        version = layout_version(f)
    return Trace(path=path, datasets=datasets, units=units, attrs=attrs, coordinates=coordinates, layout_version=version,
                 component_units=per_component["component_units"], component_symbols=per_component["component_symbols"])
