"""HDF5 traces: the layout of SPEC section 6, crash-safe exclusive writes, checked reading, comparison."""

from .compare import DatasetComparison, compare_traces
from .hdf5 import Trace, TraceWriteError, TraceWriter, open_checked, read_trace, write_trace
from .layout import LAYOUT_VERSION, TraceFormatError
from .placement import OutputConflict

__all__ = [
    "DatasetComparison", "LAYOUT_VERSION", "OutputConflict", "Trace", "TraceFormatError", "TraceWriteError",
    "TraceWriter", "compare_traces", "open_checked", "read_trace", "write_trace",
]
