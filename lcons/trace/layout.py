"""The trace layout (SPEC section 6) as data: its version, each dataset's named dimensions, and the
checks a reader makes before it trusts a file.

Layout 1 (lcons before ``layout_version`` existed) had only ``time`` as a dimension scale; layout 2
names every dimension and gives every group its own coordinate variables, so netCDF tools
(xarray with h5netcdf) open each group on its own. Readers take layouts 1 and 2 and refuse newer ones.
"""

from __future__ import annotations

import h5py
import numpy as np

#: written as the root attribute ``layout_version``
LAYOUT_VERSION = 2
#: layouts this lcons reads (1: only ``time`` is a dimension scale; the data are the same)
READABLE_LAYOUTS = (1, 2)

#: named dimensions of every dataset lcons writes, by HDF5 path
DIMENSIONS: dict[str, tuple[str, ...]] = {
    "time": ("time",),
    "agents/g": ("time", "agent", "row", "col"),
    "agents/v": ("time", "agent", "component"),
    "agents/u": ("time", "agent", "component"),
    "agents/euler_deg": ("time", "agent", "euler_angle"),
    "agents/heading_deg": ("time", "agent"),
    "agents/position": ("time", "agent", "axis"),
    "reference/g": ("time", "row", "col"),
    "reference/v": ("time", "component"),
    "reference/euler_deg": ("time", "euler_angle"),
    "reference/heading_deg": ("time",),
    "reference/position": ("time", "axis"),
    "metrics/lyapunov": ("time",),
    "metrics/lyapunov_agent": ("time", "agent"),
    "metrics/disagreement": ("time",),
    "metrics/coupling_residual": ("time",),
    "metrics/constraint": ("time",),
    "graph/edges": ("edge", "end"),
    "metrics/active_edges": ("time",),
    "metrics/cut_off": ("time", "agent"),
    "graph/schedule/links": ("link", "link_end"),
    "graph/schedule/switch_times": ("switch",),
    "graph/schedule/up_link": ("interval",),
    "graph/schedule/up_from": ("interval",),
    "graph/schedule/up_to": ("interval",),
}
#: the datasets of a switching graph's schedule (no time axis; issue #12)
SCHEDULE_DATASETS = ("graph/schedule/links", "graph/schedule/switch_times", "graph/schedule/up_link",
                     "graph/schedule/up_from", "graph/schedule/up_to")
#: datasets with a shape that depends on the objective: the rank picks the dimensions
RANK_DEPENDENT: dict[str, dict[int, tuple[str, ...]]] = {
    "metrics/lyapunov_rate": {1: ("time",), 2: ("time", "agent")},
}

#: what every coordinate means (its ``description`` attribute)
COORDINATE_DESCRIPTIONS = {
    "time": "record time",
    "agent": "agent index, 0-based as in graph/edges (agent k of the scenario is k - 1)",
    "row": "row of the group element's matrix, 0-based",
    "col": "column of the group element's matrix, 0-based",
    "component": "body-velocity (and input) component, in the group's algebra coordinates",
    "euler_angle": "ZYX Euler angle: R = Rz(psi) Ry(theta) Rx(phi)",
    "axis": "axis of the inertial frame (positions of SE(n) elements)",
    "edge": "edge index",
    "end": "end of an edge: the receiver i takes information from the sender j",
    "link": "a link of a switching graph: an undirected edge, or an arc when directed (index into links)",
    "link_end": "undirected: the edge {a, b} with a < b; directed: the arc a -> b (b receives from a); 0-based agents, n is the reference",
    "switch": "a time at which the graph changes",
    "interval": "a maximal interval [up_from, up_to) during which link up_link is up",
}
#: fixed labels of some coordinates (the rest are 0-based indices or, for component, the group's names)
COORDINATE_LABELS = {
    "euler_angle": ("phi", "theta", "psi"),
    "end": ("receiver", "sender"),
    "link_end": ("a", "b"),
    # "axis": ("x", "y", "z") or ("x", "y"), given per trace (lcons.simulate.trace_coordinates)
}

#: root attributes and datasets without which a file is not an lcons trace
REQUIRED_ATTRIBUTES = ("lcons_version", "group", "objective", "status", "config")
REQUIRED_DATASETS = ("time", "agents/g", "agents/v", "agents/u", "metrics/lyapunov", "metrics/disagreement",
                     "metrics/constraint", "graph/edges")
