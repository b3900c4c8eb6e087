"""The simulated arm behind drake-franka-driver's torque mode
(RobotLocomotion/drake-franka-driver, ``franka_driver.cc`` at 0a42044,
``--control_mode=torque``) and the libfranka control loop under it:
:class:`FrankaTorqueLoop` (one 1 kHz tick: the status out, the command
channel polled, the expiry, the damping, the Control's checks and reflexes),
:class:`PcJitter` (the PC's delay of each tick), :class:`FrankaSide` and
:func:`build_franka_side`.

See docs/hardware.md, "The Franka driver" (and "Rule by rule, with the
source lines")."""

from __future__ import annotations

import logging
import struct
import time
from dataclasses import dataclass, field, replace
from typing import Callable, Dict, Optional

import numpy as np
from drake import lcmt_panda_command, lcmt_panda_status, lcmt_scope
from pydrake.common.value import AbstractValue
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import BasicVector, DiagramBuilder, EventStatus, LeafSystem
from pydrake.systems.primitives import LogVectorOutput, Multiplexer

from .. import scenario as sc
from ..outputs.metrics import steady_window
from ..resolution import resolve
from ..station import make_station
from ..station.drives import low_pass_gain
from ..station.robot_station import GravityTorque
from .errors import SetupError
from .messages import fingerprint
from .robot_side import CommandInbox, InlinePump, PayloadPickup, RealTimePacer, path_positions, show_path, warm_up_side
from .telemetry import RobotTelemetry

log = logging.getLogger("drake_anc.hardware.robot")

#: drake-franka-driver's ``kNdof`` (franka_driver.cc:128).
NDOF = 7
#: The Control's period (s): libfranka's ``kDeltaT``, the 1 kHz of its callback.
PERIOD = 1e-3
#: ``SetGainsForJointStiffnessErrorToTorque``'s kd (franka_driver.cc:201), the damping with no command.
KD = np.array([37.5, 50.0, 37.5, 25.0, 5.0, 3.75, 2.5])
#: Every status the driver publishes in torque control says ``kMove``: libfranka's
#: ``throwOnMotionError`` throws on any other mode before the callback runs.
ROBOT_MODE_MOVE = lcmt_panda_status.kMove
ROBOT_MODE_IDLE = lcmt_panda_status.kIdle
CONTROL_MODE_TORQUE = lcmt_panda_status.CONTROL_MODE_TORQUE
#: Window of ``control_command_success_rate`` (ticks).
SUCCESS_WINDOW = 100
#: libfranka's ``kMaxCutoffFrequency``: a cutoff at or above it means no filter.
MAX_CUTOFF_HZ = 1000.0

#: Why the control loop ended (``loop_status[1]``; 0: it runs).
END_REASONS = {1: "wrong_command", 2: "non_finite", 3: "torque_limit", 4: "joint_position_limit",
               5: "joint_velocity_limit", 6: "collision"}
_REASON_CODE = {name: code for code, name in END_REASONS.items()}
#: Which reasons are the Control's reflexes (the others are exceptions on the PC).
REFLEXES = ("torque_limit", "joint_position_limit", "joint_velocity_limit", "collision")

#: The loop's counters (its ``counters`` output, in this order):
#: received       messages taken from the command channel
#: undecodable    messages LCM could not decode (its handler is never called: ignored)
#: overflow       messages dropped, the subscription's queue of 100 full
#: replaced       decoded messages that replaced the held command
#: expired        held commands dropped for their age (``expire_sec``)
#: command_ticks  ticks that applied a command; damping_ticks: ticks in gravity compensation and damping
#: answered_ticks ticks whose command answered the previous tick's status (``utime`` echoed)
COUNTERS = ("received", "undecodable", "overflow", "replaced", "expired", "command_ticks", "damping_ticks",
            "answered_ticks")

_FP_STATUS = fingerprint(lcmt_panda_status)
_FP_SCOPE = fingerprint(lcmt_scope)


# ---------------------------------------------------------------- the PC's clock and jitter

@dataclass(frozen=True)
class PcJitter:
    """When the PC runs each tick's callback after the Control sent its
    state (s): ``|N(0, sigma)|`` (scheduling and network jitter) plus, with
    probability ``late_probability``, a late tick of ``U(late_min, late_max)``
    (another process or an interrupt took the core), always below one
    period: every Control cycle gets its callback (missed cycles are not
    modelled).  Seeded: tick ``k``'s delay depends only on ``seed`` and
    ``k``.  The simulation's own lateness (this process behind the wall
    clock) is not the PC's: the arm never waits for it, the ticks catch up
    and the report counts them."""

    sigma_us: float = 20.0
    late_probability: float = 1e-3
    late_min_us: float = 200.0
    late_max_us: float = 800.0
    seed: int = 0
    block: int = 4096

    def validate(self):
        if not (np.isfinite(self.sigma_us) and self.sigma_us >= 0):
            raise SetupError(f"jitter sigma must be finite and >= 0 us, got {self.sigma_us}")
        if not 0 <= self.late_probability <= 1:
            raise SetupError(f"late_tick_probability must be in [0, 1], got {self.late_probability}")
        if not 0 <= self.late_min_us <= self.late_max_us < 1e6 * PERIOD:
            raise SetupError(f"late ticks must be within [0, {1e6 * PERIOD:g}) us, got {self.late_min_us} to "
                             f"{self.late_max_us}")

    def delays(self, start: int, count: int) -> np.ndarray:
        """The delays (s) of ticks ``start .. start + count - 1``."""
        out = np.empty(count)
        for i, k in enumerate(range(start, start + count)):
            b, j = divmod(k, self.block)
            out[i] = self._block(b)[j]
        return out

    def delay(self, k: int) -> float:
        b, j = divmod(int(k), self.block)
        return float(self._block(b)[j])

    def _block(self, b: int) -> np.ndarray:
        cache = self.__dict__.setdefault("_cache", {})
        if b not in cache:
            if len(cache) > 4:
                cache.clear()
            rng = np.random.default_rng([int(self.seed), int(b)])
            d = np.abs(rng.standard_normal(self.block)) * self.sigma_us
            late = rng.random(self.block) < self.late_probability
            d = d + late * rng.uniform(self.late_min_us, self.late_max_us, self.block)
            cache[b] = np.minimum(d, 0.9e6 * PERIOD) * 1e-6
        return cache[b]


