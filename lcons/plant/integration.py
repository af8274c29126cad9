"""The method of steps for a :class:`~lcons.plant.loop.Loop`: steps that land on its breaks.

Fixed steps are cut where a sample is taken or delivered, a delay's breaking point ``t0 + j tau``
falls or a disturbance jumps, and each step joins the history as a cubic Hermite; adaptive ones
go through :class:`~lcons.integrators.adaptive.AdaptiveRKMK` with those breaks, no step longer
than the shortest delay (so every stage's delayed state is in the history), and the tableau's
dense output as the history.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from ..integrators.rkmk import RKMK, State, StepGrid, cut_steps
from .loop import Loop


def fixed_steps(loop: Loop, stepper: RKMK, state: State, grid: StepGrid, every: int,
                driven_velocity=None) -> Iterator[tuple[int, float, State]]:
    """Fixed steps on ``grid``, cut at the loop's breaks; records at every ``every``-th grid step and the last."""
    t0, b = grid.t0, stepper.tableau.b
    if grid.dt > loop.shortest_delay * (1 + 1e-9):  # a stage would need the state inside its own step
        raise ValueError(f"dt ({grid.dt:g} s) exceeds the shortest delay ({loop.shortest_delay:g} s): the method "
                         "of steps takes no step longer than a delay")
    loop.prepare(state, t0, grid.t_final)
    breaks = loop.breaks(t0, grid.t_final, stepper.order)
    loop.start(t0, state)
    yield 0, t0, state
    first = loop.rhs(t0, state)

    def piece(t: float, h: float, state: State, first):
        st = stepper.stages(loop.rhs, t, h, state, driven_velocity, first)
        end = stepper.combine(state, h, b, st)
        loop.jump(t + h, end)  # samples taken at t + h, a hybrid law's jump; the next step starts there
        after = loop.rhs(t + h, end)  # its delayed states are at most t + h - tau <= t: in the history
        if loop.history is not None:
            driven_u = h * st.kd.combination(b) if st.kd else None
            loop.hermite(t, h, state, end, h * st.k.combination(b), first, after, driven_u, driven_velocity)
        return end, after

    last = len(grid) - 1
    for n, t, h, ends in cut_steps(grid, breaks):
        state, first = piece(t, h, state, first)
        if ends and ((n + 1) % every == 0 or n + 1 == last):
            yield n + 1, grid[n + 1], state


def adaptive_steps(loop: Loop, integ, state: State, t0: float, t_final: float, outs: np.ndarray | None,
                   every: int | None, driven_velocity=None) -> Iterator[tuple[int, float, State]]:
    """``integ`` (an AdaptiveRKMK with dense output) on the loop: breaks, history, at most the shortest delay a step."""
    if loop.delayed and integ.tableau.dense is None:
        raise ValueError(f"a delayed run needs a method with dense output, not {integ.tableau.name}")
    loop.prepare(state, t0, t_final, integ.dense_weights)
    integ.max_step = min(integ.max_step, loop.shortest_delay)
    breaks = loop.breaks(t0, t_final, integ.tableau.order)
    yield from integ.iterate(loop.rhs, state, t0, t_final, outs, driven_velocity, every=every, memory=loop,
                             breaks=breaks, watch=loop)
