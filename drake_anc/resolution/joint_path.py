"""The sampling rule's ``h lambda`` along the joint configurations the
scenario's path takes the arm through (``gains.path_configurations``: the
controller's own kinematic loop on exact kinematics; docs/sampling.md,
"Along the path")."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .gains import path_configurations
from .sampling import _h_lambda, robust_slope

#: The configurations every 10 ms.
PATH_STEP = 0.01


@dataclass(frozen=True)
class PathStiffness:
    """``h lambda_max(M(q)^-1 (K1 + slope))`` along the path: its largest
    value ``h_lambda`` and when (``time``, s), at the configuration ``q``."""

    h_lambda: float
    time: float
    q: np.ndarray


def design_path(robot, path, duration: float, controller, step: float = PATH_STEP):
    """The design path's configurations every ``step`` s over ``duration``
    (:func:`~.gains.path_configurations` of ``path``, anything with
    ``evaluate(t)`` such as ``resolved.path``, with ``controller``'s ``Kp``,
    ``Kv``, null-space gain and condition limit): a ``PathSamples``."""
    return path_configurations(robot, path, duration, Kp=controller.Kp, Kv=controller.Kv,
                               null_space_gain=controller.null_space_gain,
                               max_condition_number=controller.max_condition_number, step=step,
                               samples=int(math.floor(float(duration) / step + 1e-9)) + 1)


def path_stiffness(robot, samples, K1, bound, epsilon: float, period: float) -> PathStiffness:
    """The sampling rule's number at the configurations of ``samples``
    (:func:`design_path`): the design model's ``h lambda_max(M(q)^-1 (K1 +
    slope))``, ``slope = 2 ku dM1^2 / epsilon`` for ``bound`` (``epsilon``:
    the rate-aware term's effective ``eps1``, as at the start); its largest
    value and where."""
    K1 = np.asarray(K1, dtype=float)
    with np.errstate(over="ignore", divide="ignore"):
        slope = robust_slope(np.asarray(bound, dtype=float), epsilon)
    values = np.array([_h_lambda(M, K1, slope, period) for M in robot.mass_matrices(samples.positions)])
    i = int(np.argmax(values))
    return PathStiffness(h_lambda=float(values[i]), time=float(samples.times[i]), q=samples.positions[i].copy())


__all__ = ["PATH_STEP", "PathStiffness", "design_path", "path_stiffness"]
