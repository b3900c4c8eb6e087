"""The streamed targets of a ``!Streamed`` trajectory over LCM: the
``<prefix>_TARGET`` channel (:func:`target_channel`, Drake's ``lcmt_scope``
of ``[p; q_wxyz]``), its strict decoder (:func:`decode_target`,
:func:`encode_target`) and the controller side's subscriber
(:class:`TargetSubscriber`: the newest target by its stamp, the trajectory
block's ``target`` input).

See docs/hardware.md, "Targets streamed live" ("The channel")."""

from __future__ import annotations

import struct

import numpy as np
from drake import lcmt_scope

from ..controller.target_filter import NO_STAMP, TARGET_SIZE, target_vector
from .messages import MessageError, fingerprint

__all__ = ["TARGET_SUFFIX", "target_channel", "encode_target", "decode_target", "TargetSubscriber",
           "target_subscriber", "RESTART", "QUATERNION_TOLERANCE"]

#: The channel's suffix: ``<prefix>_TARGET``.
TARGET_SUFFIX = "_TARGET"
#: How far a target's quaternion may be from unit norm (it is normalised).
QUATERNION_TOLERANCE = 1e-3
#: A stamp this much (s) older than the newest is a sender that restarted its clock.
RESTART = 1.0

_FP_SCOPE = fingerprint(lcmt_scope)


def target_channel(prefix: str = "PANDA") -> str:
    """The targets' channel of a channel prefix."""
    return f"{prefix}{TARGET_SUFFIX}"


def encode_target(utime: int, pose) -> bytes:
    """An ``lcmt_scope`` of the target ``pose = [p; q_wxyz]`` sent at ``utime`` (us)."""
    values = np.ascontiguousarray(pose, dtype=">f8").reshape(-1)
    if values.size != 7:
        raise ValueError(f"a target is [p; q_wxyz], 7 values, got {values.size}")
    return b"".join((_FP_SCOPE, struct.pack(">qi", int(utime), 7), values.tobytes()))


def decode_target(data: bytes):
    """``(utime, [p; q_wxyz])`` of a target, its quaternion normalised.

    Raises:
        MessageError: ``undecodable`` unless exactly one ``lcmt_scope`` of 7
            values; ``non_finite`` for a NaN or infinite value; ``bad_quaternion``
            for a quaternion more than :data:`QUATERNION_TOLERANCE` from unit
            norm; ``bad_stamp`` for a negative ``utime``."""
    data = bytes(data)
    size = len(data)
    if size < 20 or data[:8] != _FP_SCOPE:
        raise MessageError("undecodable", "not an lcmt_scope")
    utime, count = struct.unpack_from(">qi", data, 8)
    if count != 7 or size != 20 + 8 * count:
        raise MessageError("undecodable", f"a target has 7 values, this lcmt_scope {count} in {size} bytes")
    pose = np.frombuffer(data, dtype=">f8", count=7, offset=20).astype(float)
    if not np.all(np.isfinite(pose)):
        raise MessageError("non_finite", f"a target of {pose.tolist()}")
    norm = float(np.linalg.norm(pose[3:7]))
    if abs(norm - 1.0) > QUATERNION_TOLERANCE:
        raise MessageError("bad_quaternion", f"the quaternion's norm is {norm:.6g}")
    if utime < 0:
        raise MessageError("bad_stamp", f"utime {utime} is negative")
    pose[3:7] /= norm
    return utime, pose


#: What :class:`TargetSubscriber` counts.
TARGET_COUNTERS = ("received", "taken", "undecodable", "non_finite", "bad_quaternion", "bad_stamp", "stale",
                   "restarts")


class TargetSubscriber:
    """The newest target on a channel (module docstring); subscribes on
    construction, LCM's handler (whoever pumps ``lcm``) takes the messages.

    Args:
        lcm: a ``DrakeLcm`` (or anything with ``Subscribe(channel, handler)``).
        channel: the targets' channel (:func:`target_channel`).
    """

    def __init__(self, lcm, channel: str):
        self.channel = channel
        #: The counters of :data:`TARGET_COUNTERS`.
        self.counts = {name: 0 for name in TARGET_COUNTERS}
        self.utime = None  # the newest target's stamp (us), None before any
        self.pose = None
        self._value = np.full(TARGET_SIZE, 0.0)
        self._value[3] = 1.0
        self._value[7] = NO_STAMP
        lcm.Subscribe(channel, self.handle)

    def handle(self, data) -> None:
        """One message (LCM's handler): decoded, counted, kept if newest."""
        self.counts["received"] += 1
        try:
            utime, pose = decode_target(data)
        except MessageError as e:
            self.counts[e.reason] += 1
            return
        if self.utime is not None and utime <= self.utime:
            if utime >= self.utime - RESTART * 1e6:
                self.counts["stale"] += 1
                return
            self.counts["restarts"] += 1
        self.utime, self.pose = utime, pose
        self._value = target_vector(pose, utime * 1e-6)
        self.counts["taken"] += 1

    def value(self) -> np.ndarray:
        """The trajectory block's ``target`` input now: ``[p; q_wxyz; stamp]``
        (``stamp`` in s; below 0 before any target)."""
        return self._value.copy()


def target_subscriber(lcm, prefix: str = "PANDA") -> TargetSubscriber:
    """The controller side's subscriber to ``<prefix>_TARGET``: connect
    :meth:`TargetSubscriber.value` to the ``target`` input of the
    trajectory block (``controller.target_filter.TargetFilter``) before each
    update, as the status and pose are to the station's."""
    return TargetSubscriber(lcm, target_channel(prefix))