NO_JITTER = PcJitter(sigma_us=0.0, late_probability=0.0)


def system_clock(_offset: float) -> int:
    """The driver's ``std::chrono::system_clock::now()`` in microseconds
    since the epoch (franka_driver.cc:628, 692); the argument (the tick's
    intended wall time) is ignored."""
    return time.time_ns() // 1000


class SimulatedWallClock:
    """A wall clock for runs without real time: the tick's intended wall
    time (s after the run's origin: ``t_k`` plus the PC's delay) after
    ``epoch_us`` (default: a fixed date, 2024-01-01), in whole microseconds."""

    def __init__(self, epoch_us: int = 1_704_067_200_000_000):
        self.epoch_us = int(epoch_us)

    def __call__(self, offset: float) -> int:
        return self.epoch_us + int(round(offset * 1e6))


# ---------------------------------------------------------------- messages

def encode_franka_status(utime, q, v, q_d, tau_J, tau_J_d, tau_ext, success_rate, robot_mode, robot_utime) -> bytes:
    """The driver's ``lcmt_panda_status`` (``PublishRobotState``,
    franka_driver.cc:690-738): ``joint_position_desired = q_d``, the desired
    velocity and acceleration zero (libfranka's torque loop runs a
    zero-velocity motion generator), ``control_mode`` 0 (the driver never
    sets it); equal to the generated ``encode`` (tests)."""
    q = np.asarray(q, dtype=float)
    n = q.size
    zero = np.zeros(n)
    arrays = np.concatenate((q, q_d, v, zero, zero, tau_J, tau_J_d, tau_ext)).astype(">f8")
    return b"".join((_FP_STATUS, struct.pack(">qi", int(utime), n), arrays.tobytes(),
                     struct.pack(">dbqb", float(success_rate), int(robot_mode), int(robot_utime), 0)))


def decode_franka_command(data: bytes):
    """An ``lcmt_panda_command`` as LCM's C++ handler decodes it, or None
    when it cannot (LCM then never calls the driver's handler)."""
    try:
        return lcmt_panda_command.decode(bytes(data))
    except Exception:  # noqa: BLE001 - anything LCM's decode refuses
        return None


def encode_ground_truth(utime: int, pose, robot_utime: int) -> bytes:
    """``<prefix>_GROUND_TRUTH_POSE``: an ``lcmt_scope`` of 8 values, the
    true tool pose ``[p_WE; q_WE (wxyz)]`` and the robot's time (us, as
    ``robot_utime``), with the status's ``utime``."""
    values = np.append(np.asarray(pose, dtype=float), float(robot_utime)).astype(">f8")
    return b"".join((_FP_SCOPE, struct.pack(">qi", int(utime), 8), values.tobytes()))


@dataclass(frozen=True)
class FrankaChannels:
    """The driver's two channels (``--lcm_status_channel``,
    ``--lcm_command_channel``) and the ground truth's, for a motion-capture
    process (not the driver's)."""

    status: str = "PANDA_STATUS"
    command: str = "PANDA_COMMAND"
    ground_truth: str = "PANDA_GROUND_TRUTH_POSE"

    @classmethod
    def with_prefix(cls, prefix: str) -> "FrankaChannels":
        return cls(status=f"{prefix}_STATUS", command=f"{prefix}_COMMAND", ground_truth=f"{prefix}_GROUND_TRUTH_POSE")


# ---------------------------------------------------------------- the loop

class _Layout:
    """Indices of the loop's discrete state vector."""

    def __init__(self, n):
        self.tick, self.ended, self.reason, self.joint, self.value = 0, 1, 2, 3, 4
        self.has_cmd, self.cmd_utime, self.prev_utime, self.ring_count, self.ring_pos = 5, 6, 7, 8, 9
        self.ring_sum = 10
        self.ring = slice(11, 11 + SUCCESS_WINDOW)
        self.ring_start = 11
        start = 11 + SUCCESS_WINDOW
        self.tau = slice(start, start + n)
        self.cmd_tau = slice(start + n, start + 2 * n)
        self.counters = {name: start + 2 * n + i for i, name in enumerate(COUNTERS)}
        self.size = start + 2 * n + len(COUNTERS)


