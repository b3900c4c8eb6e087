"""The controller side's start-up checks (docs/hardware.md, "The
controller side"): what the first status and pose must be for the controller to
start, afresh or from a checkpoint.  Each check returns None to go on, or
the one line saying why the controller refuses."""

from __future__ import annotations

import math
from typing import Optional

import numpy as np
from pydrake.common.eigen_geometry import Quaternion
from pydrake.math import RigidTransform

from .messages import on_grid


def pose_to_transform(pose) -> RigidTransform:
    """``[p; q_wxyz]`` as a ``RigidTransform`` (the quaternion normalized)."""
    q = np.asarray(pose[3:], dtype=float)
    return RigidTransform(Quaternion(q / np.linalg.norm(q)), np.asarray(pose[:3], dtype=float))


def transform_to_pose(X) -> np.ndarray:
    """``[p; q_wxyz]`` of a ``RigidTransform``, ``w >= 0``."""
    q = X.rotation().ToQuaternion().wxyz()
    return np.concatenate([X.translation(), q if q[0] >= 0 else -q])


def rotation_angle(q1, q2) -> float:
    """Angle (rad) between two unit quaternions."""
    d = abs(float(np.dot(q1, q2)) / (np.linalg.norm(q1) * np.linalg.norm(q2)))
    return 2.0 * float(np.arccos(min(1.0, d)))


def off_grid_message(utime: int, period: float) -> str:
    return (f"status utime {utime} is not on the {period * 1e6:g} us grid of the controller's {1 / period:g} Hz: "
            f"the robot runs at another rate")


def check_first_status(status, pose, num_joints: int, period: float) -> Optional[str]:
    """The arm's joint count, finite values, a stamp on the controller's grid."""
    if status.num_joints != num_joints:
        return f"the status has {status.num_joints} joints, the scenario's arm {num_joints}"
    if not (np.all(np.isfinite(status.joint_state)) and np.all(np.isfinite(pose))):
        return "the first status or pose holds NaN or infinite values"
    if not on_grid(status.utime, period):
        return off_grid_message(status.utime, period)
    return None


def check_fresh_start(status, pose, robot, config) -> Optional[str]:
    """The joints within ``config.joint_tolerance`` of the scenario's
    ``initial_positions``, the measured pose within ``pose_tolerance`` /
    ``orientation_tolerance`` of the start pose (the scenario's model file
    at ``initial_positions``: a configuration check, which never enters the
    control law)."""
    dq = float(np.max(np.abs(status.position - robot.initial_positions)))
    if dq > config.joint_tolerance:
        return (f"the joints are {dq:.3g} rad from the scenario's initial_positions "
                f"(joint_tolerance {config.joint_tolerance})")
    expected = transform_to_pose(robot.start_pose())
    dp = float(np.linalg.norm(pose[:3] - expected[:3]))
    da = rotation_angle(pose[3:], expected[3:])
    if dp > config.pose_tolerance or da > config.orientation_tolerance:
        return (f"the measured pose is {dp * 1e3:.1f} mm and {da:.3g} rad from the scenario's start pose "
                f"(tolerances {config.pose_tolerance * 1e3:g} mm, {config.orientation_tolerance} rad)")
    return None


def check_resume(status, pose, checkpoint, config) -> Optional[str]:
    """The robot's clock past the checkpoint's (else the robot restarted),
    the measured position within ``config.resume_tolerance`` of the
    checkpoint's last one."""
    if status.utime <= int(checkpoint["utime"]):
        return (f"the robot's clock ({status.utime} us) is not past the checkpoint's "
                f"({int(checkpoint['utime'])} us): the robot restarted; pass --fresh")
    return check_resume_position(pose, checkpoint, config)


def check_resume_position(pose, checkpoint, config) -> Optional[str]:
    """The measured position within ``config.resume_tolerance`` of the
    checkpoint's last one (either protocol)."""
    dp = float(np.linalg.norm(pose[:3] - checkpoint["last_pose"][:3]))
    if dp > config.resume_tolerance:
        return (f"the measured position is {dp * 1e3:.1f} mm from the checkpoint's last one "
                f"(resume_tolerance {config.resume_tolerance * 1e3:g} mm)")
    return None


class StatusSpacing:
    """Catches a robot at a sub-multiple of the controller's rate (a 500 Hz
    robot's stamps are on a 1 kHz controller's grid, every second sample)
    from the first ``intervals`` gaps between statuses answered, in
    controller periods: their greatest common divisor ``m >= 2`` means the
    robot runs at the controller's rate over ``m`` (a lost status makes a
    gap of ``2 m``, not another rate).  A divisor of 1 settles it: the same
    rate, the larger gaps lost statuses."""

    def __init__(self, period: float, intervals: int = 5):
        self.period = float(period)
        self.intervals = int(intervals)
        self.gaps = []
        self.settled = False

    def observe(self, gap: int) -> Optional[str]:
        """One gap (> 0); the one line of the refusal, or None."""
        if self.settled:
            return None
        self.gaps.append(int(gap))
        m = math.gcd(*self.gaps)
        if m < 2:
            self.settled = True
            return None
        if len(self.gaps) < self.intervals:
            return None
        self.settled = True
        return (f"the statuses come every {m} periods of the controller ({m * self.period * 1e6:g} us): the robot "
                f"runs at {1 / (m * self.period):g} Hz, the controller at {1 / self.period:g} Hz (give both sides "
                f"the same --rate)")
