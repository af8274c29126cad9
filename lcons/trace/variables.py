"""Every dataset a trace can hold, in one table: path, dimensions, unit, when it is there, what it is.

The writer takes units from here, the layout check its required datasets and dimensions, the
xarray coordinates their labels, simulate its summary, the ensemble its per-member records and
the figures their axis labels. Adding a dataset is one row plus the code that computes it
(docs/design.md#trace-layout). Units that depend on the group come from its vocabulary
(lcons.groups.vocabulary): SI, per component where an SE(n) twist mixes m/s and rad/s.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..groups.base import MatrixLieGroup
from ..groups.vocabulary import Vocabulary

ALL_OBJECTIVES = frozenset({1, 2, 3})


@dataclass(frozen=True)
class TraceContent:
    """What decides which datasets a trace has: the objective, the group's views, a switching graph."""

    objective: int
    views: tuple[str, ...] = ()  #: the group's named views (``parts.views``): euler_deg, heading_deg, position
    switching: bool = False
    #: the law's optional diagnostics (``ConsensusLaw.diagnostics``); None: any a law of the objective may record
    diagnostics: tuple[str, ...] | None = None
    #: what a loop with real links and actuators adds (lcons.plant.Loop.features): "loop" (any),
    #: "saturation", "disturbance", "delay"; empty: the ideal closed loop
    loop: tuple[str, ...] = ()


@dataclass(frozen=True)
class Variable:
    """One dataset of the trace layout."""

    path: str
    dims: tuple[str, ...]
    #: its unit: a string, or what to read off the group's vocabulary and component names
    unit: str | Callable[[Vocabulary, tuple[str, ...]], str]
    description: str
    label: str = ""  #: words for a figure's axis or title (units are added from the trace)
    objectives: frozenset[int] = ALL_OBJECTIVES  #: present for these objectives
    view: str | None = None  #: present when the group has this view
    switching: bool | None = None  #: True: switching graphs only; None: either
    diagnostic: bool = False  #: present when the law records it (its name in ``ConsensusLaw.diagnostics``)
    loop: str | None = None  #: present when the run's loop has this feature (TraceContent.loop)
    ideal: bool = False  #: an identity of the ideal closed loop only: absent when the loop has real links or actuators
    required: bool = False  #: a file without it (where it belongs) is not an lcons trace
    summary: bool = False  #: a scalar per record that simulate keeps in memory for summaries
    per_member: bool = False  #: recorded for every member of a batch (lcons.ensemble)
    timeless: bool = False  #: no time axis

    @property
    def name(self) -> str:
        return self.path.rsplit("/", 1)[-1]

    def present(self, content: TraceContent) -> bool:
        recorded = not self.diagnostic or content.diagnostics is None or self.name in content.diagnostics
        looped = (self.loop is None or self.loop in content.loop) and not (self.ideal and content.loop)
        return (content.objective in self.objectives and (self.view is None or self.view in content.views)
                and (self.switching is None or self.switching == content.switching) and recorded and looped)

    def units(self, vocabulary: Vocabulary, names: tuple[str, ...]) -> str:
        return self.unit if isinstance(self.unit, str) else self.unit(vocabulary, names)


def _velocity(v: Vocabulary, names):
    return v.units("velocity", names)


def _input(v: Vocabulary, names):
    return v.units("input", names)


_O23, _O13, _O3 = frozenset({2, 3}), frozenset({1, 3}), frozenset({3})
_VIEW_UNITS = {"euler_deg": "deg", "heading_deg": "deg", "position": "m"}
_VIEWS = {  # view -> (dimensions after time and agent, description, label)
    "euler_deg": (("euler_angle",), "ZYX Euler angles (phi, theta, psi) of the rotation", "Euler angles (ZYX)"),
    "heading_deg": ((), "heading: the rotation angle atan2(R_10, R_00)", "Headings"),
    "position": (("axis",), "position in the inertial frame", "Positions"),
}


