"""The wire format between the robot side and the controller side: the
channels (:class:`Channels`: ``<prefix>_STATUS``, ``_MEASURED_POSE``,
``_COMMAND``, and with a motion capture ``_GROUND_TRUTH_POSE``,
``_MOCAP_POSE``), all Drake lcmtypes; the conventions' constants and stamps
(the ``robot_mode`` values, :func:`stamp`, :func:`sample_index`); strict
encoders and decoders (:func:`decode_status`, :func:`decode_command`,
:func:`decode_pose`, raising only :class:`MessageError`); and the robot's
command validation (:func:`check_command`).

See docs/hardware.md, "Messages" (the channels and their conventions)."""

from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np
from drake import lcmt_panda_command, lcmt_panda_status, lcmt_scope

#: ``lcmt_panda_status.CONTROL_MODE_TORQUE``.
CONTROL_MODE_TORQUE = lcmt_panda_status.CONTROL_MODE_TORQUE
#: ``lcmt_panda_status.robot_mode`` values the robot side writes (module docstring).
ROBOT_MODE_OTHER = lcmt_panda_status.kOther
ROBOT_MODE_IDLE = lcmt_panda_status.kIdle
ROBOT_MODE_MOVE = lcmt_panda_status.kMove
ROBOT_MODE_BRAKING = lcmt_panda_status.kReflex
ROBOT_MODE_ENDED = lcmt_panda_status.kUserStopped


def fingerprint(lcmtype) -> bytes:
    """The 8 bytes every encoded ``lcmtype`` message begins with: LCM's
    hash of the type, packed (the generated code's own, which caches it)."""
    return lcmtype._get_packed_fingerprint()


_FP_COMMAND = fingerprint(lcmt_panda_command)
_FP_STATUS = fingerprint(lcmt_panda_status)
_FP_SCOPE = fingerprint(lcmt_scope)

#: Why the robot side refuses a command, in the order they are checked.
REJECT_REASONS = ("undecodable", "wrong_mode", "wrong_size", "non_finite", "over_limit", "future", "duplicate",
                  "out_of_order")


@dataclass(frozen=True)
class Channels:
    """The channel names (module docstring)."""

    status: str = "PANDA_STATUS"
    command: str = "PANDA_COMMAND"
    pose: str = "PANDA_MEASURED_POSE"
    ground_truth: str = "PANDA_GROUND_TRUTH_POSE"
    mocap: str = "PANDA_MOCAP_POSE"
    target: str = "PANDA_TARGET"  # a !Streamed trajectory's targets (hardware.target_stream)

    @classmethod
    def with_prefix(cls, prefix: str) -> "Channels":
        return cls(status=f"{prefix}_STATUS", command=f"{prefix}_COMMAND", pose=f"{prefix}_MEASURED_POSE",
                   ground_truth=f"{prefix}_GROUND_TRUTH_POSE", mocap=f"{prefix}_MOCAP_POSE",
                   target=f"{prefix}_TARGET")


class MessageError(ValueError):
    """A message that cannot be used; ``reason`` is one of :data:`REJECT_REASONS`
    (or ``"undecodable"`` for the status and pose decoders)."""

    def __init__(self, reason: str, detail: str):
        super().__init__(f"{reason}: {detail}")
        self.reason = reason
        self.detail = detail


def stamp(t: float) -> int:
    """The ``utime`` of simulated time ``t`` as Drake writes it
    (``static_cast<int64_t>(t * 1e6)``: truncation)."""
    return int(t * 1e6)


def sample_index(utime: int, period: float) -> int:
    """The index ``k`` of the sample at ``k * period`` that ``utime`` stamps
    (``utime`` is the truncated microsecond, so at most 1 us early)."""
    return int(round(utime * 1e-6 / period))


def on_grid(utime: int, period: float) -> bool:
    """Whether ``utime`` stamps a sample of ``period`` (within the 1 us of
    :func:`stamp`'s truncation)."""
    return abs(utime - sample_index(utime, period) * period * 1e6) <= 1.0 + 1e-6


# ---------------------------------------------------------------- command