class ControlChecks:
    """What ends the control loop in a tick, besides a command the driver
    refuses (:data:`END_REASONS`): the Control's reflexes on the state it is
    about to send (a joint beyond its position or velocity limit, an
    external torque over the collision threshold), then libfranka's
    ``spinControl`` on the callback's torque (finite; low-pass filtered and
    rate-limited against the last ``tau_J_d``, :meth:`drive`, and then
    within the torque limits).  Each check returns ``(reason, joint,
    value)``, or None to go on."""

    def __init__(self, *, torque_limits, torque_rate_limits, low_pass_hz: float, period: float, joint_lower,
                 joint_upper, velocity_limits, collision_threshold: float):
        n = NDOF
        self._limit = np.broadcast_to(np.asarray(torque_limits, dtype=float), (n,)).copy()
        self._step = np.broadcast_to(np.asarray(torque_rate_limits, dtype=float), (n,)) * period
        self._a = low_pass_gain(float(low_pass_hz), period)
        self._lower = np.asarray(joint_lower, dtype=float)
        self._upper = np.asarray(joint_upper, dtype=float)
        self._vmax = np.asarray(velocity_limits, dtype=float)
        self._collision = float(collision_threshold)

    def drive(self, y, u):
        """libfranka's ``lowpassFilter`` then ``limitRate`` of the callback's
        torque ``u`` against the last ``tau_J_d`` ``y`` (control_loop.cpp:
        spinControl), before the Control: the station's ``ArmDrives.drive``
        without its clip."""
        z = u if self._a == 1.0 else y + self._a * (u - y)
        return np.minimum(np.maximum(z, y - self._step), y + self._step)

    def state(self, q, v, external):
        """The Control's reflex on the state it is about to send, or None."""
        below, above = q < self._lower, q > self._upper
        if (below | above).any():
            j = int(np.argmax(below | above))
            return "joint_position_limit", j, float(q[j])
        fast = np.abs(v) > self._vmax
        if fast.any():
            j = int(np.argmax(fast))
            return "joint_velocity_limit", j, float(v[j])
        hit = np.abs(external) > self._collision
        if hit.any():
            j = int(np.argmax(hit))
            return "collision", j, float(external[j])
        return None

    def torque(self, y, tau):
        """libfranka's ``checkFinite`` of the callback's torque ``tau``, then
        the Control's torque limits on it filtered and rate-limited from the
        last ``tau_J_d`` ``y``; None: the drives take it."""
        if not np.isfinite(tau).all():
            joint = int(np.argmin(np.isfinite(tau)))
            return "non_finite", joint, float(tau[joint])
        z = self.drive(y, tau)
        over = np.abs(z) > self._limit
        if over.any():
            joint = int(np.argmax(np.abs(z) / self._limit))
            return "torque_limit", joint, float(z[joint])
        return None


class CommandIntake:
    """The driver's command in one tick (``DoTorqueControl``,
    franka_driver.cc:619-677), kept in the loop's state vector ``x``
    (:class:`_Layout`: the held command, the counters): the messages
    received since the last tick polled and the newest decodable one held
    (:meth:`poll`), then the torque of the held command, or of none
    (:meth:`torque`).  ``expire_us``: the driver's ``--expire_sec`` in us;
    ``remove_gravity``: ``--remove_gravity_compensation``; ``inbox``: the
    command channel's :class:`~.robot_side.CommandInbox` (or None);
    ``telemetry``: where each new command's arrival goes (or None)."""

    def __init__(self, layout: _Layout, expire_us: int, remove_gravity: bool, inbox: Optional[CommandInbox],
                 telemetry: Optional[RobotTelemetry]):
        self._x, self.expire_us, self._remove_gravity = layout, int(expire_us), bool(remove_gravity)
        self._inbox, self._telemetry = inbox, telemetry

    def poll(self, x, extra, wall, published):
        """The last decodable message received since the last tick, by
        ``published`` (monotonic s), and its arrival time, or ``(None,
        None)``; counts them.  ``extra``: raw messages received too, at
        ``wall``, after the inbox's (the loop's ``messages`` input)."""
        L = self._x
        messages, dropped = [], 0
        if self._inbox is not None:
            messages, dropped = self._inbox.drain(until=published)
        if extra:
            messages = messages + [(m, wall) for m in extra]
        x[L.counters["overflow"]] += dropped
        newest, arrival = None, None
        for payload, arrived in messages:
            x[L.counters["received"]] += 1
            decoded = decode_franka_command(payload)
            if decoded is None:
                x[L.counters["undecodable"]] += 1
                continue
            x[L.counters["replaced"]] += 1
            newest, arrival = decoded, arrived
        return newest, arrival

    def torque(self, x, message, arrival, wall, now, t, v, g):
        """``(tau, None)``: the callback's torque of tick ``t`` (s) from the
        newest ``message`` (None: none came) or the held command, the held
        one updated in ``x``; ``(None, end)``: a new command the driver's
        checks refuse.  A command whose ``utime`` is more than ``expire_us``
        from the wall clock ``now`` (us) is dropped; with none, gravity
        compensation and damping ``-kd v``; with ``remove_gravity``, the
        command less ``g``."""
        L = self._x
        if message is not None:
            cmd_utime, cmd_torque = int(message.utime), None
        elif x[L.has_cmd]:
            cmd_utime, cmd_torque = int(x[L.cmd_utime]), x[L.cmd_tau].copy()
        else:
            cmd_utime = None
        if cmd_utime is not None and abs(now - cmd_utime) > self.expire_us:  # (:630-636)
            log.warning("robot: t = %.4f s: Torque command expiration! Engaging gravity compensation and damping "
                        "controller. (its utime is %.1f ms from the wall clock)", t, (now - cmd_utime) * 1e-3)
            x[L.counters["expired"]] += 1
            cmd_utime = message = None
        if cmd_utime is None:  # gravity compensation and damping (:645-652)
            x[L.has_cmd], x[L.cmd_utime] = 0, -1
            x[L.counters["damping_ticks"]] += 1
            return -KD * v, None
        if message is not None:
            failed = _failed_check(message)
            if failed is not None:  # DRAKE_THROW_UNLESS (:655-660)
                return None, ("wrong_command", -1, float(failed))
            cmd_torque = np.asarray(message.joint_torque, dtype=float)
            if self._telemetry is not None:
                self._telemetry.applied.append((cmd_utime, arrival, wall))
        x[L.has_cmd], x[L.cmd_utime], x[L.cmd_tau] = 1, cmd_utime, cmd_torque
        tau = cmd_torque.copy()
        if self._remove_gravity:  # the flag's documented meaning: the command includes gravity (:666-677)
            tau = tau - g
        x[L.counters["command_ticks"]] += 1
        return tau, None


