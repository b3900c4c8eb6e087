"""The RBFNN weight adaptation: law (26) with trace projection, errata E2, E3 (one of the four controller blocks)."""

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from ..core.jit import jit
from ..resolution.sampling import STEP_MARGIN  # noqa: F401 - the step's margin, used below and re-exported


@jit
def weight_norm(W, gain):
    """``Lw = Tr(W^T Gamma_w^-1 W) = |W|^2 / gain`` (the set of (28) is ``Lw <= Wm``)."""
    acc = 0.0
    for w in W.flat:
        acc += w * w
    return acc / gain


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
def flat_weight_rate(W, S, e2, gain, weight_bound):
    """:func:`weight_rate` on the row-major state vector (the block's
    derivative, one compiled call)."""
    return weight_rate(W.reshape(S.size, e2.size), S, e2, gain, weight_bound).ravel()




@jit
def step_normalisation(S, feedback_gain, gain, period):
    """Per joint ``d_j = 1 / (1 + h Gamma_w |S|^2 / (STEP_MARGIN G_j))``.

    Stepped at ``h``, law (26) is an integrator in the ``e2`` loop: the
    network torque moves by ``dW^T S = -h Gamma_w |S|^2 e2`` per step.  With
    the torque ``-G e2`` held over the step, a joint of inertia ``m``
    maps ``[e2; u]`` by ``[[1 - hG/m, h/m], [-h Gamma_w |S|^2, 1]]``, whose
    determinant ``1 - (h/m)(G - h Gamma_w |S|^2)`` exceeds 1 (an oscillation
    of ~100 Hz grows, whatever ``m``) once ``h Gamma_w |S|^2 > G``.  The
    continuous law has no such limit.  Scaling joint ``j``'s column of the
    step by ``d_j`` keeps the integral gain below ``STEP_MARGIN G_j``: the
    normalised-gradient form of the discrete law, ``d_j = 1 + O(h)``, so the
    law (26) as ``h -> 0``."""
    return 1.0 / (1.0 + period * gain * (S @ S) / (STEP_MARGIN * feedback_gain))


@jit
def projected_weight_step(W, S, e2, gain, weight_bound, period, feedback_gain):
    """One step of (26) held over ``period``, projected onto ``Lw <= Wm``
    (the fixed-rate controller's update of ``W_hat``), with ``e2`` scaled per
    joint by :func:`step_normalisation` of ``feedback_gain`` (``G_j``; an
    infinite one: no scaling)."""
    e2n = e2 * step_normalisation(S, feedback_gain, gain, period)
    return onto_ball(W + period * weight_rate(W, S, e2n, gain, weight_bound), gain, weight_bound)[0]


@jit
def flat_weight_step(W, S, e2, gain, weight_bound, period, feedback_gain):
    """:func:`projected_weight_step` on the row-major state vector (one compiled call)."""
    return projected_weight_step(W.reshape(S.size, e2.size), S, e2, gain, weight_bound, period,
                                 feedback_gain).ravel()


