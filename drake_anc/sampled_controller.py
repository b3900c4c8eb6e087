"""The paper's controller as a fixed-rate, deployable block.

Every period ``h`` it samples the encoders, the end-effector sensor and the
trajectory, computes the torque of (15), (18), (23) and holds it (zero-order
hold) until the next sample; the adaptation laws (25) and (26) are discrete
states.  Between samples their right-hand sides are constant (all inputs are
held), so the one-step updates

    phi_hat[k+1] = Proj_box(phi_hat[k] + h Gamma_b (Y_J^T Lambda^T e1)[k])
    W_hat[k+1]   = Proj_ball(W_hat[k] + h (-Gamma_w S[k] e2[k]^T + boundary term))

integrate them exactly for held inputs (the boundary term of (26) is applied
with its value at the sample, then the result is projected onto
``Lw <= Wm``).

Sampling the high-gain robust term ``gamma1`` (23) limits the period: near
``e2 = 0`` the loop ``M e2_dot = -(K1 + dgamma1/de2) e2`` held over ``h``
maps ``e2[k+1] = (I - h M^-1 G) e2[k]``, ``G = K1 + 2 ku dM1^2 / eps1``, which
is stable only for ``h lambda_max(M^-1 G) < 2`` and oscillates (chatters) above
1.  ``sampling_report`` gives these numbers for a scenario; the remedy
``rate_aware_robust_term`` caps the slope of ``gamma1`` so that
``h lambda_max(M^-1 (K1 + slope)) <= target``: it raises the effective
``eps1`` (a larger ultimate bound, eq. 35) in exchange for no chatter.
"""

from dataclasses import dataclass

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from . import puma560
from .estimator import KinematicParameterEstimator, clip_to_box
from .kinematic_loop import _E1, _E2, _EQ, _THD_D, _Z1, KinematicLoop
from .torque_controller import adaptive_torque, robust_slope
from .trajectory import REFERENCE_SIZE
from .weight_adaptation import projected_weight_step, weight_norm


@dataclass
class SamplingReport:
    period: float
    robust_slope: float  # d gamma1 / d e2 at 0 (N m s/rad)
    max_eigenvalue: float  # lambda_max(M^-1 (K1 + slope)) at the initial pose (1/s)
    h_lambda: float  # period * max_eigenvalue: < 1 no oscillation, < 2 stable
    effective_epsilon: float  # eps1 the rate-aware term uses (= eps1 if no cap)

    @property
    def stable(self) -> bool:
        return self.h_lambda < 2.0

    @property
    def chatters(self) -> bool:
        return self.h_lambda >= 1.0

    def message(self) -> str:
        return (f"sampled at {1 / self.period:g} Hz: h * lambda_max(M^-1 (K1 + 2 ku dM1^2/eps1)) = "
                f"{self.period:g} s * {self.max_eigenvalue:.4g} 1/s = {self.h_lambda:.3g} "
                f"(robust slope {self.robust_slope:.4g} N m s/rad, eps1 {self.effective_epsilon:.3g}); "
                f"below 1 the held loop is smooth, "
                f"1 to 2 it oscillates, above 2 it is unstable and the robust term chatters")


def inertia_at(theta) -> np.ndarray:
    """The nominal model's joint-space inertia (what a controller designer has)."""
    model = puma560.make_plant()
    context = model.CreateDefaultContext()
    model.SetPositions(context, np.asarray(theta, dtype=float))
    return model.CalcMassMatrix(context)


def _h_lambda(M, K1, slope, period) -> float:
    """``h lambda_max(M^-1 (K1 + slope))``: the held loop's stability number."""
    return period * float(np.max(np.linalg.eigvals(np.linalg.solve(M, np.diag(K1 + slope))).real))


def sampling_report(scenario, period, rate_aware=False, target=1.0) -> SamplingReport:
    c = scenario.controller
    K1 = np.asarray(c.K1, dtype=float)
    M = inertia_at(scenario.plant.initial_positions)
    slope, eps = robust_slope(c.robust_bound, c.robust_epsilon), c.robust_epsilon
    if rate_aware and c.robust_bound > 0:
        slope, eps = rate_aware_slope(M, K1, c.robust_bound, c.robust_epsilon, period, target)
    h_lambda = _h_lambda(M, K1, slope, period)
    return SamplingReport(period=period, robust_slope=slope, max_eigenvalue=h_lambda / period,
                          h_lambda=h_lambda, effective_epsilon=eps)


def rate_aware_slope(M, K1, bound, epsilon, period, target=1.0):
    """Largest robust slope ``s <= 2 ku dM1^2 / eps1`` with
    ``h lambda_max(M^-1 (K1 + s)) <= target`` (bisection), and the ``eps1`` that
    gives it."""
    nominal = robust_slope(bound, epsilon)
    if _h_lambda(M, K1, nominal, period) <= target:
        return nominal, epsilon
    lo, hi = 0.0, nominal
    if _h_lambda(M, K1, lo, period) > target:
        return 0.0, float("inf")  # K1 alone is already too stiff for this period
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _h_lambda(M, K1, mid, period) <= target else (lo, mid)
    return lo, robust_slope(bound, 1.0) / lo  # the eps1 whose slope is lo


