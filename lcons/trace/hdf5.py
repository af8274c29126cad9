"""Writing and reading traces: the HDF5 layout of SPEC section 6, written atomically.

A trace is written to a hidden temporary file beside its destination and renamed into place
only when complete, so a crash or an interrupt never leaves a file that looks finished.
Every dataset is gzip-compressed, chunked along time, carries a ``units`` attribute, and has
``/time`` attached as the dimension scale of its first axis.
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
_CHUNK_BYTES = 1 << 18


def _chunks(shape: tuple[int, ...], itemsize: int) -> tuple[int, ...] | None:
    if not shape or shape[0] == 0:
        return None
    per_row = max(itemsize * int(np.prod(shape[1:], dtype=np.int64)), 1)
    rows = int(min(shape[0], max(1, _CHUNK_BYTES // per_row)))
    return (rows,) + tuple(shape[1:])


def write_trace(path: str | Path, datasets: dict[str, np.ndarray], units: dict[str, str], attrs: dict[str, object]) -> Path:
    """Write ``datasets`` (keys are HDF5 paths) with ``units`` and root ``attrs`` to ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.partial-{os.getpid()}")
    try:
        with h5py.File(tmp, "w") as f:
            for key, value in datasets.items():
                arr = np.asarray(value)
                ds = f.create_dataset(
                    key, data=arr, chunks=_chunks(arr.shape, arr.dtype.itemsize), compression="gzip",
                    compression_opts=4, shuffle=True,
                ) if arr.size else f.create_dataset(key, data=arr)
                ds.attrs["units"] = units.get(key, "1")
            if "time" in f:
                f["time"].make_scale("time")
                for key in datasets:
                    if key != "time" and key not in TIMELESS and f[key].ndim >= 1:
                        f[key].dims[0].attach_scale(f["time"])
                        f[key].dims[0].label = "time"
            for key, value in attrs.items():
                if value is not None:
                    f.attrs[key] = value
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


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