def _rows() -> tuple[Variable, ...]:
    rows = [
        Variable("time", ("time",), "s", "record time", "time", required=True, summary=True),
        Variable("agents/g", ("time", "agent", "row", "col"), lambda v, n: v.element,
                 "group elements g_i (SO(3): R_i, body to inertial)", "group elements", required=True),
        Variable("agents/v", ("time", "agent", "component"), _velocity, "body velocities v_i (g' = g hat(v))",
                 "Body velocities", required=True),
        Variable("agents/u", ("time", "agent", "component"), _input,
                 "control inputs u = I v' - ad*_v (I v); with actuators (lcons.plant): the applied input, after saturation",
                 "Control inputs", required=True),
        Variable("agents/u_commanded", ("time", "agent", "component"), _input,
                 "the input the law commands, from what its links show it (before the actuators)", "Commanded inputs",
                 loop="loop"),
        Variable("agents/disturbance", ("time", "agent", "component"), _input,
                 "the disturbance added to the applied input", "Disturbances", loop="disturbance"),
    ]
    for view, (dims, description, label) in _VIEWS.items():
        rows.append(Variable(f"agents/{view}", ("time", "agent") + dims, _VIEW_UNITS[view], description, label,
                             view=view, required=True))
    rows += [
        Variable("reference/g", ("time", "row", "col"), lambda v, n: v.element, "the reference's element g_r",
                 "reference", objectives=_O3, required=True),
        Variable("reference/v", ("time", "component"), _velocity, "the reference's body velocity v_r(t)",
                 "reference velocity", objectives=_O3, required=True),
    ]
    for view, (dims, description, label) in _VIEWS.items():
        rows.append(Variable(f"reference/{view}", ("time",) + dims, _VIEW_UNITS[view], f"the reference's {description}",
                             label, objectives=_O3, view=view))
    rows += [
        Variable("metrics/lyapunov", ("time",), lambda v, n: v.energy, "V1 (objective I); the sum of the agents' V2 (II, III)",
                 "Lyapunov", required=True, summary=True, per_member=True),
        Variable("metrics/lyapunov_agent", ("time", "agent"), lambda v, n: v.energy, "each agent's V2", "Lyapunov",
                 objectives=_O23, diagnostic=True),
        Variable("metrics/lyapunov_rate", ("time",), lambda v, n: v.power,
                 "dV/dt in closed form: V1's (objective I), or a baseline law's energy's", "Lyapunov rate",
                 objectives=frozenset({1, 2}), diagnostic=True, ideal=True),
        Variable("metrics/lyapunov_rate", ("time", "agent"), lambda v, n: v.power, "each agent's dV2/dt in closed form",
                 "Lyapunov rate", objectives=_O3, diagnostic=True, ideal=True),
        Variable("metrics/disagreement", ("time",), lambda v, n: v.distance,
                 "max over edges of |log(g_j^-1 g_i)| (a switching graph: over its union's edges)", "max edge distance",
                 required=True, summary=True, per_member=True),
        Variable("metrics/coupling_residual", ("time",), lambda v, n: v.units("acceleration", n),
                 "objective II: ||M v' - b|| of the singular acceleration loop", "$\\|Mv' - b\\|$",
                 objectives=frozenset({2}), summary=True, diagnostic=True),
        Variable("metrics/constraint", ("time",), "1", "max over agents of the distance from the group (SO(3): ||R^T R - I||_F)",
                 "constraint error", required=True, summary=True, per_member=True),
        Variable("metrics/saturated", ("time",), "1", "fraction of agents whose commanded input the actuators clipped",
                 "saturated", loop="saturation", summary=True),
        Variable("graph/delay", ("edge",), "s", "each edge's communication delay (rows of graph/edges)", "delay",
                 loop="delay", timeless=True),
        Variable("graph/edges", ("edge", "end"), "1", "rows (i, j): i receives from j, 0-based; the reference is n "
                 "(a switching graph: its union)", "edges", required=True, timeless=True),
        Variable("metrics/active_edges", ("time",), "1", "links up at the record (right-continuous at a switch)",
                 "links up", switching=True),
        Variable("metrics/cut_off", ("time", "agent"), "1", "1 where the reference cannot reach the agent", "cut off",
                 objectives=_O3, switching=True),
        Variable("graph/schedule/links", ("link", "link_end"), "1", "each link (a, b): undirected a < b, or the arc a -> b",
                 "links", switching=True, timeless=True),
        Variable("graph/schedule/switch_times", ("switch",), "s", "times at which the graph changes", "switches",
                 switching=True, timeless=True),
        Variable("graph/schedule/up_link", ("interval",), "1", "the link of each maximal up-interval", "link",
                 switching=True, timeless=True),
        Variable("graph/schedule/up_from", ("interval",), "s", "start of each up-interval", "up from",
                 switching=True, timeless=True),
        Variable("graph/schedule/up_to", ("interval",), "s", "end of each up-interval (exclusive)", "up to",
                 switching=True, timeless=True),
    ]
    return tuple(rows)


