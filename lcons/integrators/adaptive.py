"""Adaptive RKMK: embedded pairs, step-size control, and dense output on the group.

Within a step from ``(g_n, v_n)`` every stage lives in the algebra chart ``g = g_n exp(u)``,
where RKMK *is* the classical method applied to ``u' = dexpinv(u, xi)``, ``v' = a``. So the
embedded error estimate and the continuous extension of the classical tableau apply to
``(u, v)`` unchanged: the error is measured in algebra and velocity coordinates, and the dense
output is ``g_n exp(u(s))`` with ``u(s)`` the tableau's interpolant, which stays on the group.

Step-size control is the standard one (Hairer, Nørsett & Wanner, II.4): RMS norm of the error
over ``atol + rtol |y|``, ``h_new = h min(max_factor, max(min_factor, safety err^(-1/(q+1))))``,
rejected steps retried, no growth right after a rejection. All leading batch entries share one
step size. With ``members = B`` the state holds ``B`` independent members (a leading axis of
``B``, or ``B`` equal blocks of agents) and the norm is the largest of the members' own norms, so
that one member's error cannot hide in the average of the others (lcons.ensemble).
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from ..groups.base import Array, MatrixLieGroup
from .rkmk import RKMK, DrivenVelocity, Memory, Records, Stages, State, VectorField, record
from .tableau import ButcherTableau

#: atol when a run gives only rtol: 1e-3 rtol (0 would divide by zero for a state at rest)
ATOL_PER_RTOL = 1e-3


def default_atol(rtol: float, atol: float | None = None) -> float:
    """``atol``, or the default for ``rtol`` when it is None (the one place the default lives)."""
    return ATOL_PER_RTOL * rtol if atol is None else atol


class StepSizeTooSmall(RuntimeError):
    """The controller asked for a step below round-off of the current time."""


@dataclass
class StepStats:
    """Work counters of an adaptive run."""

    evaluations: int = 0  #: right-hand-side evaluations
    accepted: int = 0
    rejected: int = 0


@dataclass
class Step:
    """One attempted step: its end state, error norm, and what dense output needs."""

    t: float
    h: float
    start: State
    end: State
    stages: Stages
    error: float
    dense_stages: Stages | None = None  #: with the extra stages of DOP853's interpolant


class StepWatch(Protocol):
    """What a loop with a memory of its past (lcons.plant) hears from the integrator."""

    def begin(self, t: float) -> None:
        """A step from ``t`` is about to be evaluated (its stages, or the field at ``t``)."""

    def accepted(self, integ: "AdaptiveRKMK", rhs: VectorField, step: Step, driven_velocity) -> None:
        """``step`` was accepted."""


class AdaptiveRKMK:
    """Variable-step RKMK on an embedded tableau (``dopri5``, ``dop853``)."""

    def __init__(
        self,
        group: MatrixLieGroup,
        tableau: ButcherTableau,
        rtol: float = 1e-6,
        atol: float = 1e-9,
        safety: float = 0.9,
        min_factor: float = 0.2,
        max_factor: float = 10.0,
        max_step: float = math.inf,
        first_step: float | None = None,
        stepper: RKMK | None = None,
        members: int = 1,
    ):
        if not tableau.is_embedded:
            raise ValueError(f"{tableau.name} has no embedded solution: adaptive steps need one (dopri5, dop853)")
        # atol = 0 would make the scale of a velocity at rest zero, and its error 0/0
        if not (rtol > 0 and atol > 0):
            raise ValueError("rtol and atol must be positive")
        self.group = group
        self.tableau = tableau
        # the compiled backend passes its fused stepper (lcons.kernels.stepper.FusedRKMK)
        self.stepper = RKMK(group, tableau) if stepper is None else stepper
        if self.stepper.tableau is not tableau:
            raise ValueError("the stepper must use the adaptive method's tableau")
        self.rtol, self.atol = float(rtol), float(atol)
        self.safety, self.min_factor, self.max_factor = safety, min_factor, max_factor
        self.max_step = max_step
        self.first_step = first_step
        if members < 1:
            raise ValueError(f"members must be positive, got {members}")
        self.members = int(members)
        self.exponent = -1.0 / (tableau.error_order + 1)
        self.stats = StepStats()
        dense = tableau.dense
        self._extra_rows = []
        if dense is not None and dense.kind == "dop853":
            s = tableau.stages
            for row in dense.A_extra:
                self._extra_rows.append(np.array(row[: s + len(self._extra_rows)], dtype=float))

    # -- error norm --------------------------------------------------------------------------
    def _scales(self, start: State, end: State) -> list[Array]:
        G = self.group
        pos = np.maximum(G.coordinate_scale(start.g), G.coordinate_scale(end.g))
        sc = [self.atol + self.rtol * pos, self.atol + self.rtol * np.maximum(np.abs(start.v), np.abs(end.v))]
        if start.g_driven is not None and end.g_driven is not None:
            posd = np.maximum(G.coordinate_scale(start.g_driven), G.coordinate_scale(end.g_driven))
            sc.append(self.atol + self.rtol * posd)
        return sc

    def _parts(self, st: Stages, weights: np.ndarray) -> list[Array]:
        slopes = [st.k, st.l] + ([st.kd] if st.kd else [])
        return [x.combination(weights) for x in slopes]

    def _member_squares(self, xs: list[Array], scales: list[Array]) -> tuple[np.ndarray, int]:
        """Per member, ``sum (x / scale)^2`` over its entries, and how many entries a member has.

        Agent arrays split into ``members`` equal leading blocks; a 1-D array (the reference of a
        batch flattened into one graph, lcons.ensemble) is shared and counts in every member.
        """
        total, size = np.zeros(self.members), 0
        for x, sc in zip(xs, scales):
            q = (x / sc) ** 2
            if q.ndim == 1:
                total += np.sum(q)
                size += q.size
            else:
                total += q.reshape(self.members, -1).sum(axis=1)
                size += q.size // self.members
        return total, size

    def error_norm(self, h: float, start: State, end: State, st: Stages) -> float:
        """The scaled norm of the local error estimate (accept the step when it is <= 1)."""
        compiled = getattr(self.stepper, "error_norm", None)  # a fused stepper brings its own
        if compiled is not None:
            return compiled(h, start, end, st, self.rtol, self.atol, self.members)
        scales = self._scales(start, end)
        vectors = self.tableau.error_vectors
        if self.members > 1:
            return self._member_error_norm(h, st, scales, vectors)
        size = sum(s.size for s in scales)
        if self.tableau.error_kind == "embedded":
            total = sum(float(np.sum((h * e / s) ** 2)) for e, s in zip(self._parts(st, vectors[0]), scales))
            return math.sqrt(total / size)
        # dop853: Hairer's blend of the 5th- and 3rd-order estimates
        e5 = sum(float(np.sum((e / s) ** 2)) for e, s in zip(self._parts(st, vectors[0]), scales))
        e3 = sum(float(np.sum((e / s) ** 2)) for e, s in zip(self._parts(st, vectors[1]), scales))
        if e5 == 0.0 and e3 == 0.0:
            return 0.0
        return abs(h) * e5 / math.sqrt((e5 + 0.01 * e3) * size)

    def _member_error_norm(self, h: float, st: Stages, scales: list[Array], vectors) -> float:
        """:meth:`error_norm` per member, the largest of them."""
        if self.tableau.error_kind == "embedded":
            total, size = self._member_squares([h * e for e in self._parts(st, vectors[0])], scales)
            return float(np.sqrt(np.max(total) / size))
        e5, size = self._member_squares(self._parts(st, vectors[0]), scales)
        e3, _ = self._member_squares(self._parts(st, vectors[1]), scales)
        exact = (e5 == 0.0) & (e3 == 0.0)
        with np.errstate(invalid="ignore", divide="ignore"):
            norms = np.where(exact, 0.0, abs(h) * e5 / np.sqrt((e5 + 0.01 * e3) * size))
        return float(np.max(norms))  # NaN if any member's is: the step is then refused as non-finite

    # -- one step ----------------------------------------------------------------------------
    def attempt(self, rhs: VectorField, t: float, h: float, state: State, driven_velocity=None, first=None) -> Step:
        """Take one step of size ``h`` (FSAL: ``first`` is the field at ``(t, state)``)."""
        st = self.stepper.stages(rhs, t, h, state, driven_velocity, first)
        self.stats.evaluations += st.evaluations
        end = self.stepper.combine(state, h, self.tableau.b, st)
        return Step(t=t, h=h, start=state, end=end, stages=st, error=self.error_norm(h, state, end, st))

    def dense(self, rhs: VectorField, step: Step, times, driven_velocity=None) -> list[State]:
        """States at ``times`` inside ``[step.t, step.t + step.h]`` from the continuous extension.

        Both interpolants are linear in the stage slopes, ``u(s) = h sum_i w_i(s) k_i`` (and so
        for ``v`` and the driven element), so each state is one :meth:`RKMK.combine` with the
        weights :meth:`dense_weights`, compiled or numpy as the stepper is.
        """
        d = self.tableau.dense
        if d is None:
            raise ValueError(f"{self.tableau.name} has no dense output")
        st = step.stages
        if d.kind == "dop853":
            if step.dense_stages is None:
                ext = st.extended(self.tableau.stages + len(self._extra_rows))
                for row, c in zip(self._extra_rows, d.c_extra):
                    self.stepper.add_stage(rhs, step.t + float(c) * step.h, step.h, step.start, row, ext, driven_velocity)
                self.stats.evaluations += ext.evaluations
                step.dense_stages = ext
            st = step.dense_stages
        return [self.stepper.combine(step.start, step.h, self.dense_weights((t - step.t) / step.h), st) for t in times]

    def dense_weights(self, s: float) -> np.ndarray:
        """``w(s)`` with ``y(s) - y_n = h sum_i w_i(s) k_i`` over the stages (DOP853: its extra
        stages included), ``s`` in ``[0, 1]`` (:meth:`ButcherTableau.dense_weights`)."""
        return self.tableau.dense_weights(s)  # many at once (a history lookup): weights along the last axis

    # -- driving a whole run -------------------------------------------------------------------
    def initial_step(self, rhs: VectorField, t0: float, state: State, driven_velocity=None, first=None) -> float:
        """Hairer's starting step: ``h`` with ``(h^(q+1)) |f'| ~ 0.01`` in the scaled norm."""
        G = self.group
        xi0, a0 = first if first is not None else rhs(t0, state)
        self.stats.evaluations += 0 if first is not None else 1
        compiled = getattr(self.stepper, "initial_step", None)  # a fused stepper brings its own
        if compiled is not None and (state.g_driven is None or driven_velocity is not None):
            h = compiled(self, rhs, t0, state, (xi0, a0))
            self.stats.evaluations += 1
            if not h > 0:
                raise StepSizeTooSmall(f"no starting step at t = {t0:.6g} s: the field there is too large to take one")
            return h
        scales = self._scales(state, state)
        y0 = [G.coordinate_scale(state.g), state.v]
        f0 = [np.asarray(xi0), np.asarray(a0)]
        if state.g_driven is not None and driven_velocity is not None:
            y0.append(G.coordinate_scale(state.g_driven))
            f0.append(np.asarray(driven_velocity(t0)))

        def rms(xs):
            if self.members > 1:  # per member: the step must suit the hardest one
                total, size = self._member_squares(xs, scales)
                return np.sqrt(total / size)
            size = sum(s.size for s in scales[: len(xs)])
            return math.sqrt(sum(float(np.sum((x / s) ** 2)) for x, s in zip(xs, scales)) / size)

        d0, d1 = rms(y0), rms(f0)
        if self.members > 1:  # the members' own guesses; a member at rest has none to give
            guess = np.where((d0 < 1e-5) | (d1 < 1e-5), np.inf, 0.01 * d0 / np.maximum(d1, 1e-300))
            # a member's field not finite: no step (as for one member, and the compiled step)
            h0 = math.nan if np.isnan(guess).any() else float(np.min(guess)) if np.isfinite(np.min(guess)) else 1e-6
        else:
            h0 = 1e-6 if d0 < 1e-5 or d1 < 1e-5 else 0.01 * d0 / d1
        h0 = min(h0, self.max_step)
        if not h0 > 0:  # the field's norm overflowed (or is not finite): no step can follow it
            raise StepSizeTooSmall(f"no starting step at t = {t0:.6g} s: the field there is too large to take one")
        Y1 = State(
            g=G.compose(state.g, G.exp(h0 * f0[0])),
            v=state.v + h0 * f0[1],
            g_driven=None if len(f0) < 3 else G.compose(state.g_driven, G.exp(h0 * f0[2])),
        )
        xi1, a1 = rhs(t0 + h0, Y1)
        self.stats.evaluations += 1
        f1 = [G.dexpinv(h0 * f0[0], xi1), np.asarray(a1)]
        if len(f0) > 2:
            f1.append(G.dexpinv(h0 * f0[2], driven_velocity(t0 + h0)))
        d2 = rms([a - b for a, b in zip(f1, f0)]) / h0
        q = self.tableau.error_order
        if self.members > 1:
            worst = np.maximum(d1, d2)
            guess = np.where(worst <= 1e-15, np.inf, (0.01 / np.maximum(worst, 1e-300)) ** (1.0 / (q + 1)))
            h1 = float(np.min(guess)) if np.isfinite(np.min(guess)) else max(1e-6, h0 * 1e-3)
        else:
            h1 = max(1e-6, h0 * 1e-3) if max(d1, d2) <= 1e-15 else (0.01 / max(d1, d2)) ** (1.0 / (q + 1))
        return min(100 * h0, h1, self.max_step)

    def iterate(
        self,
        rhs: VectorField,
        state: State,
        t0: float,
        t_final: float,
        output_times: np.ndarray | None = None,
        driven_velocity: DrivenVelocity | None = None,
        every: int | None = None,
        memory: Memory | None = None,
        breaks: np.ndarray | None = None,
        watch: StepWatch | None = None,
        blocks: bool = False,
    ) -> Iterator[tuple[int, float, State]] | Iterator[Records]:
        """Integrate to ``t_final``, yielding ``(step, t, state)`` at ``output_times`` (dense
        output; ``t0`` and ``t_final`` included) or, with ``every``, at every k-th accepted step.
        ``memory`` (a hybrid law's) is started at ``t0`` and jumps after every accepted step; a
        jump discards the step's last stage (FSAL), which the old memory's field gave. Steps
        never straddle ``breaks`` (increasing times where the field is not smooth): they land on
        each, and the field is evaluated afresh after it. ``watch`` hears of each step before its
        stages and of each accepted step (a delayed loop's history, lcons.plant). With ``blocks`` the
        items are :class:`~lcons.integrators.rkmk.Records`: a compiled stretch's records in one."""
        if output_times is None and every is None:
            raise ValueError("give output_times or every")
        outs = None if output_times is None else np.asarray(output_times, dtype=float)
        pending = 0
        emit = Records.one if blocks else record
        if memory is not None:
            memory.start(float(t0), state)
        if outs is not None:
            if outs.size == 0 or np.any(np.diff(outs) <= 0) or outs[0] < t0 or outs[-1] > t_final:
                raise ValueError("output_times must increase within [t0, t_final]")
            while pending < outs.size and outs[pending] <= t0:
                yield emit(0, float(t0), state)
                pending += 1
        else:
            yield emit(0, float(t0), state)
        cuts = np.empty(0) if breaks is None else np.asarray(breaks, dtype=float)
        cuts = cuts[(cuts > t0) & (cuts < t_final)]
        cut = 0
        if watch is not None:
            watch.begin(float(t0))
        first = rhs(t0, state)
        self.stats.evaluations += 1
        h = self.first_step if self.first_step is not None else self.initial_step(rhs, t0, state, driven_velocity, first)
        t, n = float(t0), 0
        compiled = getattr(self.stepper, "adaptive_loop", None)
        run = None if compiled is None or memory is not None or watch is not None else \
            compiled(self, rhs, t, state, first, h, outs, pending, every)
        if run is not None:  # the same loop, in compiled stretches between breaks (lcons.kernels.stepper)
            while run.t < t_final:
                stop = float(cuts[cut]) if cut < cuts.size else t_final
                yield from run.to(stop, cut < cuts.size, t_final, blocks)
                while cut < cuts.size and cuts[cut] - run.t <= 1e-12 * max(1.0, abs(run.t)):
                    cut += 1
            return
        rejected_last = False
        while t < t_final:
            stop = float(cuts[cut]) if cut < cuts.size else t_final
            h = min(h, self.max_step, stop - t)
            if t + h >= stop or (stop - (t + h)) < 1e-12 * max(1.0, abs(stop)):
                h = stop - t  # land exactly on t_final or the next break
            if h <= 16 * np.finfo(float).eps * max(1.0, abs(t)):
                raise StepSizeTooSmall(f"step size {h:.3g} s at t = {t:.6g} s is below round-off")
            if watch is not None:
                watch.begin(t)
            step = self.attempt(rhs, t, h, state, driven_velocity, first)
            err = step.error
            if not np.isfinite(err):
                raise FloatingPointError(f"non-finite error estimate at t = {t:.6g} s")
            if err > 1.0:
                self.stats.rejected += 1
                h *= max(self.min_factor, self.safety * err**self.exponent)
                rejected_last = True
                continue
            self.stats.accepted += 1
            n += 1
            t_new = stop if h == stop - t else t + h
            if watch is not None:
                watch.accepted(self, rhs, step, driven_velocity)
            if outs is not None:
                inside = []
                while pending < outs.size and outs[pending] <= t_new:
                    inside.append(float(outs[pending]))
                    pending += 1
                interior = [x for x in inside if x < t_new]
                dense = dict(zip(interior, self.dense(rhs, step, interior, driven_velocity))) if interior else {}
                for x in interior:  # within the step: the memory it was taken with
                    yield emit(n, x, dense[x])
                jumped = memory is not None and memory.jump(t_new, step.end)
                if inside and inside[-1] == t_new:  # at its end: after the jump (right-continuous)
                    yield emit(n, t_new, step.end)
            else:
                jumped = memory is not None and memory.jump(t_new, step.end)
                if n % every == 0 or t_new >= t_final:
                    yield emit(n, t_new, step.end)
            factor = self.max_factor if err == 0 else min(self.max_factor, self.safety * err**self.exponent)
            if rejected_last:
                factor = min(1.0, factor)
            rejected_last = False
            state, t = step.end, t_new
            at_break = cut < cuts.size and t_new == stop
            # and past any break within round-off of it (one instant computed two ways)
            while cut < cuts.size and cuts[cut] - t_new <= 1e-12 * max(1.0, abs(t_new)):
                cut += 1
            first = step.stages.last if self.tableau.fsal and not jumped and not at_break else None
            if first is None:
                if watch is not None:
                    watch.begin(t)
                first = rhs(t, state)
                self.stats.evaluations += 1
            h *= factor