def encode_command(utime: int, torque) -> bytes:
    """An ``lcmt_panda_command`` in torque mode (module docstring)."""
    tau = np.ascontiguousarray(torque, dtype=">f8")
    n = tau.size
    return b"".join((_FP_COMMAND, struct.pack(">qiii", int(utime), 0, 0, n), tau.tobytes(),
                     struct.pack(">b", CONTROL_MODE_TORQUE)))


def decode_command(data: bytes):
    """``(utime, joint_torque, control_mode_expected)`` of an
    ``lcmt_panda_command``; raises :class:`MessageError` ("undecodable") for
    anything that is not exactly one such message."""
    data = bytes(data)
    size = len(data)
    if size < 8 + 8 + 4 + 4 + 4 + 1:
        raise MessageError("undecodable", f"{size} bytes is too short for an lcmt_panda_command")
    if data[:8] != _FP_COMMAND:
        raise MessageError("undecodable", "not an lcmt_panda_command (fingerprint)")
    utime, = struct.unpack_from(">q", data, 8)
    offset = 16
    arrays = []
    for name in ("joint_position", "joint_velocity", "joint_torque"):
        if offset + 4 > size:
            raise MessageError("undecodable", f"truncated before num_{name}")
        count, = struct.unpack_from(">i", data, offset)
        offset += 4
        if count < 0 or offset + 8 * count > size:
            raise MessageError("undecodable", f"num_{name} = {count} does not fit the {size} bytes")
        arrays.append((offset, count))
        offset += 8 * count
    if offset + 1 != size:
        raise MessageError("undecodable", f"{size - offset - 1:+d} bytes after the last field")
    mode = struct.unpack_from(">b", data, offset)[0]
    start, count = arrays[2]
    torque = np.frombuffer(data, dtype=">f8", count=count, offset=start).astype(float)
    return utime, torque, mode


def check_command(data: bytes, num_joints: int, newest_utime: int, now_utime: int, torque_limit=None):
    """Validates a command for the robot side.

    ``newest_utime``: the newest valid command's ``utime`` so far (-1: none);
    ``now_utime``: the newest status the robot has published;
    ``torque_limit``: the largest ``|torque|`` per joint (None: no limit).
    Returns ``(reason, utime, torque)``: ``reason`` is None for a usable
    command, else one of :data:`REJECT_REASONS` (``torque`` is then None):

    undecodable   not exactly one ``lcmt_panda_command``
    wrong_mode    ``control_mode_expected`` is not torque
    wrong_size    ``num_joint_torque`` is not the arm's joint count
    non_finite    a NaN or infinite torque
    over_limit    a torque beyond ``torque_limit`` (absurd: the robot side
                  sets it to a multiple of the model file's effort limits)
    future        ``utime`` newer than any status published (a controller of
                  another run, or a forged stamp)
    duplicate     ``utime`` equal to the newest valid command's
    out_of_order  ``utime`` older than the newest valid command's (stale)
    """
    try:
        utime, torque, mode = decode_command(data)
    except MessageError as e:
        return e.reason, None, None
    if mode != CONTROL_MODE_TORQUE:
        return "wrong_mode", utime, None
    if torque.size != num_joints:
        return "wrong_size", utime, None
    if not np.all(np.isfinite(torque)):
        return "non_finite", utime, None
    if torque_limit is not None and np.any(np.abs(torque) > torque_limit):
        return "over_limit", utime, None
    if utime > now_utime:
        return "future", utime, None
    if utime == newest_utime:
        return "duplicate", utime, None
    if utime < newest_utime:
        return "out_of_order", utime, None
    return None, utime, torque


def peek_utime(data: bytes):
    """The ``utime`` field of an LCM message of any of the three types (the
    8 bytes after the fingerprint), or None; no validation."""
    if len(data) < 16:
        return None
    return struct.unpack_from(">q", data, 8)[0]


# ---------------------------------------------------------------- status

class JointStatus:
    """The joints of a status with ``position`` and ``velocity`` (either protocol's)."""

    @property
    def num_joints(self) -> int:
        return self.position.size

    @property
    def joint_state(self) -> np.ndarray:
        return np.concatenate([self.position, self.velocity])


