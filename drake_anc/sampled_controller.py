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

from . import kernels, puma560
from .estimator import clip_to_box, project_to_box
from .kinematic_loop import KinematicLoop
from .torque_controller import KU, adaptive_torque
from .trajectory import REFERENCE_SIZE
from .weight_adaptation import projected_weight_step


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
                f"(robust slope {self.robust_slope:.4g} N m s/rad); below 1 the held loop is smooth, "
                f"1 to 2 it oscillates, above 2 it is unstable and the robust term chatters")


def inertia_at(theta) -> np.ndarray:
    """The nominal model's joint-space inertia (what a controller designer has)."""
    from .baselines.computed_torque import controller_model
    model = controller_model()
    context = model.CreateDefaultContext()
    model.SetPositions(context, np.asarray(theta, dtype=float))
    return model.CalcMassMatrix(context)


def sampling_report(scenario, period, rate_aware=False, target=1.0) -> SamplingReport:
    c = scenario.controller
    K1 = np.asarray(c.K1, dtype=float)
    M = inertia_at(scenario.plant.initial_positions)
    slope = 2.0 * KU * c.robust_bound ** 2 / c.robust_epsilon
    eps = c.robust_epsilon
    if rate_aware and c.robust_bound > 0:
        slope, eps = rate_aware_slope(M, K1, c.robust_bound, c.robust_epsilon, period, target)
    lam = float(np.max(np.linalg.eigvals(np.linalg.solve(M, np.diag(K1 + slope))).real))
    return SamplingReport(period=period, robust_slope=slope, max_eigenvalue=lam, h_lambda=period * lam,
                          effective_epsilon=eps)


def rate_aware_slope(M, K1, bound, epsilon, period, target=1.0):
    """Largest robust slope ``s <= 2 ku dM1^2 / eps1`` with
    ``h lambda_max(M^-1 (K1 + s)) <= target`` (bisection), and the ``eps1`` that
    gives it."""
    nominal = 2.0 * KU * bound ** 2 / epsilon

    def h_lambda(s):
        return period * float(np.max(np.linalg.eigvals(np.linalg.solve(M, np.diag(K1 + s))).real))

    if h_lambda(nominal) <= target:
        return nominal, epsilon
    lo, hi = 0.0, nominal
    if h_lambda(lo) > target:
        return 0.0, float("inf")  # K1 alone is already too stiff for this period
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if h_lambda(mid) <= target else (lo, mid)
    return lo, 2.0 * KU * bound ** 2 / lo


def sampled_update(x, pose, reference, phi, W, loop_constants, network, torque_constants, estimator_constants,
                   weight_constants, period):
    """One sample of the fixed-rate controller (module docstring): returns the
    held torque, ``phi_hat[k+1]``, ``W_hat[k+1]`` (l x n) and ``[e1, eq, e2,
    thd_d]`` at the sample.  A few compiled calls; deliberately not one
    compiled function, because numba's cache would not notice edits to the
    kernels it calls in other modules."""
    out = kernels.kinematic_loop(x, pose, phi, reference, *loop_constants)
    m, t = phi.size, kernels.TERMS
    e2 = out[kernels.E2[0]:kernels.E2[1]]
    S = kernels.rbf_basis(out[kernels.Z1[0]:kernels.Z1[1]], *network)
    tau = adaptive_torque(S, W, e2, *torque_constants)
    gain_b, composite, lower, upper = estimator_constants
    rate = gain_b * (out[t:t + m] - composite * out[t + m:t + 2 * m])
    phi_next = clip_to_box(project_to_box(phi, rate, lower, upper) * period + phi, lower, upper)
    network_on, gain_w, Wm = weight_constants
    W_next = projected_weight_step(W, S, e2, gain_w, Wm, period) if network_on else W
    log = np.concatenate([out[kernels.E1[0]:kernels.EQ[1]], e2, out[kernels.THD_D[0]:kernels.THD_D[1]]])
    return tau, phi_next, W_next, log


