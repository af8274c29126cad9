"""Reference trajectories of objective III: ``g_r(0)`` and a body velocity ``v_r(t)`` in closed form.

The reference moves by ``g_r' = g_r hat(v_r(t))``; the controllers also need ``v_r'(t)``,
which each velocity profile gives exactly.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from .groups.base import Array


class VelocityProfile(abc.ABC):
    """A body velocity ``v(t)`` in the algebra, with its exact time derivative."""

    @abc.abstractmethod
    def value(self, t: float) -> Array:
        """``v(t)``, shape ``(m,)`` (rad/s on SO(3))."""

    @abc.abstractmethod
    def derivative(self, t: float) -> Array:
        """``v'(t)``, shape ``(m,)``."""


@dataclass(frozen=True)
class ConstantVelocity(VelocityProfile):
    """``v(t) = value``."""

    velocity: Array

    def value(self, t: float) -> Array:
        return np.asarray(self.velocity, dtype=float)

    def derivative(self, t: float) -> Array:
        return np.zeros_like(np.asarray(self.velocity, dtype=float))


@dataclass(frozen=True)
class SinusoidVelocity(VelocityProfile):
    """Per component ``A_k sin(2 pi f_k t + phase_k)`` (phases in rad).

    The paper's §V.2 reference is ``A = 10 deg/s``, ``f = 1/8 Hz``, phases ``(0, 90, 0) deg``,
    i.e. ``10 (sin, cos, sin)(2 pi t / 8)`` deg/s.
    """

    amplitude: Array
    frequency_hz: Array
    phase: Array

    def value(self, t: float) -> Array:
        return np.asarray(self.amplitude) * np.sin(2 * np.pi * np.asarray(self.frequency_hz) * t + np.asarray(self.phase))

    def derivative(self, t: float) -> Array:
        omega = 2 * np.pi * np.asarray(self.frequency_hz)
        return np.asarray(self.amplitude) * omega * np.cos(omega * t + np.asarray(self.phase))


def sinusoid(amplitude: ArrayLike, frequency_hz: ArrayLike, phase: ArrayLike = 0.0) -> SinusoidVelocity:
    """A :class:`SinusoidVelocity`, broadcasting the three parameters to a common length."""
    A, f, p = np.broadcast_arrays(*(np.asarray(x, dtype=float) for x in (amplitude, frequency_hz, phase)))
    return SinusoidVelocity(A.copy(), f.copy(), p.copy())


@dataclass(frozen=True)
class StackedVelocity(VelocityProfile):
    """Profiles side by side: a twist ``(v(t), omega(t))`` from its linear and angular parts."""

    parts: tuple[VelocityProfile, ...]

    def value(self, t: float) -> Array:
        return np.concatenate([np.asarray(p.value(t), dtype=float).reshape(-1) for p in self.parts])

    def derivative(self, t: float) -> Array:
        return np.concatenate([np.asarray(p.derivative(t), dtype=float).reshape(-1) for p in self.parts])


@dataclass(frozen=True)
class Reference:
    """The reference of objective III: initial element ``g0`` and body velocity profile."""

    g0: Array
    velocity: VelocityProfile
