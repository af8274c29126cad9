"""The file object HDF5 writes a trace through (h5py's ``fileobj`` driver), holding its own descriptor.

A failed write (disk full, quota, file size limit) is recorded in :attr:`FileSink.error` and is
*not* reported to HDF5: the bytes that could not be written are kept in memory and served back
on reads, so the library's state stays consistent and the file can be closed cleanly. (Letting
HDF5 see the error leaves it half-flushed: its finalisers then print tracebacks at interpreter
exit, and we measured aborts and segfaults.) The writer checks :attr:`error` after each HDF5 call
and discards the file. The descriptor is the caller's (:class:`lcons.trace.placement.Claim`).
"""

from __future__ import annotations

import os


class FileSink:
    """Positioned reads and writes on ``fd`` for HDF5; after the first OS error, writes go to memory."""


    def __init__(self, fd: int):
        self.fd = fd
        self.pos = 0
        self.error: OSError | None = None
        #: (offset, bytes) that could not reach the file, oldest first; read back over the file's bytes
        self._unwritten: list[tuple[int, bytes]] = []
        self._size = 0  #: logical size (what HDF5 believes the file holds)

    # -- the file-object protocol h5py's fileobj driver uses ---------------------------------------
    def seek(self, offset: int, whence: int = os.SEEK_SET) -> int:
        if whence == os.SEEK_SET:
            self.pos = offset
        elif whence == os.SEEK_CUR:
            self.pos += offset
        else:
            self.pos = self.size() + offset
        return self.pos

    def tell(self) -> int:
        return self.pos

    def size(self) -> int:
        if self.error is not None:
            return self._size
        return max(self._size, os.fstat(self.fd).st_size)

    def readinto(self, buffer) -> int:
        """Fill ``buffer`` from ``pos``: the file, then the unwritten bytes over it, zeros past both
        (as HDF5's own driver reads past the end of a file)."""
        view = memoryview(buffer).cast("B")
        try:
            n = os.preadv(self.fd, [view], self.pos) if self.pos < os.fstat(self.fd).st_size else 0
        except OSError as exc:  # EIO: recorded like a failed write, and the writer gives up
            self.error = self.error or exc
            n = 0
        end = self.pos + len(view)
        for offset, data in self._unwritten:  # later writes win: apply in order
            lo, hi = max(offset, self.pos), min(offset + len(data), end)
            if lo < hi:
                if lo - self.pos > n:  # a gap HDF5 never wrote reads as zeros
                    view[n:lo - self.pos] = bytes(lo - self.pos - n)
                view[lo - self.pos:hi - self.pos] = data[lo - offset:hi - offset]
                n = max(n, hi - self.pos)
        if n < len(view):
            view[n:] = bytes(len(view) - n)
        self.pos += len(view)
        return len(view)

    def read(self, size: int = -1) -> bytes:
        buffer = bytearray(max(size, 0))
        return bytes(buffer[: self.readinto(buffer)])

    def write(self, data) -> int:
        view = memoryview(data).cast("B")
        done = 0
        if self.error is None:
            try:
                while done < len(view):
                    done += os.pwrite(self.fd, view[done:], self.pos + done)
            except OSError as exc:
                self.error = exc
        if done < len(view):
            self._unwritten.append((self.pos + done, bytes(view[done:])))
        self.pos += len(view)
        self._size = max(self._size, self.pos)
        return len(view)

    def truncate(self, size: int | None = None) -> int:
        size = self.pos if size is None else size
        self._size = size
        if self.error is None:
            try:
                os.ftruncate(self.fd, size)
            except OSError as exc:
                self.error = exc
        return size

    def flush(self) -> None:
        """HDF5 flushes often; durability is :meth:`sync`'s job, once, before the file is placed."""

    # -- durability ------------------------------------------------------------------------------
    def sync(self) -> None:
        """fsync; a delayed allocation failure (ENOSPC, EDQUOT) surfaces here and is recorded."""
        if self.error is None:
            try:
                os.fsync(self.fd)
            except OSError as exc:
                self.error = exc

    def release(self) -> None:
        """Drop what could not be written; the descriptor belongs to the caller."""
        self._unwritten.clear()