class FrankaTorqueLoop(LeafSystem):
    """drake-franka-driver's ``DoTorqueControl`` in libfranka's control loop,
    against the Control's checks, one tick per ``period`` (docs/hardware.md,
    "The Franka driver").

    .. pydrake_system::

        name: FrankaTorqueLoop
        input_ports:
        - joint_state
        - drive_torque
        - external_torque
        - tool_pose
        - messages
        output_ports:
        - actuation
        - loop_status
        - counters

    Input ports:
        joint_state      ``[q; v]`` (2n) of the arm now.
        drive_torque     libfranka's ``tau_J_d``: the torque the drives apply
                         now (the station's ``applied_torque``, the filter's
                         and the rate limiter's last value).
        external_torque  the torque on the joints that nobody commanded (the
                         station's ``joint_force``): the status's external
                         torque and the collision check.
        tool_pose        the true tool pose ``[p_WE; q_WE]`` (7), published
                         on the ground-truth channel.
        messages         (abstract, optional) raw command bytes received at
                         the next tick, as a list, after the inbox's (tests).
    Output ports:
        actuation    the callback's torque (n), held until the next tick
                     (the drives filter and limit it; the arm adds gravity).
        loop_status  ``[ended, reason, has_command, command_utime,
                     success_rate, ticks]`` (reason: :data:`END_REASONS`).
        counters     :data:`COUNTERS`.

    Args:
        lcm: where the status and the ground truth go.
        channels: :class:`FrankaChannels`.
        torque_limits, torque_rate_limits, low_pass_hz: the drives'
            (``resolved.actuators``): a filtered, rate-limited torque beyond
            the limit is a reflex.
        gravity: ``q -> g(q)`` of the arm's model (the status's measured
            torque, ``remove_gravity_compensation``).
        joint_lower, joint_upper, velocity_limits: the joint limits (reflexes).
        expire_sec: the driver's ``--expire_sec``.
        remove_gravity_compensation: commands include gravity; ``g(q)`` is
            subtracted (the flag's documented meaning; the driver's own code
            adds it on its default path).
        collision_threshold: the driver's ``--joint_torque_limit``, the
            upper collision thresholds it sets (N m).
        clock: ``offset -> utime``: the wall clock in us since the epoch for
            the tick's intended wall time (s after the origin):
            :func:`system_clock` in real time, :class:`SimulatedWallClock`
            otherwise.
        jitter: :class:`PcJitter` (the callback's delay after ``t_k``).
        inbox, pacer, telemetry: as for the robot side's guard.
    """

    def __init__(self, lcm, channels: FrankaChannels, *, torque_limits, torque_rate_limits, low_pass_hz: float,
                 gravity: Callable, joint_lower, joint_upper, velocity_limits, expire_sec: float = 0.1,
                 remove_gravity_compensation: bool = False, collision_threshold: float = 100.0,
                 clock: Callable = system_clock, jitter: PcJitter = NO_JITTER, inbox: Optional[CommandInbox] = None,
                 pacer=None, telemetry: Optional[RobotTelemetry] = None, start_positions=None, period: float = PERIOD):
        super().__init__()
        n = self._n = NDOF
        self._lcm, self._channels = lcm, channels
        self._period = float(period)
        self._checks = ControlChecks(torque_limits=torque_limits, torque_rate_limits=torque_rate_limits,
                                     low_pass_hz=low_pass_hz, period=self._period, joint_lower=joint_lower,
                                     joint_upper=joint_upper, velocity_limits=velocity_limits,
                                     collision_threshold=collision_threshold)
        self._gravity = gravity
        self.expire_us = int(float(expire_sec) * 1e6)  # static_cast<uint32_t>(FLAGS_expire_sec * 1e6)
        self._clock, self._jitter = clock, jitter
        self._inbox, self._pacer, self._telemetry = inbox, pacer, telemetry
        self._q_d = np.zeros(n) if start_positions is None else np.asarray(start_positions, dtype=float).copy()
        self._x = _Layout(n)
        self._intake = CommandIntake(self._x, self.expire_us, remove_gravity_compensation, inbox, telemetry)
        x0 = np.zeros(self._x.size)
        x0[self._x.cmd_utime] = x0[self._x.prev_utime] = -1
        self._joint_state = self.DeclareVectorInputPort("joint_state", 2 * n)
        self._drive = self.DeclareVectorInputPort("drive_torque", n)
        self._external = self.DeclareVectorInputPort("external_torque", n)
        self._pose = self.DeclareVectorInputPort("tool_pose", 7)
        self._messages = self.DeclareAbstractInputPort("messages", AbstractValue.Make([]))
        self._xd = self.DeclareDiscreteState(BasicVector(x0))
        self.DeclarePeriodicUnrestrictedUpdateEvent(self._period, 0.0, self._tick)
        xd = {self.discrete_state_ticket(self._xd)}
        self.DeclareVectorOutputPort("actuation", n, self._calc_actuation, prerequisites_of_calc=xd)
        self.DeclareVectorOutputPort("loop_status", 6, self._calc_status, prerequisites_of_calc=xd)
        self.DeclareVectorOutputPort("counters", len(COUNTERS), self._calc_counters, prerequisites_of_calc=xd)

    # ------------------------------------------------------------ queries

    def state_vector(self, context) -> np.ndarray:
        return context.get_discrete_state(self._xd).get_value()

    def counters(self, context) -> Dict[str, int]:
        x = self.state_vector(context)
        return {name: int(x[i]) for name, i in self._x.counters.items()}

    def success_rate(self, context) -> float:
        """``control_command_success_rate`` as the next status will say it:
        the share of the last 100 ticks (fewer at the start; 0 before the
        first) whose command answered the previous tick's status."""
        x = self.state_vector(context)
        count = x[self._x.ring_count]
        return float(x[self._x.ring_sum] / count) if count else 0.0

    def end_message(self, context):
        """Why the loop ended, in one line, or None."""
        end = self.ended(context)
        return None if end is None else describe_end(*end)

    def ended(self, context):
        """None while the loop runs, else ``(reason, joint or None, value)``."""
        x = self.state_vector(context)
        if not x[self._x.ended]:
            return None
        joint = int(x[self._x.joint])
        return END_REASONS[int(x[self._x.reason])], (joint if joint >= 0 else None), float(x[self._x.value])

    def drive(self, y, u):
        """libfranka's filter and rate limiter of the callback's torque ``u``
        against the last ``tau_J_d`` ``y`` (:meth:`ControlChecks.drive`)."""
        return self._checks.drive(y, u)

    # ------------------------------------------------------------ outputs

    def _calc_actuation(self, context, output):
        output.SetFromVector(self.state_vector(context)[self._x.tau])

    def _calc_status(self, context, output):
        x = self.state_vector(context)
        L = self._x
        output.SetFromVector([x[L.ended], x[L.reason], x[L.has_cmd], x[L.cmd_utime], self.success_rate(context),
                              x[L.tick]])

    def _calc_counters(self, context, output):
        x = self.state_vector(context)
        output.SetFromVector([x[i] for i in self._x.counters.values()])

    # ------------------------------------------------------------ the tick

    def _tick(self, context, state):
        L, n = self._x, self._n
        x = self.state_vector(context).copy()
        if x[L.ended]:
            return EventStatus.ReachedTermination(self, "the control loop has ended")
        t = context.get_time()
        k = int(round(t / self._period))
        delay = self._jitter.delay(k)
        # (the pacer pumps LCM while it spins: no utime reaches 2**62)
        lateness = self._pacer.wait(t + delay, 1 << 62) if self._pacer is not None else 0.0
        wall = time.monotonic()
        joint_state = self._joint_state.Eval(context)
        q, v = joint_state[:n], joint_state[n:]
        x[L.tick] += 1
        external = self._external.Eval(context)
        end = self._checks.state(q, v, external)
        if end is not None:  # the state says kReflex: libfranka throws before calling back
            return self._end(state, x, end, t, v)
        # DoTorqueControl: PublishRobotState(state) (franka_driver.cc:619)
        offset = t + delay + lateness
        if self._inbox is not None:
            self._inbox.pump()  # what arrived before the status goes out (stamped now)
        published = time.monotonic()
        utime = self._clock(offset)
        robot_utime = int(round(t * 1e3)) * 1000  # state.time.toMSec() * 1000 (:737)
        y = self._drive.Eval(context)
        g = self._gravity(q)
        if self._telemetry is not None:
            self._telemetry.status.append((utime, published))
        self._lcm.Publish(self._channels.status, encode_franka_status(
            utime, q, v, self._q_d, y + g, y, external, self.success_rate(context), ROBOT_MODE_MOVE,
            robot_utime))
        # while (lcm_.handleTimeout(0) > 0) {} (:622), taken as instantaneous: every message received
        # before the status went out, in order (an answer to this status waits for the next tick);
        # HandleCommandMessage keeps the last one (:687); nothing else resets the held one.
        extra = self._messages.Eval(context) if self._messages.HasValue(context) else None
        message, arrival = self._intake.poll(x, extra, wall, published)
        tau, end = self._intake.torque(x, message, arrival, wall, self._clock(offset), t, v, g)
        # libfranka's spinControl: lowpassFilter, limitRate, checkFinite; then the Control.
        if end is None:
            end = self._checks.torque(y, tau)
        if end is not None:
            return self._end(state, x, end, t, v)
        answered = bool(x[L.has_cmd]) and x[L.cmd_utime] == x[L.prev_utime]
        self._push_answered(x, answered)
        if answered:
            x[L.counters["answered_ticks"]] += 1
        x[L.tau] = tau
        x[L.prev_utime] = utime
        self._lcm.Publish(self._channels.ground_truth, encode_ground_truth(utime, self._pose.Eval(context),
                                                                           robot_utime))
        return self._done(state, x, utime, wall, lateness, mode=int(x[L.has_cmd]))

    def _push_answered(self, x, answered: bool):
        L = self._x
        i = L.ring_start + int(x[L.ring_pos])
        value = 1.0 if answered else 0.0
        x[L.ring_sum] += value - x[i]  # the entry a full window ago leaves the sum
        x[i] = value
        x[L.ring_pos] = (x[L.ring_pos] + 1) % SUCCESS_WINDOW
        x[L.ring_count] = min(SUCCESS_WINDOW, x[L.ring_count] + 1)

    def _end(self, state, x, end, t, v):
        """The control loop's exception: the driver's catch (franka_driver.cc:317-329)."""
        L = self._x
        reason, joint, value = end
        x[L.ended], x[L.reason], x[L.joint], x[L.value] = 1, _REASON_CODE[reason], joint, value
        x[L.tau] = -KD * v
        x[L.has_cmd] = 0
        message = describe_end(reason, joint, value)
        log.error("robot: t = %.4f s: Control loop exception: [%s]; Running recovery (automaticErrorRecovery): "
                  "control is over", t, message)
        state.get_mutable_discrete_state(self._xd).SetFromVector(x)
        return EventStatus.ReachedTermination(self, message)

    def _done(self, state, x, utime, wall, lateness, mode):
        state.get_mutable_discrete_state(self._xd).SetFromVector(x)
        if self._telemetry is not None:
            self._telemetry.updates.append((-1 if utime is None else utime, wall, lateness, mode,
                                            x[self._x.cmd_utime]))
        return EventStatus.Succeeded()


