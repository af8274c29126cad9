"""Objective II: agree on position and velocity, the coupled loop solved in the spatial frame.

``sigma_i = sum_j a_ij w_ij + Kp I^{-1} sum_j a_ij grad_ij`` should obey
``sigma_i' = -(1/alpha_i) I^{-1} (Kp sum_j a_ij grad_ij + R_diss sigma_i)``, which asks for
``delta_i v_i' - sum_j a_ij Ad(g_i^{-1} g_j) v_j' = b_i``. In spatial accelerations
``y_i = Ad(g_i) v_i'`` this is ``(L (x) I_m) y = D b``: singular for every configuration (a
common spatial acceleration is free), so lcons takes ``y = L^+ D b``, the least-squares
solution, and reports the residual ``||M v' - b||`` (docs/design.md#objective-ii, errata 3).
"""

from __future__ import annotations

import numpy as np

from ..integrators.rkmk import State
from .base import ConsensusLaw, Evaluation
from .laplacian import LaplacianPseudoInverse


class VelocityConsensus(ConsensusLaw):
    """Objective II on an undirected graph."""

    objective = 2
    information = ("relative attitudes and velocities of its neighbours",
                   "a global Laplacian solve: each acceleration depends on every agent's state (not distributed)")
    diagnostics = ("lyapunov_agent", "coupling_residual")
    compiled_form = True
    left_invariant = True

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.laplacian = LaplacianPseudoInverse(self.graph)  # factorised once per run

    def _solve(self, t, state: State):
        G = self.group
        pairs = self.kernel.pairs(state.g, state.v)
        grad_sum, sigma = self.sigma(pairs)
        target = self.sigma_target(grad_sum, sigma)
        b = self.sigma_rhs(state, pairs, target)
        y = self.laplacian.solve(G.act(state.g, b))
        acc = G.act(G.inverse(state.g), y)
        return acc, pairs, {"b": b, "sigma": sigma}

    def coupling_residual(self, pairs, acc, b):
        """``||M v' - b||`` over all agents (of each member, in a union):
        ``M v'_i = delta_i v_i' - sum_j a_ij Ad(g_i^{-1} g_j) v_j'``."""
        Mv = self.graph.degree[:, None] * acc - self.kernel.transport(pairs, acc)
        if self.members > 1:
            r = Mv - b
            return np.sqrt(self.member_total(r * r, axes=2))
        return np.linalg.norm(Mv - b, axis=(-2, -1))

    def evaluate(self, t, state: State) -> Evaluation:
        acc, pairs, extra = self._solve(t, state)
        residual = self.coupling_residual(pairs, acc, extra["b"])
        return self.sigma_evaluation(state, acc, pairs, extra["sigma"], coupling_residual=residual)
