"""Desired task-space motion: ``pd, pd_dot, pd_ddot, qd, wd, wd_dot``."""

import numpy as np
from pydrake.common.eigen_geometry import AngleAxis, Quaternion
from pydrake.systems.framework import LeafSystem

from .kernels import jit

#: The trajectory's signals, in the order of the stacked ``reference`` port.
REFERENCE_LAYOUT = (("pd", 3), ("pd_dot", 3), ("pd_ddot", 3), ("qd", 4), ("wd", 3), ("wd_dot", 3))
REFERENCE_SIZE = sum(size for _, size in REFERENCE_LAYOUT)  # 19


@jit
def ramped_sine(t, amplitude, w, c):
    """``A sin(w t) (1 - exp(-c t^3))`` and its first two time derivatives
    (element-wise for array ``A``, ``w``)."""
    s, co = np.sin(w * t), np.cos(w * t)
    e = np.exp(-c * t ** 3)
    g = 1.0 - e
    g1 = 3.0 * c * t ** 2 * e
    g2 = (6.0 * c * t - 9.0 * c * c * t ** 4) * e
    f = s * g
    f1 = w * co * g + s * g1
    f2 = -w * w * s * g + 2.0 * w * co * g1 + s * g2
    return amplitude * f, amplitude * f1, amplitude * f2


class SectionVPath:
    """Eq. of Section V: ``pd(t) = A sin(w t) (1 - exp(-c t^3)) + p0`` with its
    exact first and second derivatives; ``w`` may differ per axis
    (``frequency * multiplier``)."""

    def __init__(self, center, amplitude, frequency, ramp_rate, multiplier=(1.0, 1.0, 1.0)):
        self.center = np.asarray(center, dtype=float)
        self.amplitude = np.asarray(amplitude, dtype=float)
        self.w = float(frequency) * np.asarray(multiplier, dtype=float)
        self.c = float(ramp_rate)

    def __call__(self, t):
        f, f1, f2 = ramped_sine(t, self.amplitude, self.w, self.c)
        return self.center + f, f1, f2


class ConstantOrientation:
    """``qd`` constant, ``wd = wd_dot = 0``."""

    def __init__(self, wxyz):
        self.q = np.asarray(wxyz, dtype=float)

    def __call__(self, t):
        return self.q, np.zeros(3), np.zeros(3)


class RockingOrientation:
    """``Rd(t) = Rot(u, angle(t)) Rd0``, ``angle(t) = A sin(w t) (1 - exp(-c t^3))``
    about a fixed world axis ``u``, so ``wd = u angle_dot`` and
    ``wd_dot = u angle_ddot`` exactly (and ``qd_dot = 1/2 B(qd) wd``, E4)."""

    def __init__(self, wxyz0, axis, amplitude, frequency, ramp_rate):
        self.q0 = Quaternion(np.asarray(wxyz0, dtype=float))
        self.u = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
        self.A, self.w, self.c = float(amplitude), float(frequency), float(ramp_rate)

    def __call__(self, t):
        a, a1, a2 = ramped_sine(t, self.A, self.w, self.c)
        q = AngleAxis(a, self.u).quaternion().multiply(self.q0).wxyz()
        return q / np.linalg.norm(q), self.u * a1, self.u * a2


class TaskSpaceTrajectory(LeafSystem):
    """Source of the desired end-effector motion in the task frame.

    Output ports: ``pd``, ``pd_dot``, ``pd_ddot`` (3 each), ``qd`` (4, wxyz),
    ``wd``, ``wd_dot`` (3 each, world frame), and ``reference``, the six
    stacked in that order (19; one port for a controller to read instead of
    six).  All depend on time only."""

    def __init__(self, position_path, orientation_path):
        super().__init__()
        self._position = position_path
        self._orientation = orientation_path
        # All six signals are evaluated once per time, into the (cached)
        # ``reference`` port; the named ports are slices of it.
        deps = {self.time_ticket()}
        self._reference = self.DeclareVectorOutputPort("reference", REFERENCE_SIZE, self._calc_reference,
                                                       prerequisites_of_calc=deps)
        start = 0
        for name, size in REFERENCE_LAYOUT:
            self.DeclareVectorOutputPort(name, size, self._make_calc(slice(start, start + size)),
                                         prerequisites_of_calc=deps)
            start += size

    def _calc_reference(self, context, output):
        output.SetFromVector(np.concatenate(self.evaluate(context.get_time())))

    def _make_calc(self, part):
        def calc(context, output):
            output.SetFromVector(self._reference.Eval(context)[part])
        return calc

    def evaluate(self, t):
        """All six signals at time ``t`` (for metrics and plots)."""
        return (*self._position(t), *self._orientation(t))


def trajectory_from_config(cfg) -> TaskSpaceTrajectory:
    if cfg.kind != "section_v":
        raise ValueError(f"trajectory.kind {cfg.kind!r} is not known")
    position = SectionVPath(cfg.center, cfg.amplitude, cfg.frequency, cfg.ramp_rate,
                            cfg.frequency_multiplier)
    if cfg.orientation_motion == "rocking":
        orientation = RockingOrientation(cfg.orientation_wxyz, cfg.rocking_axis, cfg.rocking_amplitude,
                                         cfg.rocking_frequency, cfg.ramp_rate)
    else:
        orientation = ConstantOrientation(cfg.orientation_wxyz)
    return TaskSpaceTrajectory(position, orientation)