class SampledAdaptiveNnController(LeafSystem):
    """Fixed-rate version of the paper's controller (see the module docstring).

    Inputs: ``plant_state``, ``pose`` = ``[p; q]`` and ``reference`` (as the
    ``KinematicLoop``'s).
    Outputs: ``tau`` (held), ``phi_hat``, ``Lw``, and the sampled ``e1``,
    ``eq``, ``e2``, ``thd_d`` (held, for logging)."""

    def __init__(self, scenario, network, period, robust_epsilon=None):
        super().__init__()
        s = scenario
        c, k, nw = s.controller, s.kinematics, s.network
        self._kin = puma560.kinematics()
        self._loop = KinematicLoop(self._kin, c.Kp, c.Kv, c.null_space, c.max_condition_number,
                                   c.position_error, nw.quaternion_input)
        self._net = network
        self._h = float(period)
        self._K1 = np.asarray(c.K1, dtype=float)
        self._bound = c.robust_bound
        self._eps = float(robust_epsilon if robust_epsilon is not None else c.robust_epsilon)
        self._lower, self._upper = np.asarray(k.lower, dtype=float), np.asarray(k.upper, dtype=float)
        self._gain_b = np.asarray(k.gain, dtype=float) if k.adapt else np.zeros(4)
        self._composite = k.composite_gain
        self._network_on = nw.enabled
        self._gain_w, self._Wm = nw.gain, nw.weight_bound
        # What the compiled update needs, grouped as its arguments.
        self._loop_constants = self._loop.kernel_constants
        self._network_constants = network.kernel_constants
        self._torque_constants = (self._K1, float(self._bound), self._eps)
        self._estimator_constants = (self._gain_b, float(self._composite), self._lower, self._upper)
        self._weight_constants = (bool(self._network_on), float(self._gain_w), float(self._Wm))
        l, n = network.num_nodes, 6
        self._l, self._n = l, n
        self._state = self.DeclareVectorInputPort("plant_state", 2 * n)
        self._pose = self.DeclareVectorInputPort("pose", 7)
        self._reference = self.DeclareVectorInputPort("reference", REFERENCE_SIZE)
        self._tau_group = self.DeclareDiscreteState(n)
        self._phi_group = self.DeclareDiscreteState(BasicVector(np.asarray(k.initial_estimate, dtype=float)))
        w0 = np.full(l * n, nw.initial_weight if nw.enabled else 0.0)
        self._W_group = self.DeclareDiscreteState(BasicVector(w0))
        self._log_group = self.DeclareDiscreteState(6 + 4 + 6 + 6)  # e1, eq, e2, thd_d at the sample
        self.DeclarePeriodicDiscreteUpdateEvent(self._h, 0.0, self._update)
        self.DeclareStateOutputPort("tau", self._tau_group)
        self.DeclareStateOutputPort("phi_hat", self._phi_group)
        self.DeclareVectorOutputPort("Lw", 1, self._calc_Lw, prerequisites_of_calc={self.xd_ticket()})
        for name, part in (("e1", slice(0, 6)), ("eq", slice(6, 10)), ("e2", slice(10, 16)),
                           ("thd_d", slice(16, 22))):
            self.DeclareVectorOutputPort(name, part.stop - part.start, self._make_log_output(part),
                                         prerequisites_of_calc={self.xd_ticket()})

    def set_adaptive_state(self, context, phi_hat, W_hat):
        """Sets the discrete states ``phi_hat`` (m) and ``W_hat`` (l*n, row-major)."""
        context.SetDiscreteState(self._phi_group, np.asarray(phi_hat, dtype=float))
        context.SetDiscreteState(self._W_group, np.asarray(W_hat, dtype=float).ravel())

    def _make_log_output(self, part):
        def calc(context, output):
            output.SetFromVector(context.get_discrete_state(self._log_group).get_value()[part])
        return calc

    def _calc_Lw(self, context, output):
        W = context.get_discrete_state(self._W_group).get_value()
        output.SetAtIndex(0, W @ W / self._gain_w)

    def _update(self, context, discrete_state):
        tau, phi_next, W_next, log = sampled_update(
            self._state.Eval(context), self._pose.Eval(context), self._reference.Eval(context),
            context.get_discrete_state(self._phi_group).CopyToVector(),
            context.get_discrete_state(self._W_group).CopyToVector().reshape(self._l, self._n),
            self._loop_constants, self._network_constants, self._torque_constants,
            self._estimator_constants, self._weight_constants, self._h)
        discrete_state.get_mutable_vector(self._tau_group).SetFromVector(tau)
        discrete_state.get_mutable_vector(self._phi_group).SetFromVector(phi_next)
        discrete_state.get_mutable_vector(self._W_group).SetFromVector(W_next.ravel())
        discrete_state.get_mutable_vector(self._log_group).SetFromVector(log)
