"""RBF weight adaptation, law (26) with trace projection (errata E2, E3)."""

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from .kernels import jit


@jit
def weight_norm(W, gain):
    """``Lw = Tr(W^T Gamma_w^-1 W) = |W|^2 / gain`` (the set of (28) is ``Lw <= Wm``)."""
    return np.sum(W * W) / gain


@jit
def onto_ball(W, gain, weight_bound):
    """``W`` scaled onto ``Lw <= Wm`` when it lies outside, and its ``Lw``."""
    Lw = weight_norm(W, gain)
    if Lw > weight_bound:
        return W * np.sqrt(weight_bound / Lw), weight_bound
    return W, Lw


@jit
def weight_rate(W, S, e2, gain, weight_bound):
    """Law (26), corrected.  With ``Gamma_w = gain I`` and
    ``Lw = Tr(W^T Gamma_w^-1 W)``:

      W_dot = -Gamma_w S e2^T                                  if Lw < Wm or e2^T W^T S > 0
      W_dot = -Gamma_w S e2^T + (e2^T W^T S / Lw) W            otherwise,

    so that on the boundary ``dLw/dt = 0`` (E3) and the test uses ``e2`` (E2).
    ``Lw >= Wm`` (not ``==``) catches a state an integration step put just past
    the bound."""
    rate = -gain * np.outer(S, e2)
    Lw = weight_norm(W, gain)
    if Lw >= weight_bound:
        s = e2 @ (W.T @ S)
        if s <= 0.0:
            rate += (s / Lw) * W
    return rate


@jit
def projected_weight_step(W, S, e2, gain, weight_bound, period):
    """One step of (26) held over ``period``, projected onto ``Lw <= Wm``
    (the fixed-rate controller's update of ``W_hat``)."""
    return onto_ball(W + period * weight_rate(W, S, e2, gain, weight_bound), gain, weight_bound)[0]


class RbfWeightAdaptation(LeafSystem):
    """Continuous state ``W_hat`` (l x n, stored row-major) following (26).

    Inputs: ``S`` (l), ``e2`` (n).  Outputs: ``W_hat`` (l*n) and
    ``Lw`` = Tr(W_hat^T Gamma_w^-1 W_hat), both functions of the state only.

    As for ``phi_hat``, the integration step that crosses ``Lw = Wm`` carries
    the state a little past it (relative 1e-4 to 1e-3 at the default accuracy)
    before the projection switches; on the boundary the corrected law then
    holds ``Lw`` constant.  The output ``W_hat`` is the state scaled onto the
    ball ``Lw <= Wm`` when it lies outside, so the controller never uses
    weights beyond the bound; ``Lw_state`` is the raw state's (the divergence
    monitor reports its largest relative excess)."""

    def __init__(self, num_nodes, num_joints, gain, weight_bound, initial_weight=0.0):
        super().__init__()
        self._l, self._n = int(num_nodes), int(num_joints)
        self._gain = float(gain)
        self._Wm = float(weight_bound)
        self._W0 = np.full(self._l * self._n, float(initial_weight))
        if weight_norm(self._W0, self._gain) > self._Wm:
            raise ValueError("initial weights violate Tr(W0^T Gamma_w^-1 W0) <= Wm (28)")
        self._state_index = self.DeclareContinuousState(BasicVector(self._W0))
        self._S = self.DeclareVectorInputPort("S", self._l)
        self._e2 = self.DeclareVectorInputPort("e2", self._n)
        state_only = {self.xc_ticket()}
        self.DeclareVectorOutputPort("W_hat", self._l * self._n, self._calc_W, prerequisites_of_calc=state_only)
        self.DeclareVectorOutputPort("Lw", 1, self._calc_Lw, prerequisites_of_calc=state_only)
        self.DeclareVectorOutputPort("Lw_state", 1, self._calc_Lw_state, prerequisites_of_calc=state_only)

    def _projected(self, context):
        return onto_ball(context.get_continuous_state_vector().CopyToVector(), self._gain, self._Wm)

    def _calc_W(self, context, output):
        output.SetFromVector(self._projected(context)[0])

    @property
    def bound(self):
        """``(gain, Wm)``: ``Lw = |W|^2 / gain <= Wm`` is the projection set (28)."""
        return self._gain, self._Wm

    def weights(self, context) -> np.ndarray:
        return context.get_continuous_state_vector().CopyToVector().reshape(self._l, self._n)

    def _calc_Lw_state(self, context, output):
        output.SetAtIndex(0, weight_norm(context.get_continuous_state_vector().CopyToVector(), self._gain))

    def _calc_Lw(self, context, output):
        output.SetAtIndex(0, self._projected(context)[1])

    def DoCalcTimeDerivatives(self, context, derivatives):
        rate = weight_rate(self.weights(context), self._S.Eval(context), self._e2.Eval(context),
                           self._gain, self._Wm)
        derivatives.get_mutable_vector().SetFromVector(rate.ravel())
