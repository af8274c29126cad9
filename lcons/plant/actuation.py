"""Between the law and the bodies: actuators that saturate, and disturbances that add to what they apply.

Inputs split into torque components (N m, the angular ones) and force components (N, the
linear ones), as the group's parts say. Saturation clips the commanded input per block, by its
norm (the direction kept) or per axis; a disturbance is added after the actuators (it is not
actuated): constant, sinusoidal, or a seeded random process held constant between its jumps.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..groups.base import Array

SATURATION_MODES = ("norm", "axis")


@dataclass(frozen=True)
class Saturation:
    """Bounds on the applied input: ``torque`` (N m) on the angular components, ``force`` (N) on the linear ones."""

    angular: Array  #: (m,) bool, which components are torques
    #: N m: one bound, or one per agent (members side by side with their own bounds, :meth:`union`)
    torque: float | Array = math.inf
    force: float | Array = math.inf  #: N: likewise
    mode: str = "norm"

    def __post_init__(self):
        if self.mode not in SATURATION_MODES:
            raise ValueError(f"mode must be one of {', '.join(SATURATION_MODES)}, got {self.mode!r}")
        for name in ("torque", "force"):
            bound = getattr(self, name)
            if not np.all(np.asarray(bound) > 0):  # NaN too
                raise ValueError(f"the {name} bound must be positive, got {bound}")

    @classmethod
    def union(cls, members: "list[Saturation]", per_member: int) -> "Saturation":
        """Members' bounds side by side, each member ``per_member`` agents (their modes equal)."""
        if len({(m.mode, m.angular.tobytes()) for m in members}) > 1:
            raise ValueError("members of a union saturate the same components the same way")
        def stacked(name: str) -> Array:
            return np.repeat([float(getattr(m, name)) for m in members], per_member)

        return cls(members[0].angular, torque=stacked("torque"), force=stacked("force"), mode=members[0].mode)

    def clip(self, u: Array) -> tuple[Array, Array]:
        """The applied input ``(..., n, m)`` and which agents the bound held back, ``(..., n)``."""
        out = np.array(u, dtype=float)
        saturated = np.zeros(out.shape[:-1], dtype=bool)
        for mask, bound in ((self.angular, self.torque), (~self.angular, self.force)):
            if not (np.any(mask) and np.any(np.isfinite(bound))):
                continue
            block = out[..., mask]
            if self.mode == "norm":
                size = np.linalg.norm(block, axis=-1)
                over = size > bound
                # 4 ulps inside the bound, so that the norm of the scaled block, rounded, never exceeds it
                scale = bound * (1.0 - 4 * np.finfo(float).eps) / np.where(over, size, 1.0)
                out[..., mask] = np.where(over[..., None], block * scale[..., None], block)
            else:
                per_agent = np.ndim(bound) > 0
                limit = bound[:, None] if per_agent else bound
                over = np.any(np.abs(block) > limit, axis=-1)
                out[..., mask] = np.clip(block, -limit, limit)
            saturated |= over
        return out, saturated


class Disturbance:
    """An input added to some components of every agent's: ``value(t, step_start) -> (n, k)``."""

    def value(self, t: float, step_start: float) -> Array:
        raise NotImplementedError

    def jumps(self, t0: float, t_final: float) -> Array:
        """Times where it jumps (steps are cut there)."""
        return np.empty(0)


@dataclass(frozen=True)
class ConstantDisturbance(Disturbance):
    amplitude: Array  #: (n, k)

    def value(self, t, step_start):
        return self.amplitude


@dataclass(frozen=True)
class SinusoidDisturbance(Disturbance):
    """``a sin(2 pi f t + phase)`` per agent and component."""

    amplitude: Array  #: (n, k)
    frequency_hz: Array  #: (n, k)
    phase_rad: Array  #: (n, k)

    def value(self, t, step_start):
        return self.amplitude * np.sin(2 * np.pi * self.frequency_hz * t + self.phase_rad)


class RandomDisturbance(Disturbance):
    """A stationary Gauss-Markov process held for ``hold_s`` between jumps: the exact discretisation
    of an Ornstein-Uhlenbeck process with standard deviation ``std`` and correlation time
    ``correlation_s``, ``x_{k+1} = e^{-h/c} x_k + std sqrt(1 - e^{-2h/c}) N(0, 1)``, ``x_0 ~ N(0, std^2)``;
    each agent and component independent, drawn once from ``seed`` (reproducible bit for bit)."""

    def __init__(self, std: Array, correlation_s: float, hold_s: float, seed: int, n: int, t0: float, t_final: float):
        self.std, self.correlation_s, self.hold_s, self.seed = np.asarray(std, dtype=float), correlation_s, hold_s, seed
        self.n, self.t0, self.t_final = n, float(t0), float(t_final)
        count = int(math.ceil((t_final - t0) / hold_s)) + 1
        rng = np.random.default_rng(seed)
        decay = math.exp(-hold_s / correlation_s)
        kick = math.sqrt(1.0 - decay * decay)
        shocks = rng.standard_normal((count, n, self.std.size))
        values = np.empty_like(shocks)
        values[0] = shocks[0]
        for k in range(1, count):
            values[k] = decay * values[k - 1] + kick * shocks[k]
        self._values = values * self.std

    def value(self, t, step_start):
        k = min(int(math.floor((step_start - self.t0) / self.hold_s * (1 + 1e-12))), self._values.shape[0] - 1)
        return self._values[max(k, 0)]

    def jumps(self, t0, t_final):
        return t0 + self.hold_s * np.arange(1, self._values.shape[0])

    def reseeded(self, seed) -> "RandomDisturbance":
        """The same process drawn from ``seed``."""
        return RandomDisturbance(self.std, self.correlation_s, self.hold_s, seed, self.n, self.t0, self.t_final)


@dataclass(frozen=True)
class StackedDisturbance(Disturbance):
    """Members' disturbances side by side along the agent axis (a batch: lcons.plant.Loop.copies)."""

    parts: tuple[Disturbance, ...]

    def value(self, t, step_start):
        return np.concatenate([d.value(t, step_start) for d in self.parts], axis=-2)

    def jumps(self, t0, t_final):
        return np.unique(np.concatenate([d.jumps(t0, t_final) for d in self.parts]))


@dataclass(frozen=True)
class Actuation:
    """The actuators and disturbances of a run: ``applied(t, u)`` and what it adds."""

    saturation: Saturation | None = None
    #: (components mask (m,), disturbance) pairs: torque and force disturbances
    disturbances: tuple[tuple[Array, Disturbance], ...] = ()

    def applied(self, u: Array) -> tuple[Array, Array | None]:
        """The actuators' output and the saturated agents (None without a bound)."""
        if self.saturation is None:
            return u, None
        return self.saturation.clip(u)

    def disturbance(self, t: float, step_start: float, shape: tuple) -> Array | None:
        if not self.disturbances:
            return None
        out = np.zeros(shape)
        for mask, d in self.disturbances:
            out[..., mask] += d.value(t, step_start)
        return out

    def jumps(self, t0: float, t_final: float) -> Array:
        parts = [d.jumps(t0, t_final) for _, d in self.disturbances]
        return np.unique(np.concatenate(parts)) if parts else np.empty(0)
