"""What a run cost and how far the bodies turned, accumulated record by record: the numbers that
compare laws (peak input, control effort, path length), batched over members.

Over the recorded states: the peak is the largest ``|u_i|`` at any record, the effort
``integral of sum_i |u_i|^2 dt`` and each body's path ``integral of |omega_i| dt`` by the
trapezoid rule on the record times (second order in the record spacing), the path the largest
over the bodies, in degrees. ``|u_i|`` is the norm of the whole input vector (on SE(n), forces and
torques together); ``omega_i`` the angular part of the body velocity (none on R^n or a group in
algebra coordinates: NaN).
"""

from __future__ import annotations

import math

import numpy as np

from .groups.base import Array, MatrixLieGroup


class Effort:
    """Running peak input, control effort and path lengths of ``members`` runs (``()`` for one)."""

    def __init__(self, group: MatrixLieGroup, members: tuple[int, ...] = ()):
        parts = group.parts
        self._angular = slice(group.dim - parts.angular, group.dim) if parts.angular else None
        self.peak = np.zeros(members)
        self.effort = np.zeros(members)
        self._path: Array | None = None  #: (..., n) rad
        self._last: tuple[float, Array, Array] | None = None  #: time, sum |u|^2, |omega| at the last record

    def add(self, t: float, u: Array, v: Array) -> None:
        """One record: inputs ``u`` and body velocities ``v``, ``(..., n, m)``."""
        norm2 = np.sum(u * u, axis=-1)
        self.peak = np.maximum(self.peak, np.sqrt(np.max(norm2, axis=-1)))
        power = np.sum(norm2, axis=-1)
        speed = np.linalg.norm(v[..., self._angular], axis=-1) if self._angular is not None else None
        if self._last is None:
            self._path = None if speed is None else np.zeros(speed.shape)
        else:
            t0, power0, speed0 = self._last
            h = t - t0
            self.effort = self.effort + 0.5 * h * (power0 + power)
            if speed is not None:
                self._path = self._path + 0.5 * h * (speed0 + speed)
        self._last = (t, power, speed)

    def add_records(self, times: Array, u: Array, v: Array) -> None:
        """Records one after another, ``u``, ``v`` ``(R, ..., n, m)`` at ``times (R,)``: the numbers of
        :meth:`add` on each in turn (the running sums are sequential, as there)."""
        times = np.asarray(times, dtype=float)
        if times.size == 0:
            return
        norm2 = np.sum(u * u, axis=-1)
        self.peak = np.maximum(self.peak, np.max(np.sqrt(np.max(norm2, axis=-1)), axis=0))
        power = np.sum(norm2, axis=-1)
        speed = np.linalg.norm(v[..., self._angular], axis=-1) if self._angular is not None else None
        if self._last is None:  # the first record starts the sums
            self._path = None if speed is None else np.zeros(speed.shape[1:])
            self._last = (float(times[0]), power[0], None if speed is None else speed[0])
            times, power, speed = times[1:], power[1:], None if speed is None else speed[1:]
        if times.size:
            t0, power0, speed0 = self._last
            h = np.diff(np.concatenate([[t0], times]))
            half = (0.5 * h).reshape((-1,) + (1,) * (power.ndim - 1))
            previous = np.concatenate([np.asarray(power0)[None], power[:-1]])
            # cumsum adds left to right, as the record-by-record sums do
            self.effort = np.cumsum(np.concatenate([np.asarray(self.effort)[None], half * (previous + power)]), axis=0)[-1]
            if speed is not None:
                before = np.concatenate([speed0[None], speed[:-1]])
                half_n = half.reshape(half.shape + (1,))
                self._path = np.cumsum(np.concatenate([self._path[None], half_n * (before + speed)]), axis=0)[-1]
            self._last = (float(times[-1]), power[-1], None if speed is None else speed[-1])

    @property
    def path_length_deg(self) -> Array:
        """The longest path any body's rotation travelled, deg (NaN without rotation or records)."""
        if self._path is None:
            return np.full(np.shape(self.peak), math.nan)
        return np.rad2deg(np.max(self._path, axis=-1, initial=0.0))

    def values(self) -> dict[str, Array]:
        """``peak_input``, ``control_effort``, ``path_length_deg`` (each ``members`` shaped)."""
        return {"peak_input": self.peak, "control_effort": self.effort, "path_length_deg": self.path_length_deg}