#: The driver's checks of a command (franka_driver.cc:655-660), in order.
_CHECKS = ((655, "command_->control_mode_expected == drake::lcmt_panda_status::CONTROL_MODE_TORQUE",
            lambda c: c.control_mode_expected == CONTROL_MODE_TORQUE),
           (658, "command_->num_joint_position == 0", lambda c: c.num_joint_position == 0),
           (659, "command_->num_joint_velocity == 0", lambda c: c.num_joint_velocity == 0),
           (660, "command_->num_joint_torque == kNdof", lambda c: c.num_joint_torque == NDOF))


def _failed_check(command):
    """The line of the first of the driver's checks the command fails, or None."""
    for line, _, ok in _CHECKS:
        if not ok(command):
            return line
    return None


def describe_end(reason, joint, value) -> str:
    """The control loop's exception, in one line (``value``: for a wrong
    command the line of the driver's check it failed)."""
    j = "" if joint is None or joint < 0 else f" on joint {joint + 1}"
    if reason == "wrong_command":
        condition = next(c for line, c, _ in _CHECKS if line == int(value))
        return f"DRAKE_THROW_UNLESS({condition}) failed (franka_driver.cc:{int(value)})"
    if reason == "non_finite":
        return f"libfranka: a torque{j} is {value} (lowpass-filter: ... infinite or NaN)"
    names = {"torque_limit": f"tau_j_range_violation: the torque{j} after the filter and the rate limit, "
                             f"{value:.4g} N m, is beyond its limit",
             "joint_position_limit": f"joint_position_limits_violation: joint{j[9:]} at {value:.4g} rad",
             "joint_velocity_limit": f"joint_velocity_violation: joint{j[9:]} at {value:.4g} rad/s",
             "collision": f"joint_reflex: the external torque{j}, {value:.4g} N m, is over the collision "
                          f"threshold"}
    return "libfranka: Control reflex: " + names[reason]