@dataclass
class Status(JointStatus):
    """What the controller uses of an ``lcmt_panda_status``."""

    utime: int
    position: np.ndarray
    velocity: np.ndarray
    torque_commanded: np.ndarray
    torque_measured: np.ndarray
    robot_mode: int = ROBOT_MODE_OTHER

    @property
    def braking(self) -> bool:
        """The robot braked over the step that ended at this status: the
        controller's commands were not applied."""
        return self.robot_mode == ROBOT_MODE_BRAKING

    @property
    def ended(self) -> bool:
        """The robot's last status: its run is over (module docstring)."""
        return self.robot_mode == ROBOT_MODE_ENDED


def status_size(num_joints: int) -> int:
    """Bytes of an encoded ``lcmt_panda_status`` of ``num_joints``."""
    return 8 + 8 + 4 + 8 * 8 * num_joints + 8 + 1 + 8 + 1


def decode_status(data: bytes) -> Status:
    """An ``lcmt_panda_status``; raises :class:`MessageError`."""
    data = bytes(data)
    size = len(data)
    if size < 20 or data[:8] != _FP_STATUS:
        raise MessageError("undecodable", "not an lcmt_panda_status")
    utime, n = struct.unpack_from(">qi", data, 8)
    if n < 0 or size != status_size(n):
        raise MessageError("undecodable", f"num_joints = {n} does not match the {size} bytes")
    arrays = np.frombuffer(data, dtype=">f8", count=8 * n, offset=20).astype(float).reshape(8, n)
    # Field order: joint_position, _desired, joint_velocity, _desired,
    # joint_acceleration_desired, joint_torque, joint_torque_desired, joint_torque_external;
    # then control_command_success_rate (double), robot_mode (int8), robot_utime, control_mode.
    robot_mode, = struct.unpack_from(">b", data, 20 + 64 * n + 8)
    return Status(utime=utime, position=arrays[0], velocity=arrays[2], torque_commanded=arrays[6],
                  torque_measured=arrays[5], robot_mode=robot_mode)


def encode_status(utime: int, position, velocity, torque_commanded=None, torque_measured=None,
                  robot_mode: int = ROBOT_MODE_OTHER) -> bytes:
    """An ``lcmt_panda_status``: the fields Drake's ``PandaStatusSender``
    fills (``joint_torque_desired`` = ``torque_commanded``, ``joint_torque``
    = ``torque_measured``; the desired positions, velocities, accelerations
    and the external torque zero), and ``robot_mode``; equal to the
    generated ``encode`` (tests) and a few times faster (the robot side
    sends one every period)."""
    q = np.asarray(position, dtype=float)
    n = q.size
    zero = np.zeros(n)
    # The field order of decode_status, then control_command_success_rate,
    # robot_mode, robot_utime, control_mode.
    arrays = np.concatenate((q, zero, velocity, zero, zero, zero if torque_measured is None else torque_measured,
                             zero if torque_commanded is None else torque_commanded, zero)).astype(">f8")
    return b"".join((_FP_STATUS, struct.pack(">qi", int(utime), n), arrays.tobytes(),
                     struct.pack(">dbqb", 0.0, int(robot_mode), 0, 0)))


# ---------------------------------------------------------------- pose

def decode_pose(data: bytes):
    """``(utime, [p; q_wxyz])`` of the pose's ``lcmt_scope``; raises
    :class:`MessageError` unless it holds exactly 7 finite values."""
    data = bytes(data)
    size = len(data)
    if size < 20 or data[:8] != _FP_SCOPE:
        raise MessageError("undecodable", "not an lcmt_scope")
    utime, count = struct.unpack_from(">qi", data, 8)
    if count != 7 or size != 20 + 8 * count:
        raise MessageError("undecodable", f"a pose has 7 values, this lcmt_scope {count} in {size} bytes")
    return utime, np.frombuffer(data, dtype=">f8", count=7, offset=20).astype(float)


def encode_pose(utime: int, pose) -> bytes:
    msg = lcmt_scope()
    msg.utime = int(utime)
    msg.size = 7
    msg.value = list(np.asarray(pose, dtype=float))
    return msg.encode()