class RbfWeightAdaptation(LeafSystem):
    """State ``W_hat`` (l x n, stored row-major) following law (26), corrected
    (E2, E3), with the projection onto ``Lw = Tr(W_hat^T Gamma_w^-1 W_hat) <= Wm`` (28).

    .. pydrake_system::

        name: RbfWeightAdaptation
        input_ports:
        - S
        - e2
        - feedback_gain (with period > 0 only)
        output_ports:
        - W_hat
        - Lw

    Inputs: ``S`` (l) and ``e2`` (n), from the torque controller; with
    ``period > 0``, ``feedback_gain`` (``G_j``, the torque controller's output
    of that name; left unconnected, the step is not normalised).  Outputs:
    ``W_hat`` (l n), the state (not projected: the controller scales it onto
    the ball, ``bound``), and ``Lw`` of the state (for the logs).

    ``period = 0``: continuous state.  ``period > 0``: a discrete state,
    ``W_hat[k+1]`` = (26) held over the period, normalised per joint and
    projected onto ``Lw <= Wm`` (:func:`projected_weight_step`).

    Args:
        num_nodes: ``l``.
        num_joints: ``n``.
        gain: ``Gamma_w = gain I``.
        weight_bound: ``Wm`` of (28).
        initial_weight: every entry of ``W_hat(0)`` (inside the ball, 28).
        period: 0 (continuous) or the fixed rate's period (s).
        lag_factor: with the arm's drive in the loop, the step's margin is
            ``lag_factor * STEP_MARGIN`` (``resolution.gains.weight_step_factor``;
            1: none, the step as without a drive).
    """

    def __init__(self, num_nodes, num_joints, gain, weight_bound, initial_weight=0.0, period=0.0, lag_factor=1.0):
        super().__init__()
        self._l, self._n = int(num_nodes), int(num_joints)
        self._gain = float(gain)
        self._Wm = float(weight_bound)
        self._period = float(period)
        self._W0 = np.full(self._l * self._n, float(initial_weight))
        if weight_norm(self._W0, self._gain) > self._Wm:
            raise ValueError("initial weights violate Tr(W0^T Gamma_w^-1 W0) <= Wm (28)")
        self._S = self.DeclareVectorInputPort("S", self._l)
        self._e2 = self.DeclareVectorInputPort("e2", self._n)
        self._no_gain = np.full(self._n, np.inf)
        self._lag_factor = float(lag_factor)
        if not 0.0 < self._lag_factor <= 1.0:
            raise ValueError(f"lag_factor {lag_factor} must lie in (0, 1]")
        if self._period > 0:
            # G_j of the torque's held feedback (``step_normalisation``); unconnected: no scaling
            self._feedback_gain = self.DeclareVectorInputPort("feedback_gain", self._n)
            self._state_index = self.DeclareDiscreteState(BasicVector(self._W0))
            self.DeclarePeriodicDiscreteUpdateEvent(self._period, 0.0, self._update)
            ticket = self.xd_ticket()
        else:
            self._state_index = self.DeclareContinuousState(BasicVector(self._W0))
            ticket = self.xc_ticket()
        self.DeclareStateOutputPort("W_hat", self._state_index)
        self.DeclareVectorOutputPort("Lw", 1, self._calc_Lw, prerequisites_of_calc={ticket})

    @property
    def bound(self):
        """``(gain, Wm)``: ``Lw = |W|^2 / gain <= Wm`` is the projection set (28)."""
        return self._gain, self._Wm

    def _state(self, context) -> np.ndarray:
        if self._period > 0:
            return context.get_discrete_state(self._state_index).get_value()
        return context.get_continuous_state_vector().CopyToVector()

    def _calc_Lw(self, context, output):
        output.SetAtIndex(0, weight_norm(self._state(context), self._gain))

    def DoCalcTimeDerivatives(self, context, derivatives):
        derivatives.get_mutable_vector().SetFromVector(flat_weight_rate(
            context.get_continuous_state_vector().CopyToVector(), self._S.Eval(context), self._e2.Eval(context),
            self._gain, self._Wm))

    @property
    def lag_factor(self) -> float:
        """The factor on the fixed-rate step's margin (the drive's lag, a delay budget's scale)."""
        return self._lag_factor

    def _update(self, context, discrete_state):
        G = self._feedback_gain.Eval(context) if self._feedback_gain.HasValue(context) else self._no_gain
        if self._lag_factor != 1.0:  # STEP_MARGIN G_j -> STEP_MARGIN (lag_factor G_j): the drive's lag
            G = self._lag_factor * G
        discrete_state.get_mutable_vector(self._state_index).SetFromVector(flat_weight_step(
            context.get_discrete_state(self._state_index).get_value(), self._S.Eval(context), self._e2.Eval(context),
            self._gain, self._Wm, self._period, G))
