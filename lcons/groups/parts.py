"""A group's states as named parts: how scenarios write them, how traces show them, how they are drawn.

A rotation is ``euler_deg`` (ZYX, SO(3) and SE(3)) or ``heading_deg`` (SO(2) and SE(2)); a
translation is ``position`` (m on SE(n); R^n's coordinates); velocities are ``omega_deg_s``
(body angular velocity) and ``velocity`` (body linear velocity, m/s on SE(n)). Assembled in the
groups' twist order: ``(v, omega)`` on SE(n), ``omega`` on SO(n), ``v`` on R^n. A group declares
its parts as the class attribute ``parts``; a group that declares none is written in algebra
coordinates (:data:`GENERIC`).
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from .base import Array, MatrixLieGroup
from .euler import euler_deg_from_matrix, matrix_from_euler_deg

#: distributions of random rotations (lcons.groups.so3.random_rotations)
DISTRIBUTIONS = ("uniform_angle", "haar")


@dataclass(frozen=True)
class RandomSettings:
    """What a scenario's ``agents.initial.random`` asks for, with lcons's defaults (the one place they live)."""

    max_angle_deg: float = 60.0  #: rotations by at most this angle
    max_omega_deg_s: float = 0.0  #: body angular velocities uniform in [-max, max] per axis
    max_position: float = 1.0  #: positions (algebra coordinates of a generic group) uniform in [-max, max]
    max_velocity: float = 0.0  #: body linear velocities uniform in [-max, max]
    distribution: str = "uniform_angle"  #: of the rotation angle: one of DISTRIBUTIONS

    @classmethod
    def of(cls, **given) -> "RandomSettings":
        """Settings from keyword values, ``None`` meaning the default."""
        return cls(**{k: v for k, v in given.items() if v is not None})

    def __post_init__(self):
        if self.distribution not in DISTRIBUTIONS:
            raise ValueError(f"distribution must be one of {', '.join(DISTRIBUTIONS)}, got {self.distribution!r}")


#: the random-state keys that shape a rotation, and those that shape a translation (or algebra coordinates)
ROTATION_KEYS = ("distribution", "max_angle_deg", "max_omega_deg_s")
TRANSLATION_KEYS = ("max_position", "max_velocity")
assert set(ROTATION_KEYS + TRANSLATION_KEYS) == {f.name for f in fields(RandomSettings)}


@dataclass(frozen=True)
class GroupParts:
    """The named parts of one group's states."""

    orientation: str | None  #: "euler_deg", "heading_deg" or None (R^n, a generic group)
    translation: int | None  #: position components; None: R^n's dimension
    angular: int  #: components of omega (3, 1 or 0)
    generic: bool = False  #: a group written in algebra coordinates: g = exp(algebra), v its body velocity

    def __post_init__(self):
        if self.orientation not in (None, "euler_deg", "heading_deg"):
            raise ValueError(f"orientation must be euler_deg, heading_deg or None, got {self.orientation!r}")
        if self.orientation is not None and self.angular != {"euler_deg": 3, "heading_deg": 1}[self.orientation]:
            raise ValueError(f"{self.orientation} rotations have {3 if self.orientation == 'euler_deg' else 1} "
                             f"angular components, not {self.angular}")

    @property
    def keys(self) -> tuple[str, ...]:
        """The initial-state keys this group takes."""
        if self.generic:
            return ("algebra", "velocity")
        out = []
        if self.orientation:
            out += [self.orientation, "omega_deg_s"]
        if self.translation != 0:
            out += ["position", "velocity"]
        return tuple(out)

    @property
    def random_keys(self) -> tuple[str, ...]:
        """The ``random:`` keys that mean something for this group."""
        return (ROTATION_KEYS if self.orientation else ()) + (TRANSLATION_KEYS if self.translation != 0 or self.generic else ())

    @property
    def rigid(self) -> bool:
        """A rotation and a translation (SE(n)): bodies with a mass, a position weight in the error function."""
        return bool(self.orientation) and bool(self.translation)

    @property
    def positions_are_coordinates(self) -> bool:
        """Whether an element is its coordinates, a position (R^n: ``g = [[I, x], [0, 1]]``)."""
        return not self.generic and self.orientation is None

    @property
    def angular_distance(self) -> bool:
        """Whether the disagreement is an angle (SO(n): rad, shown in deg); on SE(n) and R^n it is a
        norm of algebra coordinates."""
        return self.orientation is not None and not self.translation

    @property
    def rotation_weights(self) -> int | None:
        """How many weights ``controller.P`` has (None: R^n's dimension)."""
        return {3: 3, 1: 1, 0: None}[self.angular]

    def angular_components(self, dim: int) -> Array:
        """Which of the ``dim`` velocity (and input) components are angular (rad/s, N m); the rest are
        linear (m/s, N; R^n's and a generic group's coordinates). SE(n) twists put the linear first."""
        mask = np.zeros(dim, dtype=bool)
        if self.angular and not self.generic:
            mask[dim - self.angular:] = True
        return mask

    def rotation(self, value) -> Array:
        """The rotation matrix of an ``euler_deg`` (3 numbers) or ``heading_deg`` (one) value."""
        if self.orientation == "euler_deg":
            return matrix_from_euler_deg(np.asarray(value, dtype=float))
        from .so2 import SO2

        return SO2.exp(np.deg2rad(np.asarray(value, dtype=float).reshape(-1)[:1]))

    def element(self, G: MatrixLieGroup, rotation: Array | None, position: Array | None) -> Array:
        """``g`` from its rotation matrix and position (either may be None where the group has none)."""
        if self.orientation is None:
            return G.exp(position)
        if not self.translation:
            return rotation
        g = G.identity()
        k = self.translation
        g[:k, :k], g[:k, k] = rotation, position
        return g

    def velocity(self, omega_rad_s: Array | None, linear: Array | None) -> Array:
        """The twist in the group's order."""
        parts = ([linear] if self.translation != 0 else []) + ([omega_rad_s] if self.angular else [])
        return np.concatenate([np.asarray(p, dtype=float).reshape(-1) for p in parts])

    # -- what traces add ---------------------------------------------------------------------
    @property
    def views(self) -> tuple[str, ...]:
        """The names :meth:`derived` returns (each a dataset ``agents/<name>`` of the trace)."""
        rotation = (self.orientation,) if self.orientation else ()
        return rotation + (("position",) if self.translation and self.orientation else ())

    @property
    def axes(self) -> tuple[str, ...]:
        """Labels of the inertial axes of ``position`` (the trace's ``axis`` coordinate)."""
        return ("x", "y", "z")[:self.translation] if "position" in self.views else ()

    def derived(self, g: Array) -> dict[str, Array]:
        """Readable views of elements ``(..., d, d)``: Euler angles or heading (deg), position."""
        out: dict[str, Array] = {}
        if self.orientation == "euler_deg":
            out["euler_deg"] = euler_deg_from_matrix(g[..., :3, :3])
        elif self.orientation == "heading_deg":
            out["heading_deg"] = np.rad2deg(np.arctan2(g[..., 1, 0], g[..., 0, 0]))
        if self.translation:
            k = self.translation
            out["position"] = np.array(g[..., :k, k], copy=True)
        return out


#: a group lcons knows nothing of (a user's, unless it declares parts): algebra coordinates and
#: body velocity, no named views
GENERIC = GroupParts(None, 0, 0, generic=True)


def box(rng: np.random.Generator, count: int, dim: int, half_width: float) -> Array:
    """``count`` points uniform in the cube ``[-half_width, half_width]^dim``."""
    return half_width * rng.uniform(-1, 1, (count, dim))


def parts_of(group: MatrixLieGroup) -> GroupParts:
    """The group's parts (``group.parts``; kept for callers of the old name)."""
    return group.parts


def __getattr__(name: str):
    if name == "PARTS":  # the old name -> parts table, now the registry's
        from .registry import REGISTRY

        return {entry.name: entry.parts for entry in REGISTRY.entries()}
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
