"""Animations of a trace: the bodies as solids shaped by their inertia, moving as recorded, with the graph's links
up at each instant, objective III's reference as a grey ghost, a clock and the disagreement.

:class:`Scene` draws one instant on one figure and moves its artists to the next, :func:`animate_trace` writes its
frames as an MP4 (libx264, yuv420p) or a GIF, placed whole or not at all, and :func:`still_figure` is the same
drawing at one instant.

Timing. Frame ``k`` shows the run at ``t0 + k speed / fps``: ``speed`` is seconds of run per second of video. By
default the video covers the whole run, in about :data:`DEFAULT_SECONDS` of video or, when ``frames`` is given, in
that many frames; with ``speed`` given, ``frames`` caps the count. Between records the state is interpolated on the
group: positions linearly, rotations along the geodesic (``R_k exp(s log(R_k^T R_k+1))``, which is scipy's Slerp, in
3-D; the shorter arc between headings in 2-D), so frames denser than the records are smooth, and ``notify`` says so.

Pictures follow the group's parts (lcons.groups.parts), never its name: a 3-D rotation (``euler_deg``) is a box whose
half sides follow the principal moments of the body's angular inertia (``a^2 ~ J2 + J3 - J1``, ...; the largest side
one body size, the box turned into the principal frame), with its x, y, z axes drawn red, green, blue; a planar one
(``heading_deg``) a 2:1 rectangle (one moment gives no shape) with its x (the heading mark, red) and y axes. Without a
translation the bodies turn in place on a circle (a line for three or fewer); with one (SE(n)) they sit at their
positions with trails of the last :data:`TRAIL_S` s; R^n's elements are points (1 to 3 axes) with trails. A group
whose elements are neither rotations nor positions has no picture (:class:`AnimationError`). Frames are 800 x 600
pixels (8 x 6 in at 100 dpi: even sides, as yuv420p needs); axes are fixed over the run, so nothing jumps.
"""

from __future__ import annotations

import contextlib
import math
import os
import secrets
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

import matplotlib
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection, PolyCollection
from matplotlib.colors import to_rgba
from matplotlib.figure import Figure
from mpl_toolkits.mplot3d.art3d import Line3DCollection, Poly3DCollection
from scipy.spatial.transform import Rotation

from ..groups.parts import GENERIC, GroupParts
from ..groups.registry import REGISTRY
from ..trace import Trace
from .figures import links_up_at

#: seconds of video the whole run takes by default
DEFAULT_SECONDS = 10.0
DEFAULT_FPS = 30.0
#: seconds of run a trail shows behind a body
TRAIL_S = 2.0
#: figure size (in) and resolution: 800 x 600 pixels
SIZE_IN = (8.0, 6.0)
DPI = 100
#: output suffix -> format
FORMATS = {".mp4": "mp4", ".gif": "gif"}
#: frames per second a file may ask for: ffmpeg takes the rate to 0.01; GIF frames last whole
#: hundredths of a second, and browsers play frames under 20 ms at 100 ms
FPS_RANGE = {"mp4": (0.1, 240.0), "gif": (0.1, 50.0)}
#: frames an animation may have (about an hour at 30 fps; a GIF holds each, ~0.5 MB, until it is written)
MAX_FRAMES = {"mp4": 100_000, "gif": 2_000}

AXIS_COLORS = ("tab:red", "tab:green", "tab:blue")
GHOST = "0.5"
LINK_COLOR = "0.35"
#: opacity of the bodies' faces, the ghost's, and the newest end of a trail
BODY_ALPHA, GHOST_ALPHA, TRAIL_ALPHA = 0.55, 0.18, 0.8
#: the largest side of a body placed at its position, as a fraction of the scene's span
BODY_FRACTION = 0.15
#: distance between the centres of bodies turning in place, in body sizes (a cube's diagonal, 1.73, fits)
SPACING = 2.6
#: the smallest side of a box, as a fraction of its largest (a flat inertia still shows a plate)
MIN_SIDE = 0.08
#: points per trail at most (dense records are thinned on a fixed grid of records, so trails do not flicker)
MAX_TRAIL_POINTS = 80
#: bodies numbered in the picture when there are at most this many
MAX_LABELS = 20

#: a box's corners as signs, and its faces as corner indices
_CORNERS = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float)
_FACES = np.array([[0, 1, 3, 2], [4, 5, 7, 6], [0, 1, 5, 4], [2, 3, 7, 6], [0, 2, 6, 4], [1, 3, 7, 5]])
#: a rectangle's corners (x along the heading), in body sizes
_RECTANGLE = np.array([[-0.5, -0.25], [0.5, -0.25], [0.5, 0.25], [-0.5, 0.25]])


