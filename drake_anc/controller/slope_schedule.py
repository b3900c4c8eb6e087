"""The sampling rule held along the run: the robust slope of the fixed-rate
controller capped at each sample from the design model's ``M(theta)``, and,
when asked, ``K1``'s stiffest modes (``docs/sampling.md``)."""

import math

import numpy as np

from ..resolution.sampling import robust_slope


class ScheduledRobustSlope:
    """The sampling rule held at every sample, not only at the start pose.

    ``M(theta)`` changes along a run: on the Panda the shoulder passes
    ``theta_2 = 0``, where joints 1 and 3 are coaxial and the differential
    mode ``theta_1 - theta_3`` moves only link 2, and ``lambda_max(M^-1 G)``
    rises from 2.8e3 to 6.9e3 1/s (``h lambda_max`` 3.5 at 2 kHz): the held
    loop of that mode is unstable and the robust term chatters at the Nyquist
    rate.  This caps the robust slope at each sample, from the design
    model's ``M(theta[k])``, so that ``h lambda_max(M^-1 (K1 + c slope))
    <= target`` with the largest ``c <= 1``: one symmetric eigenvalue
    problem, ``c = lambda_min(D^-1/2 (target/h M - K1) D^-1/2)``, ``D`` the
    diagonal of nominal slopes (as ``rate_aware_slope``, one ``c`` for all
    joints).  ``target`` is the number the load-time rule approved at the
    start pose (at least 1), so a sample is never stiffer than that: where
    ``M`` stays as at the start nothing changes.  ``epsilon(theta)`` is the
    ``eps1`` the capped slope corresponds to (``eps1 / c``).

    ``stiffness_target`` (None: off): ``K1`` itself capped per mode first,
    ``K1_eff = L U min(mu, target / h) U^T L^T`` with ``M = L L^T`` and
    ``L^-1 K1 L^-T = U mu U^T``: ``M^-1 K1_eff`` has ``K1``'s modes with
    their eigenvalues above ``target / h`` brought down to it and the others
    unchanged, symmetric positive definite (``K1`` where no mode is above):
    the light mode of joints 1 and 3 near ``theta_2 = 0``, which barely moves
    the tool, softened, the heavy modes left as fitted (docs/sampling.md,
    "Along the path").  Law (26)'s step, normalised per joint to the feedback
    gain, is then normalised to ``rho K1`` (``rho`` the largest with ``rho K1
    <= K1_eff``): its integral in the softened mode stays in proportion to
    that mode's gain.  :meth:`caps` gives ``eps1``, ``K1_eff - K1`` and ``rho``.

    The torque controller holds it as a discrete state, refreshed every
    ``refresh_every`` samples (``refresh_period``, 10 ms by default: the
    joints move by hundredths of a radian in that time, ``lambda_max`` by a
    few per cent, well inside the margin from ``target`` to 2); the eigenvalue
    problem then costs a twentieth of what it would at every 2 kHz sample."""

    def __init__(self, robot, K1, bound, epsilon, period, target, refresh_period=0.01, stiffness_target=None):
        self.period = float(period)
        self.stiffness_target = None if stiffness_target is None else float(stiffness_target)
        self.refresh_every = max(1, int(round(float(refresh_period) / self.period)))
        self._initial_positions = np.asarray(robot.initial_positions, dtype=float)
        self._plant = robot.make_plant()
        self._context = self._plant.CreateDefaultContext()
        self._K1 = np.diag(np.asarray(K1, dtype=float))
        self._epsilon = float(epsilon)
        nominal = robust_slope(np.asarray(bound, dtype=float), self._epsilon)
        self._on = bool(np.all(nominal > 0) and np.all(np.isfinite(nominal)))
        self._inv_sqrt = 1.0 / np.sqrt(nominal) if self._on else None
        self._scale = float(target) / float(period)

    def initial_epsilon(self) -> float:
        """``epsilon`` at the start pose (the state's initial value)."""
        return self.epsilon(self._initial_positions)

    def initial_stiffness(self) -> np.ndarray:
        """``[K1_eff - K1 (row-major); rho]`` at the start pose (empty when off)."""
        return self.caps(self._initial_positions)[1]

    def epsilon(self, theta) -> float:
        return self.caps(theta)[0]

    def caps(self, theta):
        """``(eps1, stiffness)`` at ``theta``: the capped slope's ``eps1`` and
        ``[K1_eff - K1 (n x n row-major); rho]`` (empty without a stiffness
        target), from one ``M(theta)``."""
        dK = np.zeros(0)
        if not self._on and self.stiffness_target is None:
            return self._epsilon, dK  # nothing to schedule
        self._plant.SetPositions(self._context, theta)
        M = self._plant.CalcMassMatrix(self._context)
        K = self._K1
        if self.stiffness_target is not None:
            K, dK, rho = capped_stiffness(M, self._K1, self.stiffness_target / self.period)
            dK = np.append(dK, rho)
        if not self._on:
            return self._epsilon, dK
        A = self._scale * M - K
        c = float(np.linalg.eigvalsh(self._inv_sqrt[:, None] * A * self._inv_sqrt[None, :])[0])
        if c >= 1.0 - 1e-9:  # within rounding of the start pose's own number: the nominal slope
            return self._epsilon, dK
        return (self._epsilon / c if c > 0.0 else math.inf), dK


def capped_stiffness(M, K, mu_max: float):
    """``(K_eff, (K_eff - K).ravel(), rho)``: ``K``'s modes (the eigenvalues
    ``mu`` of ``M^-1 K``) above ``mu_max`` brought down to it, the others
    and the mode shapes kept, and the largest ``rho <= 1`` with ``rho K <=
    K_eff`` (``K`` diagonal positive); ``K`` itself, zeros and 1 when no
    mode is above."""
    L = np.linalg.cholesky(M)
    L_inv = np.linalg.inv(L)
    mu, U = np.linalg.eigh(L_inv @ K @ L_inv.T)
    n = K.shape[0]
    if mu[-1] <= mu_max:
        return K, np.zeros(n * n), 1.0
    LU = L @ U
    K_eff = (LU * np.minimum(mu, mu_max)) @ LU.T
    K_eff = 0.5 * (K_eff + K_eff.T)
    d = 1.0 / np.sqrt(np.diag(K))
    rho = min(1.0, float(np.linalg.eigvalsh(d[:, None] * K_eff * d[None, :])[0]))
    return K_eff, (K_eff - K).ravel(), rho
