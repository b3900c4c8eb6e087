"""Backstepping step 2: the joint torque, eqs. (18), (21), (23)."""

import numpy as np
from pydrake.systems.framework import LeafSystem

from .kernels import jit

KU = 0.2785  # k_u of (23): the constant for which delta |e| - e tanh(e/eps *ku...) <= eps holds


@jit
def robust_term(e2, bound, epsilon):
    """Eq. (23): ``gamma1 = dM1 tanh(2 ku dM1 e2 / eps1)`` per joint."""
    return bound * np.tanh(2.0 * KU * bound * e2 / epsilon)


def robust_slope(bound, epsilon):
    """``d gamma1 / d e2`` at ``e2 = 0``: ``2 ku dM1^2 / eps1`` (what makes (23) stiff)."""
    return 2.0 * KU * bound * bound / epsilon


@jit
def adaptive_torque(S, W, e2, K1, bound, epsilon):
    """Eq. (18) with (21), (23): ``W^T S - K1 e2 - gamma1`` (``W`` is l x n)."""
    return S @ W - K1 * e2 - robust_term(e2, bound, epsilon)


class AdaptiveNeuralTorqueController(LeafSystem):
    """``tau = W_hat^T S(Z1) - K1 e2 - gamma1`` (eqs. 18, 21, 23).

    Inputs: ``S`` (l), ``W_hat`` (l*n, row-major), ``e2`` (n).
    Outputs: ``tau`` (n) and ``network_torque`` = W_hat^T S (n), for logging."""

    def __init__(self, num_nodes, K1, robust_bound, robust_epsilon):
        super().__init__()
        self._K1 = np.asarray(K1, dtype=float)
        n = self._K1.size
        self._l, self._n = int(num_nodes), n
        self._bound = float(robust_bound)
        self._eps = float(robust_epsilon)
        self._S = self.DeclareVectorInputPort("S", self._l)
        self._W = self.DeclareVectorInputPort("W_hat", self._l * n)
        self._e2 = self.DeclareVectorInputPort("e2", n)
        nn_deps = {self._S.ticket(), self._W.ticket()}
        self.DeclareVectorOutputPort("tau", n, self._calc_tau,
                                     prerequisites_of_calc=nn_deps | {self._e2.ticket()})
        self.DeclareVectorOutputPort("network_torque", n, self._calc_nn, prerequisites_of_calc=nn_deps)

    def _network(self, context):
        return self._S.Eval(context) @ self._W.Eval(context).reshape(self._l, self._n)

    def torque(self, S, W, e2):
        """Plain-function form of (18)."""
        return adaptive_torque(S, W, e2, self._K1, self._bound, self._eps)

    def _calc_tau(self, context, output):
        output.SetFromVector(self.torque(self._S.Eval(context), self._W.Eval(context).reshape(self._l, self._n),
                                         self._e2.Eval(context)))

    def _calc_nn(self, context, output):
        output.SetFromVector(self._network(context))