class SampledAdaptiveNnController(LeafSystem):
    """Fixed-rate version of the paper's controller (see the module docstring).

    Inputs: ``plant_state``, ``pose`` = ``[p; q]`` and ``reference`` (as the
    ``KinematicLoop``'s).
    Outputs: ``tau`` (held), ``phi_hat``, ``Lw``, and the sampled ``e1``,
    ``eq``, ``e2``, ``thd_d`` (held, for logging)."""

    #: What the sample logs, in this order: the loop's signals at the sample.
    _LOG = (("e1", 6), ("eq", 4), ("e2", 6), ("thd_d", 6))

    def __init__(self, scenario, network, period, robust_epsilon=None, kinematics=None):
        super().__init__()
        s = scenario
        c, k, nw = s.controller, s.kinematics, s.network
        kinematics = kinematics if kinematics is not None else puma560.kinematics()
        # The continuous-time blocks' plain functions do the work of one sample.
        self._loop = KinematicLoop(kinematics, c.Kp, c.Kv, c.null_space, c.max_condition_number,
                                   c.position_error, nw.quaternion_input)
        self._estimator = KinematicParameterEstimator(k.initial_estimate, k.lower, k.upper, k.gain,
                                                      k.adapt, k.composite_gain)
        self._net = network
        self._h = float(period)
        self._K1 = np.asarray(c.K1, dtype=float)
        self._bound = float(c.robust_bound)
        self._eps = float(robust_epsilon if robust_epsilon is not None else c.robust_epsilon)
        self._network_on = nw.enabled
        self._gain_w, self._Wm = float(nw.gain), float(nw.weight_bound)
        l, n = network.num_nodes, kinematics.n
        self._l, self._n = l, n
        self._state = self.DeclareVectorInputPort("plant_state", 2 * n)
        self._pose = self.DeclareVectorInputPort("pose", 7)
        self._reference = self.DeclareVectorInputPort("reference", REFERENCE_SIZE)
        self._tau_group = self.DeclareDiscreteState(n)
        self._phi_group = self.DeclareDiscreteState(BasicVector(np.asarray(k.initial_estimate, dtype=float)))
        w0 = np.full(l * n, nw.initial_weight if nw.enabled else 0.0)
        self._W_group = self.DeclareDiscreteState(BasicVector(w0))
        self._log_group = self.DeclareDiscreteState(sum(size for _, size in self._LOG))
        self.DeclarePeriodicDiscreteUpdateEvent(self._h, 0.0, self._update)
        self.DeclareStateOutputPort("tau", self._tau_group)
        self.DeclareStateOutputPort("phi_hat", self._phi_group)
        self.DeclareVectorOutputPort("Lw", 1, self._calc_Lw, prerequisites_of_calc={self.xd_ticket()})
        start = 0
        for name, size in self._LOG:
            self.DeclareVectorOutputPort(name, size, self._make_log_output(slice(start, start + size)),
                                         prerequisites_of_calc={self.xd_ticket()})
            start += size

    def set_adaptive_state(self, context, phi_hat, W_hat):
        """Sets the discrete states ``phi_hat`` (m) and ``W_hat`` (l*n, row-major)."""
        context.SetDiscreteState(self._phi_group, np.asarray(phi_hat, dtype=float))
        context.SetDiscreteState(self._W_group, np.asarray(W_hat, dtype=float).ravel())

    def _make_log_output(self, part):
        def calc(context, output):
            output.SetFromVector(context.get_discrete_state(self._log_group).get_value()[part])
        return calc

    def _calc_Lw(self, context, output):
        output.SetAtIndex(0, weight_norm(context.get_discrete_state(self._W_group).get_value(), self._gain_w))

    def step(self, x, pose, reference, phi, W):
        """One sample (module docstring) as a plain function: the held torque,
        ``phi_hat[k+1]``, ``W_hat[k+1]`` (l x n) and ``[e1, eq, e2, thd_d]``
        at the sample."""
        out = self._loop.compute_stacked(x, pose, phi, reference)
        e2 = out[_E2]
        S = self._net.basis(out[_Z1])
        tau = adaptive_torque(S, W, e2, self._K1, self._bound, self._eps)
        lower, upper = self._estimator.box
        rate = self._estimator.rate(phi, out[self._loop.regression_slice], out[self._loop.prediction_slice])
        phi_next = clip_to_box(phi + self._h * rate, lower, upper)
        W_next = projected_weight_step(W, S, e2, self._gain_w, self._Wm, self._h) if self._network_on else W
        return tau, phi_next, W_next, np.concatenate([out[_E1], out[_EQ], e2, out[_THD_D]])

    def _update(self, context, discrete_state):
        tau, phi_next, W_next, log = self.step(
            self._state.Eval(context), self._pose.Eval(context), self._reference.Eval(context),
            context.get_discrete_state(self._phi_group).CopyToVector(),
            context.get_discrete_state(self._W_group).CopyToVector().reshape(self._l, self._n))
        discrete_state.get_mutable_vector(self._tau_group).SetFromVector(tau)
        discrete_state.get_mutable_vector(self._phi_group).SetFromVector(phi_next)
        discrete_state.get_mutable_vector(self._W_group).SetFromVector(W_next.ravel())
        discrete_state.get_mutable_vector(self._log_group).SetFromVector(log)