#: the trace layout, one row per dataset (a path may have one row per rank: lyapunov_rate)
VARIABLES: tuple[Variable, ...] = _rows()
#: the first row of each path
BY_PATH: dict[str, Variable] = {}
for _v in VARIABLES:
    BY_PATH.setdefault(_v.path, _v)

#: datasets without a time axis
TIMELESS = frozenset(v.path for v in VARIABLES if v.timeless)
#: the datasets of a switching graph's schedule (no time axis; issue #12)
SCHEDULE_DATASETS = tuple(v.path for v in VARIABLES if v.path.startswith("graph/schedule/"))
#: scalar per-record datasets simulate keeps in memory whatever the recorder (for summaries)
SUMMARY_KEYS = tuple(v.path for v in VARIABLES if v.summary)
#: per-member metrics of a batch's records (lcons.ensemble), by name
MEMBER_METRICS = tuple(v.name for v in VARIABLES if v.per_member)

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
    "link_end": ("undirected: the edge {a, b} with a < b; directed: the arc a -> b (b receives from a); "
                 "0-based agents, n is the reference"),
    "switch": "a time at which the graph changes",
    "interval": "a maximal interval [up_from, up_to) during which link up_link is up",
}
#: fixed labels of some coordinates (the rest are 0-based indices, or given per trace: component, axis)
COORDINATE_LABELS = {
    "euler_angle": ("phi", "theta", "psi"),
    "end": ("receiver", "sender"),
    "link_end": ("a", "b"),
}


def content_of(objective: int, group: MatrixLieGroup | None, switching: bool = False,
               diagnostics: tuple[str, ...] | None = None, loop: tuple[str, ...] = ()) -> TraceContent:
    """The content of a trace of ``objective`` on ``group`` (None: a group lcons cannot name: no
    views) by a law recording ``diagnostics`` (None: not known, any the objective's laws may record),
    closed through a loop with ``loop``'s features (lcons.plant.Loop.features)."""
    return TraceContent(int(objective), () if group is None else group.parts.views, bool(switching),
                        None if diagnostics is None else tuple(diagnostics), tuple(loop))


def present(content: TraceContent) -> tuple[Variable, ...]:
    """The rows a trace of ``content`` has."""
    return tuple(v for v in VARIABLES if v.present(content))


def required(content: TraceContent) -> tuple[str, ...]:
    """The datasets without which a file of ``content`` is not an lcons trace."""
    return tuple(v.path for v in present(content) if v.required)


def units_for(group: MatrixLieGroup, content: TraceContent) -> dict[str, str]:
    """The ``units`` attribute of every dataset of a trace of ``content`` on ``group``."""
    vocabulary, names = group.vocabulary, tuple(group.component_names)
    return {v.path: v.units(vocabulary, names) for v in present(content)}


def dimensions(key: str, ndim: int) -> tuple[str, ...]:
    """Dimension names of dataset ``key`` of rank ``ndim``; a dataset the table does not know gets
    ``time`` and ``<name>_<axis>``."""
    for v in VARIABLES:
        if v.path == key and len(v.dims) == ndim:
            return v.dims
    base = key.rsplit("/", 1)[-1]
    return ("time",) + tuple(f"{base}_{k}" for k in range(1, ndim)) if ndim else ()


def trace_units(law, schedule=None, loop=None) -> dict[str, str]:
    """The ``units`` of every dataset a run of ``law`` (on ``schedule`` if the graph switches;
    through ``loop``, a :class:`lcons.plant.Loop`, if any) records."""
    features = () if loop is None else loop.features
    return units_for(law.group, content_of(law.objective, law.group, schedule is not None, law.diagnostics, features))


def trace_coordinates(law) -> dict[str, tuple[str, ...]]:
    """Labels of the trace's named dimensions that depend on the group (``component``, ``axis``)."""
    out = {"component": tuple(law.group.component_names)}
    axes = law.group.parts.axes
    if axes:
        out["axis"] = axes
    return out


def schedule_datasets(schedule, t_final: float) -> dict[str, np.ndarray]:
    """``/graph/schedule``: the links, the switch times, and each link's up-intervals (rows grow
    with the failures, not with links x segments)."""
    up = schedule.up_intervals(t_final)
    switches = schedule.switch_times()
    return {
        "graph/schedule/links": schedule.links.astype(np.int64),
        "graph/schedule/switch_times": switches[switches < t_final].astype(float),
        "graph/schedule/up_link": up[:, 0].astype(np.int64),
        "graph/schedule/up_from": up[:, 1],
        "graph/schedule/up_to": up[:, 2],
    }