# ---------------------------------------------------------------- the side

@dataclass
class FrankaDriverConfig:
    """The options of the simulated Franka (docs/hardware.md, "The Franka
    driver"); the driver's flags keep their names (``--expire_sec``,
    ``--remove_gravity_compensation``, ``--low_pass_freq``,
    ``--joint_torque_limit``)."""

    expire_sec: float = 0.1
    remove_gravity_compensation: bool = False
    #: libfranka's cutoff (Hz); None: the scenario's ``robot.actuators.low_pass_hz``, else the driver's 30.
    low_pass_freq: Optional[float] = None
    joint_torque_limit: float = 100.0  # N m: the collision thresholds the driver sets
    jitter: PcJitter = field(default_factory=PcJitter)
    channels: FrankaChannels = field(default_factory=FrankaChannels)
    log_period: Optional[float] = None  # s; None: the scenario's
    spin: float = 5e-5  # s, the pacer's final spin
    queue_capacity: int = 100  # the driver's sub->setQueueCapacity(100)
    #: A run that ends with no command held for this long (s) lost its controller.
    controller_lost_after: float = 0.5

    def validate(self):
        """Raises :class:`~.errors.SetupError` naming a field out of range."""
        if not (np.isfinite(self.expire_sec) and self.expire_sec >= 0):  # DoMain (:804-805)
            raise SetupError(f"expire_sec must be non-negative and finite, got {self.expire_sec}")
        if not self.joint_torque_limit > 0:  # (:802)
            raise SetupError(f"joint_torque_limit must be > 0, got {self.joint_torque_limit}")
        f = self.low_pass_freq
        if f is not None and not (np.isfinite(f) and (0 < f < 0.5 / PERIOD or f >= MAX_CUTOFF_HZ)):
            raise SetupError(f"low_pass_freq must be in (0, {0.5 / PERIOD:g}) Hz (the drives' filter at 1 kHz) or "
                             f">= {MAX_CUTOFF_HZ:g} (libfranka's kMaxCutoffFrequency: no filter), got {f}")
        if not self.controller_lost_after > 0:
            raise SetupError(f"controller_lost_after must be > 0, got {self.controller_lost_after}")
        self.jitter.validate()


def franka_scenario(scenario, config: FrankaDriverConfig):
    """The scenario as the Franka runs it: its arm adds its own gravity
    (``robot.actuation: gravity_excluded``) and its command goes through
    libfranka's filter and rate limiter at 1 kHz (``robot.actuators``, the
    arm's own limits unless given, the cutoff of ``low_pass_freq``)."""
    robot = scenario.robot
    actuators = robot.actuators or sc.ActuatorConfig()
    if actuators.drive_rate_hz != 1.0 / PERIOD:
        raise SetupError(f"robot.actuators.drive_rate_hz: the Franka's drives run at the Control's "
                         f"{1.0 / PERIOD:g} Hz, got {actuators.drive_rate_hz}")
    f = config.low_pass_freq
    if f is None:
        f = actuators.low_pass_hz if actuators.low_pass_hz is not None else 30.0
    actuators = replace(actuators, low_pass_hz=0.0 if f >= MAX_CUTOFF_HZ else float(f))
    return replace(scenario, robot=replace(robot, actuation="gravity_excluded", actuators=actuators))