class AnimationError(ValueError):
    """A request that cannot be animated (a bad suffix or rate, a group without a picture, too few records): one line."""


@dataclass(frozen=True)
class Animation:
    """A written animation."""

    path: Path
    frames: int
    fps: float
    width: int  #: pixels
    height: int
    format: str  #: "mp4" or "gif"


# -- timing ---------------------------------------------------------------------------------------


def _positive(name: str, value) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise AnimationError(f"{name} must be a number, got {value!r}") from None
    if not (math.isfinite(x) and x > 0):
        raise AnimationError(f"{name} must be positive, got {value!r}")
    return x


def _checked(fps, speed, frames) -> tuple[float, float | None, int | None]:
    """The request's numbers, or AnimationError."""
    fps = _positive("fps", fps)
    speed = None if speed is None else _positive("speed", speed)
    if frames is not None and (isinstance(frames, bool) or not isinstance(frames, (int, np.integer)) or frames < 1):
        raise AnimationError(f"frames must be a positive whole number, got {frames!r}")
    return fps, speed, None if frames is None else int(frames)


def frame_times(t0: float, t1: float, fps: float = DEFAULT_FPS, speed: float | None = None,
                frames: int | None = None) -> np.ndarray:
    """The run times the frames show: ``t0 + k speed / fps`` up to ``t1``.

    ``speed`` (s of run per s of video) defaults to covering ``[t0, t1]`` in :data:`DEFAULT_SECONDS` of video, or in
    ``frames`` frames when given; with ``speed`` given, ``frames`` caps the count.
    """
    fps, speed, frames = _checked(fps, speed, frames)
    span = float(t1) - float(t0)
    if speed is None:
        if frames is None:
            speed = span / DEFAULT_SECONDS
        elif frames == 1:
            return np.array([float(t0)])
        else:
            speed = span * fps / (frames - 1)
    step = speed / fps
    planned = span / step * (1 + 1e-12) if step > 0 else math.inf  # counted before any array is made
    count = int(math.floor(planned)) + 1 if planned < 1e15 else math.inf  # past 10^15: "over 10^15"
    if frames is not None:
        count = min(count, frames)
    if count > MAX_FRAMES["mp4"]:
        raise AnimationError(f"{_frames_words(count)} ({span:g} s of run at {speed:g} s per second of video, {fps:g} fps): "
                             f"more than {MAX_FRAMES['mp4']:,}; raise --speed, lower --fps or give --frames")
    return np.minimum(float(t0) + step * np.arange(count), float(t1))


def _frames_words(count) -> str:
    return "over 10^15 frames" if not math.isfinite(count) else f"{int(count):,} frames"


def file_rate(fmt: str, fps: float) -> float:
    """The rate a file of ``fmt`` can play ``fps`` at: a GIF's frames last whole hundredths of a second
    (30 fps is 3 cs a frame: 33.3 fps). AnimationError outside FPS_RANGE."""
    lo, hi = FPS_RANGE[fmt]
    if not lo <= fps <= hi:
        raise AnimationError(f"{fmt.upper()} plays {lo:g} to {hi:g} frames per second, not {fps:g}")
    return 100.0 / round(100.0 / fps) if fmt == "gif" else fps


def _format_of(path: Path) -> str:
    fmt = FORMATS.get(path.suffix.lower())
    if fmt is None:
        raise AnimationError(f"{path}: cannot write {path.suffix or 'a file without a suffix'}: "
                             f"the suffix chooses the format, one of {', '.join(FORMATS)}")
    return fmt


# -- what a trace's bodies look like --------------------------------------------------------------


