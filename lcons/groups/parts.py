"""Each group's elements and velocities as named parts: how scenarios write them and traces show them.

A rotation is ``euler_deg`` (ZYX, SO(3) and SE(3)) or ``heading_deg`` (SO(2) and SE(2)); a
translation is ``position`` (m on SE(n); R^n's coordinates); velocities are ``omega_deg_s``
(body angular velocity) and ``velocity`` (body linear velocity, m/s on SE(n)). Assembled in the
groups' twist order: ``(v, omega)`` on SE(n), ``omega`` on SO(n), ``v`` on R^n.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .base import Array, MatrixLieGroup
from .euler import euler_deg_from_matrix, matrix_from_euler_deg
from .rn import Rn
from .se2 import SE2
from .se3 import SE3
from .so2 import SO2
from .so3 import SO3


@dataclass(frozen=True)
class GroupParts:
    """The named parts of one group's states."""

    name: str
    orientation: str | None  #: "euler_deg", "heading_deg" or None (R^n)
    translation: int | None  #: position components; None: R^n's dimension
    angular: int  #: components of omega (3, 1 or 0)
    generic: bool = False  #: a user's group: g = exp(algebra), v its body velocity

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
    def angular_distance(self) -> bool:
        """Whether the disagreement is an angle (SO(n): rad, shown in deg); on SE(n) and R^n it is a
        norm of algebra coordinates."""
        return self.orientation is not None and not self.translation

    @property
    def rotation_weights(self) -> int | None:
        """How many weights ``controller.P`` has (None: R^n's dimension)."""
        return {3: 3, 1: 1, 0: None}[self.angular]

    def group(self, dimension: int | None) -> MatrixLieGroup:
        return {"SO3": SO3, "SO2": SO2, "SE3": SE3, "SE2": SE2}[self.name] if self.name != "Rn" else Rn(dimension)

    def rotation(self, value) -> Array:
        """The rotation matrix of an ``euler_deg`` (3 numbers) or ``heading_deg`` (one) value."""
        if self.orientation == "euler_deg":
            return matrix_from_euler_deg(np.asarray(value, dtype=float))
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
        """The names :meth:`derived` returns."""
        return (((self.orientation,) if self.orientation else ()) + (("position",) if self.translation and self.orientation else ()))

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


PARTS = {
    "SO3": GroupParts("SO3", "euler_deg", 0, 3),
    "SO2": GroupParts("SO2", "heading_deg", 0, 1),
    "SE3": GroupParts("SE3", "euler_deg", 3, 3),
    "SE2": GroupParts("SE2", "heading_deg", 2, 1),
    "Rn": GroupParts("Rn", None, None, 0),
}


#: a group lcons does not know (a user's): algebra coordinates and body velocity, no named views
GENERIC = GroupParts("user", None, 0, 0, generic=True)


def parts_of(group: MatrixLieGroup) -> GroupParts:
    if group.name in PARTS:
        return PARTS[group.name]
    from .rn import RnGroup

    return PARTS["Rn"] if isinstance(group, RnGroup) else GENERIC
