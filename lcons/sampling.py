"""Random initial states, as scenarios (``agents.initial: {random: ...}``) and sweeps draw them.

Two distributions of rotations: ``uniform_angle`` (uniform axis, angle uniform in
``[0, max_angle]``: *not* uniform on SO(3), it crowds small rotations) and ``haar`` (the Haar
measure of SO(3) restricted to rotations of at most ``max_angle``: uniform axis, angle density
``(1 - cos t) / pi``, drawn by inverting its CDF ``(t - sin t) / pi``).
"""

from __future__ import annotations

import numpy as np

from .groups import SO3
from .groups.base import Array, MatrixLieGroup

DISTRIBUTIONS = ("uniform_angle", "haar")


def haar_angles(rng: np.random.Generator, count: int, max_angle: float) -> Array:
    """Rotation angles of Haar-distributed rotations conditioned on ``angle <= max_angle`` (rad)."""
    if not 0 <= max_angle <= np.pi:
        raise ValueError(f"max_angle must be in [0, pi], got {max_angle}")
    return _invert_haar_cdf(rng.uniform(0.0, 1.0, count) * (max_angle - np.sin(max_angle)), max_angle)


def _invert_haar_cdf(target: Array, max_angle: float) -> Array:
    """``t`` with ``t - sin t = target``, elementwise, ``t`` in ``[0, max_angle]``."""
    lo, hi = np.zeros(target.shape), np.full(target.shape, float(max_angle))
    for _ in range(60):  # bisection: t - sin t is increasing; 60 halvings of [0, pi] reach 3e-18
        mid = 0.5 * (lo + hi)
        below = mid - np.sin(mid) < target
        lo, hi = np.where(below, mid, lo), np.where(below, hi, mid)
    return 0.5 * (lo + hi)


def random_rotations(rng: np.random.Generator, count: int, max_angle: float, distribution: str) -> Array:
    """``count`` rotations ``(count, 3, 3)`` of angle at most ``max_angle`` (rad)."""
    if distribution not in DISTRIBUTIONS:
        raise ValueError(f"distribution must be one of {', '.join(DISTRIBUTIONS)}, got {distribution!r}")
    axes = rng.normal(size=(count, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    if distribution == "haar":
        angles = haar_angles(rng, count, max_angle)
    else:
        angles = max_angle * rng.uniform(0, 1, count)
    return SO3.exp(axes * angles[:, None])


def random_states(group: MatrixLieGroup, count: int, seed: int, *, max_angle_deg: float = 60.0,
                  max_omega_deg_s: float = 0.0, max_position: float = 1.0, max_velocity: float = 0.0,
                  distribution: str = "uniform_angle") -> tuple[Array, Array]:
    """Initial ``(g, v)`` of ``count`` agents from ``seed``: what a scenario's ``random:`` key means.

    SO(3): rotations by ``distribution`` up to ``max_angle_deg``, body velocities uniform in
    ``[-max_omega_deg_s, max_omega_deg_s]`` per axis (rad/s out). R^n: positions and velocities
    uniform in the boxes ``max_position`` and ``max_velocity``.
    """
    rng = np.random.default_rng(seed)
    m = group.dim
    if group.name == "SO3":
        g = random_rotations(rng, count, np.deg2rad(max_angle_deg), distribution)
        return g, np.deg2rad(max_omega_deg_s) * rng.uniform(-1, 1, (count, m))
    if group.name in ("SO2", "SE2", "SE3"):
        return _random_poses(group, rng, count, max_angle_deg, max_omega_deg_s, max_position, max_velocity, distribution)
    x = max_position * rng.uniform(-1, 1, (count, m))
    return group.exp(x), max_velocity * rng.uniform(-1, 1, (count, m))


def _random_poses(group, rng, count, max_angle_deg, max_omega_deg_s, max_position, max_velocity, distribution):
    """SO(2), SE(2), SE(3): the rotation as SO(3)'s or a heading uniform in [-max, max] (the Haar
    measure of SO(2) restricted, so both distributions agree there), positions and body velocities
    uniform in their boxes, body angular velocities uniform per axis."""
    from .groups import SO2

    if group.name == "SE3":
        R = random_rotations(rng, count, np.deg2rad(max_angle_deg), distribution)
        k, angular = 3, 3
    else:
        R = SO2.exp(np.deg2rad(max_angle_deg) * rng.uniform(-1, 1, (count, 1)))
        k, angular = (0, 1) if group.name == "SO2" else (2, 1)
    omega = np.deg2rad(max_omega_deg_s) * rng.uniform(-1, 1, (count, angular))
    if not k:
        return R, omega
    g = group.identity((count,))
    g[:, :k, :k], g[:, :k, k] = R, max_position * rng.uniform(-1, 1, (count, k))
    return g, np.concatenate([max_velocity * rng.uniform(-1, 1, (count, k)), omega], axis=-1)


def random_states_batch(group: MatrixLieGroup, count: int, seeds, **settings) -> tuple[Array, Array]:
    """:func:`random_states` for each seed, stacked ``(len(seeds), count, ...)``: the same numbers,
    with the angles of every seed drawn in one pass (a batch of Monte Carlo members)."""
    seeds = list(seeds)
    if group.name != "SO3" or settings.get("distribution", "uniform_angle") != "haar":
        pairs = [random_states(group, count, seed, **settings) for seed in seeds]
        return np.stack([g for g, _ in pairs]), np.stack([v for _, v in pairs])
    max_angle = np.deg2rad(settings.get("max_angle_deg", 60.0))
    max_omega = np.deg2rad(settings.get("max_omega_deg_s", 0.0))
    if not 0 <= max_angle <= np.pi:
        raise ValueError(f"max_angle must be in [0, pi], got {max_angle}")
    B = len(seeds)
    axes, uniforms, omega = np.empty((B, count, 3)), np.empty((B, count)), np.empty((B, count, 3))
    for b, seed in enumerate(seeds):  # each seed's draws in random_states' order
        rng = np.random.default_rng(seed)
        axes[b] = rng.normal(size=(count, 3))
        uniforms[b] = rng.uniform(0.0, 1.0, count)
        omega[b] = rng.uniform(-1, 1, (count, 3))
    axes /= np.linalg.norm(axes, axis=-1, keepdims=True)
    angles = _invert_haar_cdf(uniforms * (max_angle - np.sin(max_angle)), max_angle)
    return SO3.exp(axes * angles[..., None]), max_omega * omega
