"""Objective I: agree on position, velocities to zero (paper Eq. Consensus_Closed_loop_Dynamics_Lie_group).

``v_i' = -(1/alpha_i) I^{-1} (Kp sum_j a_ij grad_ij + R_diss v_i)``, with Lyapunov function
``V1 = Kp/2 sum_ij a_ij Psi(g_j^{-1} g_i) + 1/2 sum_i alpha_i v_i . I v_i`` and
``dV1/dt = -sum_i v_i . R_diss v_i`` (Theorem 1).
"""

from __future__ import annotations

import numpy as np

from ..integrators.rkmk import State
from .base import ConsensusLaw, Evaluation


class PositionConsensus(ConsensusLaw):
    """Objective I on an undirected graph."""

    objective = 1
    information = ("relative attitudes of its neighbours (g_j^-1 g_i)", "its own body velocity")
    diagnostics = ("lyapunov_rate",)
    compiled_form = True
    left_invariant = True

    def _solve(self, t, state: State):
        pairs = self.kernel.pairs(state.g)  # objective I needs no velocity errors
        grad_sum = self.kernel.to_receivers(pairs.grad)
        force = self.gains.agentwise(self.gains.Kp, 1) * grad_sum + self.gains.dissipate(state.v)
        acc = -self.agents.apply_inverse(force) / self.agents.alpha[:, None]
        return acc, pairs, {}

    def _v1(self, pairs, v):
        """``V1`` from the pair errors (or the ``g_ij``) and the velocities."""
        # the sum over ordered pairs counts each undirected edge twice, hence Kp/2
        v1 = 0.5 * self.gains.Kp * self.member_total(self.kernel.potential(pairs))
        return v1 + self.member_total(self.agents.kinetic_energy(v))

    certified_set = "S^1"

    def certificate_terms(self, g0, v0):
        """``V1(0)``, shape ``(...)``, against ``Kp tau_L / 2`` (Theorem 1's ``S^1``)."""
        return np.asarray(self.evaluate(0.0, State(g0, v0, None)).lyapunov, dtype=float), 0.5 * self.gains.Kp * self.psi.tau_L

    def lyapunov_and_disagreement(self, t, state: State):
        g_rel = self.kernel.relative(state.g)  # neither gradients nor inverses needed
        return self._v1(g_rel, state.v), self.kernel.disagreement(g_rel)

    def evaluate(self, t, state: State) -> Evaluation:
        acc, pairs, _ = self._solve(t, state)
        rate = -self.member_total(state.v * self.gains.dissipate(state.v), axes=2)
        return Evaluation(
            acceleration=acc,
            torque=self.agents.torque(state.v, acc),
            lyapunov=self._v1(pairs, state.v),
            lyapunov_agent=None,
            disagreement=self.kernel.disagreement(pairs),
            coupling_residual=None,
            lyapunov_rate=rate,
        )
