"""Random initial states, as scenarios (``agents.initial: {random: ...}``) and sweeps draw them,
and the seeds a Monte Carlo member draws its other random parts from.

Each group says how it draws its states (``MatrixLieGroup.random_states``; rotations of SO(3)
by ``uniform_angle`` or ``haar``, lcons.groups.so3); this module seeds the draws.
"""

from __future__ import annotations

import numpy as np

from .groups.base import Array, MatrixLieGroup
from .groups.parts import DISTRIBUTIONS, RandomSettings
from .groups.so3 import haar_angles, random_rotations

__all__ = ["DISTRIBUTIONS", "RandomSettings", "haar_angles", "member_seed", "random_rotations", "random_states",
           "random_states_batch"]


def random_states(group: MatrixLieGroup, count: int, seed: int, **settings) -> tuple[Array, Array]:
    """Initial ``(g, v)`` of ``count`` agents from ``seed``: what a scenario's ``random:`` key means
    (``settings``: the fields of :class:`RandomSettings`, None or absent for the default)."""
    return group.random_states(np.random.default_rng(seed), count, RandomSettings.of(**settings))


def random_states_batch(group: MatrixLieGroup, count: int, seeds, **settings) -> tuple[Array, Array]:
    """:func:`random_states` for each seed, stacked ``(len(seeds), count, ...)``: the same numbers,
    drawn in one pass where the group can (a batch of Monte Carlo members)."""
    return group.random_states_batch(list(seeds), count, RandomSettings.of(**settings))


def member_seed(scenario_seed, own: int) -> list[int]:
    """A Monte Carlo member's seed of its own random parts (link failures, noise, jitter, random
    disturbances): the scenario's seed(s), then the member's."""
    return [int(x) for x in np.atleast_1d(scenario_seed)] + [int(own)]