@dataclass
class FrankaSide:
    """The simulated Franka's diagram and its parts (:func:`build_franka_side`)."""

    diagram: object
    station: object
    loop: FrankaTorqueLoop
    inbox: CommandInbox
    pacer: object
    config: FrankaDriverConfig
    scenario: object
    resolved: object
    logger: object
    log_layout: list
    telemetry: Optional[RobotTelemetry]
    simulator: Optional[Simulator] = None
    diverged: Optional[str] = None
    pickup: Optional[PayloadPickup] = None  # robot.pickup on the way (set from the station)

    def __post_init__(self):
        if self.pickup is None:
            self.pickup = PayloadPickup(self.station)

    period = PERIOD

    @property
    def context(self):
        return self.simulator.get_context()

    def loop_context(self):
        return self.loop.GetMyContextFromRoot(self.context)

    def counters(self) -> Dict[str, int]:
        return self.loop.counters(self.loop_context())

    def ended(self):
        """None while the control loop runs, else ``(reason, joint, value)``."""
        return self.loop.ended(self.loop_context())

    def _stopped(self) -> bool:
        return self.diverged is not None or self.ended() is not None

    def initialize(self):
        """The Simulator, not yet started (the first tick is at t = 0)."""
        if self.simulator is None:
            self.simulator = Simulator(self.diagram)
            self.simulator.set_target_realtime_rate(0.0)  # the pacer keeps real time
            self.simulator.set_monitor(self._monitor)
            self.simulator.Initialize()
        return self.simulator

    def step(self, ticks: int = 1):
        """Runs the next ``ticks`` ticks (tick k at ``t = k h``), stopping
        early when the control loop ends; returns the number run."""
        simulator = self.initialize()
        done = 0
        for _ in range(int(ticks)):
            if self.ended() is not None or self.diverged is not None:
                break
            k = int(self.loop.state_vector(self.loop_context())[self.loop._x.tick])
            self.pickup.advance(simulator, (k + 0.5) * PERIOD, self._stopped)
            done += 1
        return done

    def _monitor(self, root_context):
        """Stops the run on a non-finite state or a joint faster than the
        scenario's ``max_joint_speed`` (as the robot side does)."""
        x = self.station.plant.GetMyContextFromRoot(root_context).get_discrete_state(0).get_value()
        n = self.station.robot.n
        problem = None
        if not np.all(np.isfinite(x)):
            problem = "its state is not finite"
        elif np.max(np.abs(x[n:])) > self.scenario.max_joint_speed:
            problem = (f"a joint moves at {np.max(np.abs(x[n:])):.3g} rad/s, over max_joint_speed = "
                       f"{self.scenario.max_joint_speed}")
        if problem is None:
            return EventStatus.Succeeded()
        self.diverged = f"t = {root_context.get_time():.4f} s: the simulated arm diverged: {problem}"
        log.error("robot: %s", self.diverged)
        return EventStatus.ReachedTermination(self.diagram, self.diverged)

    def run(self, duration: float, report_period: float = 1.0, should_stop=None) -> dict:
        """Runs to simulated ``duration`` at once (the driver never waits for
        a controller), a report line every ``report_period``; stops early
        when the control loop ends.  Returns :meth:`report`."""
        simulator = self.initialize()
        self.pacer.start(self.context.get_time())
        t = self.context.get_time()
        while t < duration - 1e-12 and self.diverged is None and self.ended() is None:
            t = min(duration, t + report_period)
            self.pickup.advance(simulator, t, self._stopped)
            log.info("robot: %s", self.summary_line())
            if should_stop is not None and should_stop():
                break
        return self.report()

    def summary_line(self) -> str:
        c = self.counters()
        return (f"t = {self.context.get_time():.3f} s, franka {self.mode()}, command ticks {c['command_ticks']}, "
                f"damping ticks {c['damping_ticks']}, expired {c['expired']}, success rate "
                f"{self.loop.success_rate(self.loop_context()):.2f}")

    def mode(self) -> str:
        if self.diverged:
            return "diverged"
        if self.ended() is not None:
            return "ended"
        return "command" if self.loop.state_vector(self.loop_context())[self.loop._x.has_cmd] else "damping"

    def logs(self) -> Dict[str, np.ndarray]:
        data = self.logger.FindLog(self.context)
        out = {"t": data.sample_times().copy()}
        values = data.data().T
        start = 0
        for name, size in self.log_layout:
            out[name] = values[:, start:start + size].copy()
            start += size
        return out

    def tracking(self, steady_after: float = 5.0) -> dict:
        """RMS and peak error (m) of the true tool position against the
        scenario's path (built from the arm's start pose) after ``steady_after``."""
        logs = self.logs()
        t = logs["t"]
        e = np.linalg.norm(path_positions(self.scenario, self.station.robot, t) - logs["tool_pose"][:, :3], axis=1)
        window, keep, _ = steady_window(t, steady_after)
        e = e[keep]
        e = e[np.isfinite(e)]
        if not len(e):
            return {"after_s": window, "samples": 0}
        return {"after_s": window, "samples": int(len(e)), "position_error_rms_m": float(np.sqrt(np.mean(e * e))),
                "position_error_peak_m": float(e.max())}

    def controller_lost(self):
        """Why the run ended without its controller, or None: no command held
        for the last ``controller_lost_after`` s (the arm in gravity
        compensation and damping)."""
        if self.ended() is not None:
            return None
        updates = self.telemetry.arrays()["updates"] if self.telemetry is not None else np.zeros((0, 5))
        t = self.context.get_time()
        if not len(updates) or not np.any(updates[:, 3] == 1):
            return f"no command was held in the {t:.3f} s of the run: the arm was in gravity compensation and damping"
        last = int(np.nonzero(updates[:, 3] == 1)[0][-1])
        silent = (len(updates) - 1 - last) * PERIOD
        if silent <= self.config.controller_lost_after:
            return None
        return (f"no command held for the last {silent:.3f} s of the run: the arm was in gravity compensation and "
                f"damping")

    def report(self) -> dict:
        ended = self.ended()
        out = {"driver": "franka", "time": self.context.get_time(), "mode": self.mode(), "counters": self.counters(),
               "rate_hz": 1.0 / PERIOD, "expire_sec": self.config.expire_sec,
               "remove_gravity_compensation": self.config.remove_gravity_compensation,
               "low_pass_hz": float(self.resolved.actuators.low_pass_hz),
               "success_rate": self.loop.success_rate(self.loop_context()),
               "jitter": {"sigma_us": self.config.jitter.sigma_us,
                          "late_probability": self.config.jitter.late_probability, "seed": self.config.jitter.seed},
               "diverged": self.diverged, "controller_lost": self.controller_lost(), "control_ended": None}
        if ended is not None:
            reason, joint, value = ended
            out["control_ended"] = {"reason": reason, "reflex": reason in REFLEXES, "joint": joint, "value": value,
                                    "message": self.loop.end_message(self.loop_context()),
                                    "robot_mode_after_recovery": "kIdle"}
        try:
            out["tracking"] = self.tracking()
        except Exception as e:  # a report never costs the run: say why it is missing
            out["tracking"] = {"error": str(e)}
        if self.telemetry is not None:
            out["latency"] = self.telemetry.latency()
            updates = self.telemetry.arrays()["updates"]
            if len(updates):
                out["tick_lateness_max"] = float(updates[:, 2].max())
                out["ticks_late_over_period"] = int(np.sum(updates[:, 2] > PERIOD))
        return out