#: and those a trace of a given group or objective must have as well
REQUIRED_FOR_GROUP = {"SO3": ("agents/euler_deg",), "SO2": ("agents/heading_deg",),
                      "SE3": ("agents/euler_deg", "agents/position"), "SE2": ("agents/heading_deg", "agents/position")}
REQUIRED_FOR_OBJECTIVE = {3: ("reference/g", "reference/v")}


class TraceFormatError(ValueError):
    """The file is not an lcons trace, or one of a layout this lcons does not read."""

    def __init__(self, path, problem: str):
        super().__init__(f"{path}: {problem}")
        self.path = path
        self.problem = problem


def dimensions(key: str, ndim: int) -> tuple[str, ...]:
    """Dimension names of dataset ``key`` of rank ``ndim``; extra datasets get ``<name>_<axis>``."""
    dims = RANK_DEPENDENT.get(key, {}).get(ndim) or DIMENSIONS.get(key)
    if dims is not None and len(dims) == ndim:
        return dims
    base = key.rsplit("/", 1)[-1]
    return ("time",) + tuple(f"{base}_{k}" for k in range(1, ndim)) if ndim else ()


def _text(value) -> str | None:
    return value.decode() if isinstance(value, bytes) else None if value is None else str(value)


def layout_version(f: h5py.File) -> int | None:
    """The file's layout version (1 for traces written before the attribute), None if not a trace
    or not a whole number."""
    if "layout_version" in f.attrs:
        value = f.attrs["layout_version"]
        if isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_)):
            return int(value)
        return None
    return 1 if "lcons_version" in f.attrs else None


def check_trace(f: h5py.File, path) -> int:
    """Raise :class:`TraceFormatError` unless ``f`` is an lcons trace this lcons reads; return its layout."""
    missing = [f"root attribute '{a}'" for a in REQUIRED_ATTRIBUTES if a not in f.attrs]
    required = REQUIRED_DATASETS + REQUIRED_FOR_GROUP.get(_text(f.attrs.get("group")), ())
    try:
        required += REQUIRED_FOR_OBJECTIVE.get(int(f.attrs.get("objective", 0)), ())
    except (TypeError, ValueError):
        missing.append("valid root attribute 'objective'")
    missing += [f"dataset '{d}'" for d in required if not isinstance(f.get(d), h5py.Dataset)]
    if missing:
        shown = ", ".join(missing[:4]) + (f" and {len(missing) - 4} more" if len(missing) > 4 else "")
        raise TraceFormatError(path, f"not an lcons trace: it has no {shown}")
    version = layout_version(f)
    if version is None:
        raise TraceFormatError(path, f"root attribute 'layout_version' is not a whole number (got {f.attrs['layout_version']!r})")
    if version not in READABLE_LAYOUTS:
        if isinstance(version, int) and version > max(READABLE_LAYOUTS):
            raise TraceFormatError(path, f"trace layout {version} is newer than this lcons "
                                         f"{f.attrs['lcons_version']!s} reads (up to {max(READABLE_LAYOUTS)}); upgrade lcons")
        raise TraceFormatError(path, f"trace layout {version!r} is not one this lcons reads ({READABLE_LAYOUTS})")
    time = f["time"]
    if time.ndim != 1:
        raise TraceFormatError(path, f"dataset 'time' has shape {time.shape}, not (T,)")
    T = time.shape[0]
    g, v = f["agents/g"], f["agents/v"]
    if g.ndim != 4 or g.shape[2] != g.shape[3] or v.ndim != 3 or v.shape[:2] != g.shape[:2]:
        raise TraceFormatError(path, f"agents/g {g.shape} and agents/v {v.shape} are not (T, n, d, d) and (T, n, m)")
    for name in ("agents", "metrics", "reference"):
        group = f.get(name)
        if not isinstance(group, h5py.Group):
            continue
        for key, ds in group.items():
            if isinstance(ds, h5py.Dataset) and not ds.is_scale and ds.shape[:1] != (T,):
                raise TraceFormatError(path, f"dataset '{name}/{key}' has {ds.shape[:1] or 'no'} records, 'time' has {T}")
    return version
