#!/usr/bin/env python
"""Cost of writing traces through lcons's file sink (h5py's fileobj driver) against HDF5's sec2 driver.

The same gzip-compressed chunked dataset (200 records of 10^4 SO(3) elements, ~144 MB) is written
both ways in this process, each fsynced, best of three. Usage: python scripts/bench_trace_io.py
"""

from __future__ import annotations

import os
import tempfile
import time

import h5py
import numpy as np

from lcons.trace.sink import FileSink

RECORDS, AGENTS, BLOCK = 200, 10_000, 20


def _write(f: h5py.File, data: np.ndarray) -> None:
    ds = f.create_dataset("g", shape=(0,) + data.shape[1:], maxshape=(None,) + data.shape[1:], dtype=float,
                          chunks=(1,) + data.shape[1:], compression="gzip", compression_opts=4, shuffle=True)
    for k in range(0, len(data), BLOCK):
        ds.resize(k + BLOCK, axis=0)
        ds[k:k + BLOCK] = data[k:k + BLOCK]


def through_sink(path: str, data: np.ndarray) -> None:
    fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_TRUNC)
    sink = FileSink(fd)
    with h5py.File(sink, "w") as f:
        _write(f, data)
    sink.sync()
    os.close(fd)


def through_sec2(path: str, data: np.ndarray) -> None:
    with h5py.File(path, "w") as f:
        _write(f, data)
    fd = os.open(path, os.O_RDONLY)
    os.fsync(fd)
    os.close(fd)


def main() -> None:
    data = np.random.default_rng(0).normal(size=(RECORDS, AGENTS, 3, 3))
    best = {}
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(3):
            for name, write in (("sink", through_sink), ("sec2", through_sec2)):
                path = os.path.join(tmp, f"{name}.h5")
                start = time.perf_counter()
                write(path, data)
                best[name] = min(best.get(name, np.inf), time.perf_counter() - start)
        size = os.path.getsize(os.path.join(tmp, "sink.h5")) / 2**20
    print("| driver | time [s] | ratio |\n| --- | --- | --- |")
    for name in ("sink", "sec2"):
        print(f"| {name} | {best[name]:.2f} | {best[name] / best['sec2']:.2f} |")
    print(f"({size:.0f} MiB file)")


if __name__ == "__main__":
    main()