def build_franka_side(scenario, lcm, config: Optional[FrankaDriverConfig] = None, *, realtime: bool = True,
                      clock: Optional[Callable] = None, telemetry: bool = True, meshcat=None) -> FrankaSide:
    """The simulated Franka of ``scenario`` on ``lcm`` (docs/hardware.md, "The Franka driver").

    ``realtime``: pace with :class:`~.robot_side.RealTimePacer` and stamp
    with :func:`system_clock`; otherwise as fast as it goes, stamped by
    ``clock`` (default :class:`SimulatedWallClock`).

    Raises:
        SetupError: an arm that is not of 7 joints, drives not at 1 kHz.
    """
    cfg = config or FrankaDriverConfig()
    cfg.validate()
    resolved = resolve(franka_scenario(scenario, cfg))
    robot = resolved.robot
    if robot.n != NDOF:
        raise SetupError(f"--driver franka: drake-franka-driver drives {NDOF} joints (kNdof), the scenario's arm "
                         f"has {robot.n}")
    if realtime:
        warm_up_side(build_franka_side, scenario, cfg, PERIOD)
    station = make_station(resolved, time_step=PERIOD, meshcat=meshcat)
    if meshcat is not None:
        show_path(meshcat, resolved.scenario, station)
    builder = DiagramBuilder()
    builder.AddNamedSystem("station", station)
    inbox = CommandInbox(lcm, cfg.channels.command, capacity=cfg.queue_capacity)
    pacer = RealTimePacer(inbox, 0.0, cfg.spin) if realtime else InlinePump(inbox)
    record = RobotTelemetry() if telemetry else None
    actuators = resolved.actuators
    plant = station.plant
    loop = builder.AddNamedSystem("franka_loop", FrankaTorqueLoop(
        lcm, cfg.channels, torque_limits=actuators.torque_limits, torque_rate_limits=actuators.torque_rate_limits,
        low_pass_hz=actuators.low_pass_hz, gravity=GravityTorque(robot.make_plant(payload=True)),
        joint_lower=robot.joint_lower, joint_upper=robot.joint_upper,
        velocity_limits=plant.GetVelocityUpperLimits(), expire_sec=cfg.expire_sec,
        remove_gravity_compensation=cfg.remove_gravity_compensation, collision_threshold=cfg.joint_torque_limit,
        clock=clock or (system_clock if realtime else SimulatedWallClock()), jitter=cfg.jitter, inbox=inbox,
        pacer=pacer, telemetry=record, start_positions=robot.initial_positions))
    pose = station.GetOutputPort("world_pose" if station.HasOutputPort("world_pose") else "measured_pose")
    builder.Connect(station.GetOutputPort("joint_state"), loop.GetInputPort("joint_state"))
    builder.Connect(station.GetOutputPort("applied_torque"), loop.GetInputPort("drive_torque"))
    builder.Connect(station.GetOutputPort("joint_force"), loop.GetInputPort("external_torque"))
    builder.Connect(pose, loop.GetInputPort("tool_pose"))
    builder.Connect(loop.GetOutputPort("actuation"), station.GetInputPort("actuation"))
    signals = {"tool_pose": pose, "plant_state": station.GetOutputPort("plant_state"),
               "applied_torque": station.GetOutputPort("applied_torque"),
               "actuation": loop.GetOutputPort("actuation"), "loop_status": loop.GetOutputPort("loop_status")}
    layout = [(name, port.size()) for name, port in signals.items()]
    mux = builder.AddNamedSystem("log_signals", Multiplexer([size for _, size in layout]))
    for i, port in enumerate(signals.values()):
        builder.Connect(port, mux.get_input_port(i))
    logger = LogVectorOutput(mux.get_output_port(), builder,
                             publish_period=cfg.log_period if cfg.log_period else resolved.scenario.log_period)
    logger.set_name("log")
    diagram = builder.Build()
    diagram.set_name("franka_side")
    return FrankaSide(diagram=diagram, station=station, loop=loop, inbox=inbox, pacer=pacer, config=cfg,
                      scenario=resolved.scenario, resolved=resolved, logger=logger, log_layout=layout,
                      telemetry=record)
