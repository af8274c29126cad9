"""HDF5 traces: the layout of SPEC section 6, atomic writes, reading back, comparison."""

from .compare import DatasetComparison, compare_traces
from .hdf5 import Trace, TraceWriter, read_trace, write_trace

__all__ = ["DatasetComparison", "Trace", "TraceWriter", "compare_traces", "read_trace", "write_trace"]
