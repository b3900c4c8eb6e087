"""The joint configurations the scenario's path takes the arm through (a
kinematic pass: the path tracked exactly, the null space drifting as law
(15)'s secondary objective drives it), and the sampling rule's ``h lambda``
along them (docs/sampling.md, "Along the path")."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.common.eigen_geometry import Quaternion
from pydrake.math import RotationMatrix

from .sampling import _h_lambda, robust_slope

#: The pass's step (s): the path's configurations every 10 ms.
PATH_STEP = 0.01
#: The rate (1/s) at which the pass closes its own pose error (it starts on the path).
TRACKING_RATE = 10.0


@dataclass(frozen=True)
class PathStiffness:
    """``h lambda_max(M(q)^-1 (K1 + slope))`` along the path: its largest
    value ``h_lambda`` and when (``time``, s), at the configuration ``q``."""

    h_lambda: float
    time: float
    q: np.ndarray


def joint_path(robot, path, duration: float, null_space_gain: float, step: float = PATH_STEP):
    """``(times, q)``: the arm's joint angles every ``step`` s over
    ``duration`` as it follows ``path`` (a ``TaskPath``, in the world frame)
    from ``robot.initial_positions``, on the true kinematics:
    ``qdot = J^+ [pd_dot + k e_p; wd + k e_o] + (I - J^+ J) lambda(q)``,
    ``lambda`` the joint-centring rate of (15) (arms of more than six joints,
    ``null_space_gain > 0``); Euler steps.  What the controller's joint motion
    tends to, not what it is: its tracking error and estimated kinematics
    are left out."""
    chain = robot.true_chain()
    n = robot.n
    centre, half = robot.joint_centre()
    use_null = n > 6 and null_space_gain > 0.0
    times = np.arange(0.0, float(duration) + 0.5 * step, step)
    q = np.asarray(robot.initial_positions, dtype=float).copy()
    out = np.empty((times.size, n))
    no_parameters = np.zeros(0)
    for i, t in enumerate(times):
        out[i] = q
        pd, pd_dot, _ = path.position(t)
        qd, wd, _ = path.orientation(t)
        pose = chain.pose(q)
        R = RotationMatrix(Quaternion(pose[3:] / np.linalg.norm(pose[3:])))
        Rd = RotationMatrix(Quaternion(np.asarray(qd, dtype=float) / np.linalg.norm(qd)))
        angle_axis = Rd.multiply(R.inverse()).ToAngleAxis()
        e_o = angle_axis.angle() * angle_axis.axis()
        J = chain.jacobian(q, no_parameters)  # [Jp; Jw], world frame
        J_pinv = np.linalg.pinv(J, rcond=1e-6)
        task = np.concatenate([np.asarray(pd_dot) + TRACKING_RATE * (np.asarray(pd) - pose[:3]),
                               np.asarray(wd) + TRACKING_RATE * e_o])
        qdot = J_pinv @ task
        if use_null:
            rate = -null_space_gain * (q - centre) / half ** 2
            qdot += rate - J_pinv @ (J @ rate)
        q = q + step * qdot
    return times, out


def path_stiffness(robot, path, duration: float, K1, bound, epsilon: float, period: float,
                   null_space_gain: float, step: float = PATH_STEP) -> PathStiffness:
    """The sampling rule's number along :func:`joint_path`: the design
    model's ``h lambda_max(M(q)^-1 (K1 + slope))`` at every configuration,
    ``slope = 2 ku dM1^2 / epsilon`` (``epsilon``: the rate-aware term's
    effective ``eps1``, as at the start), its largest value and where."""
    times, qs = joint_path(robot, path, duration, null_space_gain, step)
    K1 = np.asarray(K1, dtype=float)
    with np.errstate(over="ignore", divide="ignore"):
        slope = robust_slope(np.asarray(bound, dtype=float), epsilon)
    values = np.array([_h_lambda(M, K1, slope, period) for M in robot.mass_matrices(qs)])
    i = int(np.argmax(values))
    return PathStiffness(h_lambda=float(values[i]), time=float(times[i]), q=qs[i].copy())


__all__ = ["PATH_STEP", "PathStiffness", "joint_path", "path_stiffness"]