def inertia_box(J: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Half sides and principal axes of the uniform box with the principal moments of ``J`` (3 x 3).

    For half sides ``a, b, c``, ``J1 ~ b^2 + c^2`` and so on, so ``a^2 ~ J2 + J3 - J1``; moments that break the
    triangle inequality give a plate (:data:`MIN_SIDE`). The largest side is 1. Returns ``(half, axes)``: ``axes``
    a rotation whose columns are the principal axes in body coordinates, ``half[k]`` the half side along column k.
    """
    J = np.asarray(J, dtype=float)
    moments, axes = np.linalg.eigh(0.5 * (J + J.T))
    squares = np.clip(moments.sum() - 2.0 * moments, 0.0, None)
    half = np.sqrt(squares / squares.max()) if squares.max() > 0 else np.ones(3)
    half = 0.5 * np.maximum(half, MIN_SIDE)
    if np.linalg.det(axes) < 0:  # a box is symmetric, but the frame it is turned into must be a rotation
        axes[:, 0] = -axes[:, 0]
    return half, axes


def _rebuilt(trace: Trace) -> tuple[object | None, np.ndarray | None, str | None]:
    """The group and the bodies' inertia ``(n, m, m)`` from the trace's resolved scenario, or a reason it failed.
    No code the scenario names (a user's law or group) is run: the trace may come from anyone."""
    # the scenario layer is heavy and only animations need it here
    from ..scenario.build import bodies
    from ..scenario.source import ScenarioError, parse_source

    try:
        group, inertia = bodies(parse_source(str(trace.attrs.get("config", "")),
                                             str(trace.attrs.get("scenario_file") or trace.path)))
    except ScenarioError as exc:  # a newer schema, a group of the user's own: the trace still has the motion
        return None, None, str(exc)
    return group, np.asarray(inertia, dtype=float), None


def _parts_of(trace: Trace, group) -> GroupParts:
    """The group's parts: the rebuilt group's, a registered group's, or what the trace's views show."""
    if group is None:
        v = trace["agents/v"]
        group = REGISTRY.from_trace(str(trace.attrs.get("group", "")), v.shape[-1] if np.ndim(v) == 3 else None)
    if group is not None:
        return group.parts
    if "agents/euler_deg" in trace or "agents/heading_deg" in trace:
        orientation = "euler_deg" if "agents/euler_deg" in trace else "heading_deg"
        translation = trace["agents/position"].shape[-1] if "agents/position" in trace else 0
        return GroupParts(orientation, translation, 3 if orientation == "euler_deg" else 1)
    return GENERIC


@dataclass(frozen=True)
class _Picture:
    """How a group's elements are drawn."""

    space: int  #: 2 (a plane) or 3
    rotation: int  #: 3 (boxes), 2 (rectangles) or 0 (points)
    placed: bool  #: at their positions (with trails), or laid out turning in place
    axes: int  #: position components (R^n: 1 to 3)


def _picture(parts: GroupParts, trace: Trace) -> _Picture:
    d = trace["agents/g"].shape[-1]
    if parts.orientation == "euler_deg":
        return _Picture(3, 3, bool(parts.translation), 3)
    if parts.orientation == "heading_deg":
        return _Picture(2, 2, bool(parts.translation), 2)
    name = trace.attrs.get("group", "?")
    if parts.positions_are_coordinates:
        if d - 1 > 3:
            raise AnimationError(f"group {name}: points in {d - 1} dimensions have no picture (at most 3)")
        return _Picture(3 if d - 1 == 3 else 2, 0, True, d - 1)
    raise AnimationError(f"group {name} has no picture: its elements are neither rotations nor positions "
                         "(its parts name no orientation and it is not R^n)")


# -- motion between records -----------------------------------------------------------------------


def _bracket(times: np.ndarray, t: float) -> tuple[int, float]:
    """The record ``k`` with ``times[k] <= t < times[k + 1]`` and the fraction of the way to the next."""
    k = int(np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 2))
    dt = times[k + 1] - times[k]
    return k, float(np.clip((t - times[k]) / dt, 0.0, 1.0)) if dt > 0 else 1.0


@dataclass
class _Motion:
    """Records of bodies (``(T, n, ...)``) and their state at any time between them."""

    times: np.ndarray
    rotations: np.ndarray | None  #: (T, n, r, r)
    positions: np.ndarray | None  #: (T, n, k)

    def rotation(self, t: float) -> np.ndarray | None:
        if self.rotations is None:
            return None
        k, s = _bracket(self.times, t)
        a, b = self.rotations[k], self.rotations[k + 1]
        if s == 0.0 or s == 1.0:  # on a record: exactly its element
            return (a if s == 0.0 else b).copy()
        if a.shape[-1] == 2:
            angle = np.arctan2(a[:, 1, 0], a[:, 0, 0])
            turn = np.arctan2(b[:, 1, 0], b[:, 0, 0]) - angle
            angle = angle + s * ((turn + np.pi) % (2 * np.pi) - np.pi)  # the shorter arc
            c, n = np.cos(angle), np.sin(angle)
            return np.stack([np.stack([c, -n], -1), np.stack([n, c], -1)], -2)
        relative = Rotation.from_matrix(np.einsum("nji,njk->nik", a, b))  # a^T b: body frame, as g' = g hat(v)
        return a @ Rotation.from_rotvec(s * relative.as_rotvec()).as_matrix()

    def position(self, t: float) -> np.ndarray | None:
        if self.positions is None:
            return None
        k, s = _bracket(self.times, t)
        return self.positions[k] + s * (self.positions[k + 1] - self.positions[k])


def _layout(n: int, reference: bool) -> tuple[np.ndarray, np.ndarray]:
    """Centres of ``n`` bodies turning in place (a line for three or fewer, else a circle), in body sizes, and the
    reference's (the circle's centre; beside the line)."""
    if n <= 3:
        centres = np.stack([SPACING * (np.arange(n) - (n - 1) / 2), np.zeros(n)], -1)
        return centres, np.array([0.0, SPACING])
    radius = max(SPACING / (2 * math.sin(math.pi / n)), SPACING if reference else 0.0)
    angle = np.pi / 2 - 2 * np.pi * np.arange(n) / n
    return radius * np.stack([np.cos(angle), np.sin(angle)], -1), np.zeros(2)


def _finite_records(trace: Trace) -> int:
    """How many records from the start have finite elements (a diverged run is drawn up to where it broke)."""
    g = np.asarray(trace["agents/g"])
    finite = np.all(np.isfinite(g.reshape(len(g), -1)), axis=1)
    if "reference/g" in trace:
        finite &= np.all(np.isfinite(np.asarray(trace["reference/g"]).reshape(len(g), -1)), axis=1)
    return int(np.argmin(finite)) if not finite.all() else len(g)


# -- the scene ------------------------------------------------------------------------------------


class Scene:
    """A trace's bodies on one figure: built once, moved to any instant by :meth:`show`.

    ``notify`` receives one-line remarks (the scenario could not be rebuilt, the run diverged). Raises
    :class:`AnimationError` for a trace with fewer than two records or a group without a picture.
    """

    def __init__(self, trace: Trace, notify: Callable[[str], None] | None = None):
        self.trace = trace
        say = notify or (lambda message: None)
        count = _finite_records(trace)
        times = np.asarray(trace["time"], dtype=float)[:count]
        if count < 2 or not times[-1] > times[0]:
            raise AnimationError(f"{trace.path}: {count} record{'s' if count != 1 else ''} over no time: nothing to animate")
        if count < len(trace["time"]):
            say(f"the elements are not finite from t = {trace['time'][count]:g} s: animating up to t = {times[-1]:g} s")
        self.times = times
        self.t0, self.t1 = float(times[0]), float(times[-1])
        steps = np.diff(times)
        self.record_spacing = float(np.median(steps[steps > 0]))  #: seconds of run between records (median)
        group, inertia, failure = _rebuilt(trace)
        parts = _parts_of(trace, group)
        self.picture = _picture(parts, trace)
        g = np.asarray(trace["agents/g"], dtype=float)[:count]
        self.n = g.shape[1]
        angular = None  #: (n, 3, 3) the bodies' angular inertia (kg m^2), where boxes are drawn
        if self.picture.rotation == 3:
            if failure is None and inertia.shape[0] != self.n:
                failure = f"the scenario has {inertia.shape[0]} bodies, the trace {self.n}"
            if failure is None:
                mask = parts.angular_components(inertia.shape[-1])  # SE(3): (v, omega), the mass block first
                angular = inertia[:, mask][:, :, mask]
            else:
                say(f"cannot rebuild the scenario ({failure}): bodies drawn as equal cubes")
        self.motion, self.reference = self._motions(trace, g, count)
        self._sizes(angular)
        self._build_figure()

    # -- data -----------------------------------------------------------------------------------
    def _motions(self, trace: Trace, g: np.ndarray, count: int) -> tuple[_Motion, _Motion | None]:
        p = self.picture
        r = p.rotation

        def motion(elements: np.ndarray, position_key: str) -> _Motion:
            if p.rotation == 0:  # R^n: the element is its coordinates
                positions = elements[..., :-1, -1]
            elif p.placed:
                positions = np.asarray(trace[position_key], dtype=float)[:count] if position_key in trace else \
                    elements[..., :p.axes, p.axes]
            else:
                positions = None
            return _Motion(self.times, elements[..., :r, :r] if r else None, positions)

        agents = motion(g, "agents/position")
        reference = None
        if "reference/g" in trace:
            ref = np.asarray(trace["reference/g"], dtype=float)[:count, None]
            reference = motion(ref, "reference/position")
            if reference.positions is not None and reference.positions.ndim == 2:
                reference.positions = reference.positions[:, None]
        return agents, reference

    def _sizes(self, angular: np.ndarray | None) -> None:
        """Body size, the in-place layout and each body's shape (in body coordinates; ``angular``: the
        inertias boxes follow, None: cubes)."""
        p = self.picture
        if p.placed:
            every = [self.motion.positions] + ([self.reference.positions] if self.reference is not None else [])
            points = np.concatenate([x.reshape(-1, x.shape[-1]) for x in every])
            low, high = points.min(axis=0), points.max(axis=0)
            span = float(np.max(high - low))
            span = span if span > 1e-9 else 1.0
            self.size = BODY_FRACTION * span if p.rotation else 0.0
            centre = 0.5 * (low + high)
            half = 0.5 * span + (self.size if p.rotation else 0.05 * span)
        else:
            self.size = 1.0
            self.centres, self.reference_centre = _layout(self.n, self.reference is not None)
            if p.space == 3:
                self.centres = np.column_stack([self.centres, np.zeros(self.n)])
                self.reference_centre = np.append(self.reference_centre, 0.0)
            every = np.vstack([self.centres] + ([self.reference_centre] if self.reference is not None else []))
            low, high = every.min(axis=0), every.max(axis=0)
            centre, half = 0.5 * (low + high), 0.5 * (high - low) + 0.9 * self.size  # 0.9: a cube's half diagonal fits
        # limits never change, and every axis has the same scale: a body looks its shape
        self.centre = np.append(centre, np.zeros(p.space - len(centre)))  # R^1: points on the x axis of a plane
        self.half_extent = np.broadcast_to(half, (p.space,)).astype(float)
        if p.rotation == 3:
            boxes = [(np.full(3, 0.5), np.eye(3))] * self.n if angular is None else [inertia_box(J) for J in angular]
            self.shapes = [self.size * (sides * _CORNERS) @ axes.T for sides, axes in boxes]  #: corners in body coordinates
            self.ghost_shape = self.size * 0.4 * _CORNERS
        elif p.rotation == 2:
            self.shapes = [self.size * _RECTANGLE] * self.n
            self.ghost_shape = self.size * _RECTANGLE

    # -- figure ---------------------------------------------------------------------------------
    def _build_figure(self) -> None:
        p = self.picture
        trace = self.trace
        self.figure = Figure(figsize=SIZE_IN, dpi=DPI)
        FigureCanvasAgg(self.figure)
        self.width, self.height = self.figure.canvas.get_width_height()
        colors = matplotlib.rcParams["axes.prop_cycle"].by_key()["color"]
        self.colors = [to_rgba(colors[i % len(colors)]) for i in range(self.n)]
        lo, hi = self.centre - self.half_extent, self.centre + self.half_extent
        if p.space == 3:
            ax = self.figure.add_axes((0.0, 0.05, 1.0, 0.83), projection="3d")
            ax.set_xlim(lo[0], hi[0])
            ax.set_ylim(lo[1], hi[1])
            ax.set_zlim(lo[2], hi[2])
            ax.set_box_aspect(tuple(self.half_extent), zoom=0.9 if p.placed else 1.3)
            ax.computed_zorder = False  # fixed layers: trails, links, bodies, axes on top (readable, never hidden)
            lines, polygons = Line3DCollection, Poly3DCollection
        else:
            ax = self.figure.add_axes((0.1, 0.11, 0.85, 0.77))
            ax.set_xlim(lo[0], hi[0])
            ax.set_ylim(lo[1], hi[1])
            ax.set_aspect("equal", adjustable="box")
            lines, polygons = LineCollection, PolyCollection
        self.axes = ax
        if p.placed:
            unit = trace.units.get("agents/position" if p.rotation else "agents/g", "1")  # R^n: the element's unit
            suffix = f" [{unit}]" if unit not in ("", "1") else ""
            for axis in "xyz"[:p.axes]:
                getattr(ax, f"set_{axis}label")(axis + suffix)
            if p.axes == 1:
                ax.set_yticks([])  # R^1: a line drawn in a plane
        else:
            ax.set_axis_off()  # turning in place: coordinates would mean nothing
        self.trails = lines([], linewidths=1.5, zorder=1)
        self.links = lines([], colors=LINK_COLOR, linewidths=1.0, zorder=2)
        for artist in (self.trails, self.links):
            ax.add_collection(artist, autolim=False)
        self.bodies = self.body_axes = None
        self.points = []
        ghost = self.reference is not None
        if p.rotation:
            faces = len(_FACES) if p.rotation == 3 else 1  # polygons per body
            face = [c[:3] + (BODY_ALPHA,) for c in self.colors for _ in range(faces)]
            edge = [c[:3] + (0.9,) for c in self.colors for _ in range(faces)]
            if ghost:
                face += [to_rgba(GHOST, GHOST_ALPHA)] * faces
                edge += [to_rgba(GHOST, 2 * GHOST_ALPHA)] * faces
            self.bodies = polygons([], facecolors=face, edgecolors=edge, linewidths=0.6, zorder=3)
            ax.add_collection(self.bodies, autolim=False)
            axis_colors = [to_rgba(c) for _ in range(self.n) for c in AXIS_COLORS[:p.rotation]]
            if ghost:
                axis_colors += [to_rgba(c, 0.35) for c in AXIS_COLORS[:p.rotation]]
            self.body_axes = lines([], colors=axis_colors, linewidths=1.6, zorder=4)
            ax.add_collection(self.body_axes, autolim=False)
        else:
            for i in range(self.n):
                self.points += ax.plot(*([[0.0]] * p.space), "o", color=self.colors[i], ms=8, zorder=3)
            if ghost:
                self.points += ax.plot(*([[0.0]] * p.space), "o", color=GHOST, alpha=0.5, ms=12, zorder=3)
        self.labels = [ax.text(*([0.0] * p.space), str(i + 1), fontsize=9, ha="center", va="bottom", zorder=5)
                       for i in range(self.n if self.n <= MAX_LABELS else 0)]
        self.clock = self.figure.text(0.015, 0.975, "", va="top", ha="left", family="monospace", fontsize=11)
        self.figure.text(0.5, 0.975, str(trace.attrs.get("name", trace.path.parent.name)), va="top", ha="center",
                         fontsize=12)
        notes = []
        if p.rotation:
            notes.append("body axes x, y, z: red, green, blue" if p.rotation == 3 else "body x (heading): red, y: green")
        if ghost:
            notes.append("grey: reference")
        notes.append("lines: links up" if self._switching else "lines: links")
        if p.placed:
            notes.append(f"trails: last {TRAIL_S:g} s")
        self.figure.text(0.5, 0.01, "; ".join(notes), va="bottom", ha="center", fontsize=9, color="0.3")
        self._edges = self._links()
        trail_records = max(1, int(round(TRAIL_S / self.record_spacing)))
        self._trail_stride = max(1, math.ceil(trail_records / MAX_TRAIL_POINTS))

    @property
    def _switching(self) -> bool:
        return "graph/schedule/links" in self.trace

    def _links(self) -> np.ndarray:
        """The pairs of nodes a link joins (a fixed graph: its edges once each; node n is the reference)."""
        if self._switching:
            return np.asarray(self.trace["graph/schedule/links"], dtype=int).reshape(-1, 2)
        edges = np.asarray(self.trace["graph/edges"], dtype=int).reshape(-1, 2)
        return np.unique(np.sort(edges, axis=1), axis=0) if len(edges) else edges

    def up_links(self, t: float) -> np.ndarray:
        """The pairs ``(a, b)`` drawn at ``t``: every link of a fixed graph; a switching graph's up at ``t``
        (its up-intervals ``[up_from, up_to)``)."""
        if not self._switching:
            return self._edges
        return self._edges[links_up_at(self.trace, t)]

    # -- an instant -----------------------------------------------------------------------------
    def rotations(self, t: float) -> tuple[np.ndarray | None, np.ndarray | None]:
        """The bodies' rotations ``(n, r, r)`` and the reference's ``(r, r)`` (or None) at ``t``, interpolated
        along the geodesic between records; ``(None, None)`` for points."""
        if not self.picture.rotation:
            return None, None
        return self.motion.rotation(t), self.reference.rotation(t)[0] if self.reference is not None else None

    def positions(self, t: float) -> tuple[np.ndarray, np.ndarray | None]:
        """Where the bodies ``(n, space)`` and the reference ``(space,)`` (or None) are drawn at ``t``: their
        positions (interpolated linearly between records), or their places on the layout."""
        space = self.picture.space
        if self.picture.placed:
            agents = self.motion.position(t)
            ref = self.reference.position(t)[0] if self.reference is not None else None
            pad = space - agents.shape[-1]  # R^1: points on the x axis
            if pad:
                agents = np.pad(agents, ((0, 0), (0, pad)))
                ref = None if ref is None else np.pad(ref, (0, pad))
            return agents, ref
        return self.centres, self.reference_centre if self.reference is not None else None

    def show(self, t: float) -> Figure:
        """Move every artist to time ``t`` (s, within the run); returns the figure."""
        t = float(t)
        slack = 1e-9 * max(1.0, abs(self.t1))  # frame times are sums of steps: round-off at the ends
        if not (self.t0 - slack <= t <= self.t1 + slack):
            raise AnimationError(f"t = {t:g} s is outside the run ({self.t0:g} to {self.t1:g} s)")
        t = min(max(t, self.t0), self.t1)
        centres, ref_centre = self.positions(t)
        p = self.picture
        if p.rotation:
            rotations, R_ref = self.rotations(t)
            polygons = [c + s @ R.T for c, s, R in zip(centres, self.shapes, rotations)]
            frames = [(c, R) for c, R in zip(centres, rotations)]
            scales = [self.size * 0.75] * self.n  # axes reach out of the box along its largest side
            if ref_centre is not None:
                polygons.append(ref_centre + self.ghost_shape @ R_ref.T)
                frames.append((ref_centre, R_ref))
                scales.append(self.size * 0.6)
            if p.rotation == 3:
                self.bodies.set_verts([poly[face] for poly in polygons for face in _FACES])
            else:
                self.bodies.set_verts(polygons)
            self.body_axes.set_segments([np.stack([c, c + length * R[:, k]]) for (c, R), length in zip(frames, scales)
                                         for k in range(p.rotation)])
        else:
            for line, c in zip(self.points, list(centres) + ([ref_centre] if ref_centre is not None else [])):
                if p.space == 3:
                    line.set_data_3d([c[0]], [c[1]], [c[2]])
                else:
                    line.set_data([c[0]], [c[1]])
        nodes = np.vstack([centres] + ([ref_centre] if ref_centre is not None else []))
        pairs = [(a, b) for a, b in self.up_links(t) if a < len(nodes) and b < len(nodes)]
        self.links.set_segments([np.stack([nodes[a], nodes[b]]) for a, b in pairs])
        if p.placed:
            self._trail(t, centres)
        lift = np.zeros(p.space)
        lift[-1] = 0.6 * self.size if p.rotation else 0.06 * self.half_extent[-1]
        for label, c in zip(self.labels, centres):
            if p.space == 3:
                label.set_position_3d(c + lift)
            else:
                label.set_position(c + lift)
        self.clock.set_text(f"t = {t:.2f} s\n{self._disagreement(t)}")
        return self.figure

    def _trail(self, t: float, centres: np.ndarray) -> None:
        """Each body's path over the last TRAIL_S s, fading out towards its oldest end."""
        times, positions = self.times, self.motion.positions
        first = np.searchsorted(times, t - TRAIL_S, side="right")
        last = np.searchsorted(times, t, side="left")  # records strictly before t; t itself is the head
        start = -(-first // self._trail_stride) * self._trail_stride
        index = np.arange(start, last, self._trail_stride)
        ages = np.append(t - times[index], 0.0)
        alpha = TRAIL_ALPHA * np.clip(1.0 - ages[1:] / TRAIL_S, 0.0, 1.0)
        segments, colors = [], []
        pad = self.picture.space - positions.shape[-1]
        for i in range(self.n):
            path = np.vstack([positions[index, i], centres[i, :positions.shape[-1]]])
            path = np.pad(path, ((0, 0), (0, pad))) if pad else path
            segments += list(np.stack([path[:-1], path[1:]], axis=1))
            colors += [self.colors[i][:3] + (a,) for a in alpha]
        self.trails.set_segments(segments)
        self.trails.set_color(colors if colors else "none")

    def _disagreement(self, t: float) -> str:
        value = float(np.interp(t, self.times, np.asarray(self.trace["metrics/disagreement"], dtype=float)[:len(self.times)]))
        unit = self.trace.units.get("metrics/disagreement", "1")
        if unit == "rad":
            return f"disagreement {np.rad2deg(value):.3g} deg"
        unit = unit.split(" (")[0]  # SE(n): "1 (norm of a twist's coordinates: m and rad)"
        return f"disagreement {value:.3g}" + (f" {unit}" if unit not in ("", "1") else "")

    def render(self, t: float) -> np.ndarray:
        """The frame at ``t``: ``(height, width, 3)`` uint8 RGB."""
        self.show(t)
        return figure_rgb(self.figure)

    def frames(self, times: Iterable[float]) -> Iterator[np.ndarray]:
        """The frames at ``times``, one figure moved from one to the next (what :func:`animate_trace` writes)."""
        for t in times:
            yield self.render(t)


def figure_rgb(figure: Figure) -> np.ndarray:
    """Draw ``figure`` and return its pixels, ``(height, width, 3)`` uint8."""
    figure.canvas.draw()
    return np.array(figure.canvas.buffer_rgba())[..., :3]


def still_figure(trace: Trace, t: float, notify: Callable[[str], None] | None = None) -> Figure:
    """The animation's picture of one instant ``t`` (s): the same drawing as its frame at ``t``."""
    return Scene(trace, notify).show(t)


# -- writing --------------------------------------------------------------------------------------


class _Writer:
    """Frames into a file of ``fmt``: MP4 streamed through imageio-ffmpeg's ffmpeg; GIF through Pillow, which holds
    the frames (quantized to 256 colours: 0.5 MB each at 800 x 600) until the file is closed."""

    def __init__(self, path: Path, fmt: str, fps: float):
        if fmt == "mp4":
            import imageio.v2 as imageio

            self._writer = imageio.get_writer(path, format="FFMPEG", mode="I", fps=fps, codec="libx264",
                                              pixelformat="yuv420p", macro_block_size=2, ffmpeg_log_level="error")
            self._append = self._writer.append_data
        else:
            import imageio.v3 as iio

            self._writer = iio.imopen(path, "w", plugin="pillow", extension=".gif")
            duration = 10 * round(100.0 / fps)  # ms, whole hundredths of a second: what GIF stores (file_rate)

            def append(frame):
                self._writer.write(frame, duration=duration, loop=0, bits=8)

            self._append = append

    def append(self, frame: np.ndarray) -> None:
        self._append(frame)

    def close(self) -> None:
        self._writer.close()


def _claim_partial(output: Path) -> Path:
    """A new hidden file beside ``output`` to write into (created with the umask's permissions, as ``output``
    would be: ``tempfile.mkstemp`` makes files only its owner can read)."""
    while True:
        partial = output.with_name(f".{output.name}.{os.getpid()}-{secrets.token_hex(4)}.partial{output.suffix}")
        try:
            os.close(os.open(partial, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))
        except FileExistsError:
            continue
        return partial


def animate_trace(trace: Trace, output: str | Path, fps: float = DEFAULT_FPS, speed: float | None = None,
                  frames: int | None = None, on_frame: Callable[[int, int], None] | None = None,
                  notify: Callable[[str], None] | None = None) -> Animation:
    """Write the animation of ``trace`` to ``output`` (``.mp4`` or ``.gif``, replacing a file there).

    Frames follow :func:`frame_times` (``speed``: s of run per s of video; ``frames``: see there). ``on_frame(k,
    total)`` is called after each frame is written (k from 1), ``notify`` with one-line remarks. The file appears
    whole or not at all: it is written under a hidden name beside ``output`` and renamed into place, and removed on
    any error or interrupt. Raises :class:`AnimationError` for bad requests.
    """
    output = Path(output)
    fmt = _format_of(output)
    fps, speed, frames = _checked(fps, speed, frames)
    asked, fps = fps, file_rate(fmt, fps)
    if fps != asked and notify is not None:  # frames are then spaced for the rate the file plays
        notify(f"GIF frames last whole hundredths of a second: {asked:g} fps is written as {fps:.4g} fps")
    if not output.parent.is_dir():
        raise AnimationError(f"{output}: no such directory {output.parent}")
    scene = Scene(trace, notify)
    times = frame_times(scene.t0, scene.t1, fps, speed, frames)
    if len(times) > MAX_FRAMES[fmt]:
        raise AnimationError(f"{len(times):,} frames: more than a {fmt.upper()} may hold ({MAX_FRAMES[fmt]:,}, "
                             "each kept in memory until the file is written); write .mp4, or give --frames")
    frame_span = (times[1] - times[0]) if len(times) > 1 else 0.0
    if notify is not None and 0 < frame_span < scene.record_spacing * (1 - 1e-9):
        notify(f"records every {scene.record_spacing:.3g} s are sparser than the {fps:.4g} fps frames "
               f"({frame_span:.3g} s of run each): frames between records are interpolated along geodesics")
    partial = None
    try:
        partial = _claim_partial(output)
        writer = _Writer(partial, fmt, fps)
        try:
            for k, frame in enumerate(scene.frames(times), start=1):
                writer.append(frame)
                if on_frame is not None:
                    on_frame(k, len(times))
        except BaseException:
            with contextlib.suppress(Exception):  # the error being raised matters, not the writer's on closing
                writer.close()
            raise
        writer.close()
        os.replace(partial, output)
    except BaseException:
        if partial is not None:
            with contextlib.suppress(FileNotFoundError):
                partial.unlink()
        raise
    return Animation(output, len(times), fps, scene.width, scene.height, fmt)
