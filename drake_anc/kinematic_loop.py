"""Backstepping step 1: task-space errors and the joint-velocity command."""

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem, ValueProducer

from . import kernels
from .trajectory import REFERENCE_SIZE

# Layout of the cached result vector (kernels.E1 ...); then regression_term and
# prediction_term, p entries each: see KinematicLoop.regression_slice / prediction_slice.
_E1, _EQ, _THD_D, _E2, _Z1, _COND = (slice(*part) for part in (kernels.E1, kernels.EQ, kernels.THD_D,
                                                                kernels.E2, kernels.Z1, kernels.COND))


def _f64(a):
    return np.ascontiguousarray(a, dtype=np.float64)


class KinematicLoop(LeafSystem):
    """Errors and the virtual control ``thd_d`` of eq. (15), from measurements
    and the *estimated* kinematics ``J_hat = J(theta, phi_hat)``.

    Inputs: ``plant_state`` ([theta; thd], 2n), the measured ``pose`` =
    ``[p; q]`` (7, the sensor's), ``phi_hat``, and the trajectory's
    ``reference`` = ``[pd; pd_dot; pd_ddot; qd; wd; wd_dot]`` (19).

    Outputs (direct feedthrough, no state):
      - ``e1`` = [ep; ev] with ``ep = pd - p`` (eq. 9 with erratum E1) and
        ``eq = [eo, ev] = quat(Rd^T R)``, ``eo >= 0`` (E9);
      - ``eq`` (4), the orientation error quaternion;
      - ``thd_d`` (n), eq. (15):
        ``-(Lambda J_hat)^+ [pd_dot + Kp ep; -Rd^T wd + Kv ev] + (I - (Lambda J_hat)^+ Lambda J_hat) lam``;
      - ``e2 = thd - thd_d`` (n);
      - ``Z1`` = [e1, e2, pd, pd_dot, pd_ddot, q, wd, wd_dot] (31), eq. (20);
      - ``regression_term`` = ``Y_J(theta, thd_d)^T Lambda^T e1 = -Y_p^T ep``
        (p), what law (25) integrates (errata E7, E10);
      - ``prediction_term`` = ``F(theta)^T (F(theta) phi_hat - p)`` (p), the
        gradient of the position prediction error (composite adaptation);
      - ``jacobian_condition``: condition number of ``Lambda J_hat``.  Above
        ``max_condition_number`` the pseudo-inverse is replaced by a damped
        least-squares inverse whose damping grows continuously from zero (E14).

    Args:
        kinematics: the controller's model (``DhKinematics``).
        position_error: "pd_minus_p" (correct) or "p_minus_pd" (eq. 9 as printed).
        quaternion_input: "measured" (q, sign in the hemisphere of qd) or
            "desired" (qd) for the q block of Z1 (E13).
    """

    def __init__(self, kinematics, Kp, Kv, null_space, max_condition_number=1e3,
                 position_error="pd_minus_p", quaternion_input="measured"):
        super().__init__()
        n = kinematics.n
        if n != 6:
            raise ValueError(f"KinematicLoop needs a 6-joint arm (6-D task), got {n} joints")
        self._kin = kinematics
        self._Kp = np.asarray(Kp, dtype=float)
        self._Kv = np.asarray(Kv, dtype=float)
        self._lam = np.asarray(null_space, dtype=float)
        self._use_null_space = bool(np.any(self._lam))
        self._max_cond = float(max_condition_number)
        self._sign = {"pd_minus_p": 1.0, "p_minus_pd": -1.0}[position_error]
        self._measured_q = {"measured": True, "desired": False}[quaternion_input]

        self._state = self.DeclareVectorInputPort("plant_state", 2 * n)
        self._pose = self.DeclareVectorInputPort("pose", 7)
        self._phi_hat = self.DeclareVectorInputPort("phi_hat", kinematics.num_parameters)
        self._reference = self.DeclareVectorInputPort("reference", REFERENCE_SIZE)

        m = kinematics.num_parameters
        self._size = kernels.TERMS + 2 * m
        self.kernel_constants = (
            *kinematics.kernel_constants(), self._Kp, self._Kv, self._lam, self._use_null_space,
            self._max_cond, self._sign, self._measured_q)
        t = kernels.TERMS
        self.regression_slice, self.prediction_slice = slice(t, t + m), slice(t + m, t + 2 * m)
        self._cache = self.DeclareCacheEntry(
            "kinematic loop", ValueProducer(allocate=AbstractValue.Make(np.zeros(self._size)).Clone,
                                            calc=self._calc_all),
            prerequisites_of_calc={self.all_input_ports_ticket()})
        deps = {self._cache.ticket()}
        for name, size, part in (("e1", 6, _E1), ("eq", 4, _EQ), ("thd_d", n, _THD_D),
                                 ("e2", n, _E2), ("Z1", 31, _Z1), ("jacobian_condition", 1, _COND),
                                 ("regression_term", m, self.regression_slice),
                                 ("prediction_term", m, self.prediction_slice)):
            self.DeclareVectorOutputPort(name, size, self._make_output(part), prerequisites_of_calc=deps)

    def _make_output(self, part):
        def calc(context, output):
            output.SetFromVector(self._cache.Eval(context)[part])
        return calc

    def compute(self, x, p, q, phi_hat, pd, pd_dot, pd_ddot, qd, wd, wd_dot):
        """The loop as a plain function; returns the vector of the cache."""
        return self.compute_stacked(x, np.concatenate([p, q]), phi_hat,
                                    np.concatenate([pd, pd_dot, pd_ddot, qd, wd, wd_dot]))

    def compute_stacked(self, x, pose, phi_hat, reference):
        """``compute`` on the stacked inputs, one compiled call
        (``kernels.kinematic_loop``)."""
        return kernels.kinematic_loop(_f64(x), _f64(pose), _f64(phi_hat), _f64(reference),
                                      *self.kernel_constants)

    def _calc_all(self, context, value):
        # Eval returns contiguous float64 arrays: straight to the kernel.
        value.set_value(kernels.kinematic_loop(self._state.Eval(context), self._pose.Eval(context),
                                               self._phi_hat.Eval(context), self._reference.Eval(context),
                                               *self.kernel_constants))
