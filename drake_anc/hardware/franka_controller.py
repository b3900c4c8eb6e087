"""The controller side on drake-franka-driver's protocol (``apps/controller.py
--driver franka``): :class:`FrankaControllerNode` (time from the arm's
``robot_utime``, one command per status, a silence ends it), its receive
(:class:`FrankaReceive`: the statuses, and the motion capture's pose carried
onto the arm's clock by :class:`RobotClock` and ``mocap.ClockAlignment``),
the rest while the motion capture is lost (:class:`RestCommand`) and the
scenario adapted to the protocol (:func:`franka_controller_scenario`).

See docs/hardware.md, "The controller on the Franka driver" (what each rule
of the driver changes here)."""

from __future__ import annotations

import copy
import logging
import math
import struct
import time
from collections import deque
from dataclasses import dataclass, field, replace
from typing import Callable, Dict, Optional

import numpy as np
from drake import lcmt_panda_status

from .. import scenario as sc
from ..controller.command_limits import LIMIT_MARGIN
from ..resolution import resolve, sampling_rule
from ..resolution.joint_path import design_path, path_stiffness
from ..resolution.sampling import DELAY_STEP_MARGIN, delay_step_scale, weight_loop_limit, weight_loop_warning
from .controller_side import ControllerNodeBase, ControllerSideConfig, controller_period, fixed_rate_scenario
from .errors import SetupError
from .franka_driver import KD, NDOF, PERIOD, FrankaDriverConfig, franka_scenario
from .messages import JointStatus, MessageError, decode_pose, encode_command, fingerprint, sample_index, status_size
from .mocap import ClockAlignment
from .start_checks import check_fresh_start, check_resume_position
from .target_stream import target_channel

log = logging.getLogger("drake_anc.hardware.controller")

#: No status for this long (s) ends the controller: the driver's loop is over.
DEFAULT_IDLE_EXIT = 0.5
#: The motion capture silent for this long (s: no new sample arrived): the arm is brought to rest.
DEFAULT_POSE_TIMEOUT = 0.2
#: Seconds over which the path re-latched at a resume returns to the path itself.
DEFAULT_RELATCH_BLEND = 2.0
#: ``h lambda_max(M^-1 kd)`` of the rest's damping (the driver's kd scaled down to it).
REST_H_LAMBDA = 0.2
#: The rest's position hold: ``kp = kd / REST_HOLD_TIME`` (s).
REST_HOLD_TIME = 0.1

#: The counters this protocol adds to ``telemetry.CONTROLLER_COUNTERS``:
#: poses               decodable motion-capture samples received
#: old_pose            samples older than the newest one (out of order: not used)
#: duplicate_pose      samples of the newest one's stamp again
#: status_before_pose  statuses not answered at the start: no fresh pose yet
#: rests               times the arm was brought to rest (the motion capture lost)
#: rest_updates        updates that sent the rest command
#: resumes             times control resumed on the motion capture's return
#: clipped_commands    commands clipped to the drives' limits before they left
#: stale_status        statuses not answered because a newer one was already in (after a stall)
#: skipped_samples     missed samples beyond :data:`MAX_BRIDGED` before an answered status: their
#:                     update not run (the states held across them)
FRANKA_COUNTERS = ("poses", "old_pose", "duplicate_pose", "status_before_pose", "rests", "rest_updates", "resumes",
                   "clipped_commands", "stale_status", "skipped_samples")

#: Missed samples bridged by the held update after an answer, at most (the
#: newest ones); the others are skipped, the states held across them, so
#: that catching up after a stall costs at most this many extra updates
#: (docs/hardware.md, "Behind: the answer first").
MAX_BRIDGED = 3

_FP_STATUS = fingerprint(lcmt_panda_status)


@dataclass(frozen=True)
class FrankaControllerChannels:
    """The driver's two channels, the motion capture's and a streamed trajectory's targets."""

    status: str = "PANDA_STATUS"
    command: str = "PANDA_COMMAND"
    mocap: str = "PANDA_MOCAP_POSE"
    target: str = "PANDA_TARGET"

    @classmethod
    def with_prefix(cls, prefix: str) -> "FrankaControllerChannels":
        return cls(status=f"{prefix}_STATUS", command=f"{prefix}_COMMAND", mocap=f"{prefix}_MOCAP_POSE",
                   target=target_channel(prefix))

    @property
    def pose(self) -> str:  # the name the shared receive's messages use
        return self.mocap


# ---------------------------------------------------------------- the status

@dataclass
class FrankaStatus(JointStatus):
    """What the controller uses of the driver's ``lcmt_panda_status``."""

    utime: int  #: the driver's wall clock (us since the epoch): echoed, never read as time
    robot_utime: int  #: the arm's time (us, whole ms)
    position: np.ndarray
    velocity: np.ndarray
    torque_commanded: np.ndarray  #: ``tau_J_d``: what the drives apply
    torque_measured: np.ndarray
    success_rate: float
    robot_mode: int

    braking = False  # the driver never says so (every status is kMove)


def decode_franka_status(data: bytes) -> FrankaStatus:
    """The driver's status, strictly (the layout of
    :func:`~.messages.decode_status`, with ``robot_utime`` and the success
    rate); raises :class:`~.messages.MessageError` ("undecodable") for
    anything else, and for non-finite joint values."""
    data = bytes(data)
    size = len(data)
    if size < 20 or data[:8] != _FP_STATUS:
        raise MessageError("undecodable", "not an lcmt_panda_status")
    utime, n = struct.unpack_from(">qi", data, 8)
    if n < 0 or size != status_size(n):
        raise MessageError("undecodable", f"num_joints = {n} does not match the {size} bytes")
    arrays = np.frombuffer(data, dtype=">f8", count=8 * n, offset=20).astype(float).reshape(8, n)
    rate, mode, robot_utime = struct.unpack_from(">dbq", data, 20 + 64 * n)
    if not (np.all(np.isfinite(arrays[0])) and np.all(np.isfinite(arrays[2]))):
        raise MessageError("undecodable", "non-finite joint positions or velocities")
    return FrankaStatus(utime=utime, robot_utime=robot_utime, position=arrays[0], velocity=arrays[2],
                        torque_commanded=arrays[6], torque_measured=arrays[5], success_rate=rate, robot_mode=mode)


# ---------------------------------------------------------------- the clocks

class RobotClock:
    """The robot's time (s, ``robot_utime``'s clock) now, from the statuses'
    arrivals: ``a + max(r_i - a_i)`` over the statuses that arrived in the
    last ``window`` s (``r_i`` a status's robot time, ``a_i`` its arrival):
    the least delayed recent status carried forward on this process's clock.
    Short, so that it follows a robot whose clock does not keep to the wall
    clock (a simulated arm behind real time); a late status only lowers its
    own ``r_i - a_i``."""

    def __init__(self, window: float = 0.1):
        self.window = float(window)
        # (arrival, r - arrival) in arrival order, r - arrival decreasing: a
        # status followed by a less delayed one never holds the maximum again
        # (the sliding window's maximum in O(1) per status).
        self._recent: deque = deque()

    @property
    def ready(self) -> bool:
        return bool(self._recent)

    def update(self, robot_time: float, arrival: float) -> None:
        recent = self._recent
        d = float(robot_time) - float(arrival)
        while recent and recent[-1][1] <= d:
            recent.pop()
        recent.append((float(arrival), d))
        while len(recent) > 1 and recent[0][0] < arrival - self.window:
            recent.popleft()

    def now(self, arrival: float) -> float:
        """The robot's time at ``arrival`` (this process's clock)."""
        if not self._recent:
            raise RuntimeError("RobotClock: no status yet")
        return float(arrival) + self._recent[0][1]


# ---------------------------------------------------------------- the receive

class FrankaReceive:
    """Subscribes to the status and motion-capture channels: each message
    decoded and stamped on arrival (``clock()``), bad ones counted
    (``bad_status``, ``bad_pose``); the motion capture's clock aligned to
    the robot's; the newest pose by its stamp kept; every status to
    ``on_status(status, arrival)``.  Nothing raises into LCM's C code
    (``on_error`` gets it).

    The alignment: each status's robot time and arrival go to a
    :class:`RobotClock` (the robot's time now on this process's clock); each
    sample's stamp and the robot's time at its arrival go to a
    :class:`~.mocap.ClockAlignment` (the motion capture's clock onto the
    robot's, skew included, the stated latency its ``assumed_delay``): a
    sample's capture is its earliest arrival less the latency
    (:meth:`capture_time`).  Samples before the first status wait for it.

    ``defer`` (set while the node spins): a status is held until
    :meth:`flush`, and one held is replaced by a newer one (counted
    ``stale_status``): after a stall only the newest status is answered, so
    no command of an older status follows a newer one's, and none is sent
    for a status the driver has long replaced (h7's rule 3)."""

    def __init__(self, lcm, channels: FrankaControllerChannels, counts: Dict[str, int], on_status: Callable,
                 on_error: Callable[[str], None], active: Callable[[], bool], clock: Callable[[], float],
                 latency: float):
        self.channels, self.counts = channels, counts
        self.on_status, self.on_error, self.active, self.clock = on_status, on_error, active, clock
        self.latency = float(latency)
        self.robot_clock, self.mocap_clock = RobotClock(), ClockAlignment(assumed_delay=latency)
        self._early = deque(maxlen=64)  # (stamp_us, arrival) of the newest samples before the first status
        self.defer = False
        self.pending = None  # (status, arrival) held while deferring
        self.last_arrival = None  # of the last decodable status
        self.newest = None  # (stamp_us, pose)
        self.newest_arrival = None  # when the newest sample arrived (this process's clock)
        self.received = {"status": 0, "pose": 0}
        if lcm is not None:
            lcm.Subscribe(channels.status, self._on_status_data)
            lcm.Subscribe(channels.mocap, self._on_mocap_data)

    def _on_status_data(self, data):
        self.receive_status(data)

    def _on_mocap_data(self, data):
        self.receive_pose(data)

    def receive_status(self, data, arrival: Optional[float] = None) -> None:
        """One status message (``arrival``: when it came, default ``clock()``)."""
        arrival = self.clock() if arrival is None else arrival
        try:
            if not self.active():
                return
            self.received["status"] += 1
            try:
                status = decode_franka_status(data)
            except MessageError:
                self.counts["bad_status"] += 1
                return
            self.last_arrival = arrival
            self.robot_clock.update(status.robot_utime * 1e-6, arrival)
            for stamp, at in self._early:
                self.mocap_clock.update(stamp, self.robot_clock.now(at))
            self._early.clear()
            if self.defer:
                if self.pending is not None:
                    self.counts["stale_status"] += 1
                self.pending = (status, arrival)
            else:
                self.on_status(status, arrival)
        except Exception as e:  # noqa: BLE001 - never raise into LCM's C code
            self.on_error(f"{type(e).__name__}: {e}")

    def flush(self) -> None:
        """The held status (``defer``), if any, to ``on_status``."""
        pending, self.pending = self.pending, None
        if pending is None:
            return
        try:
            if self.active():
                self.on_status(*pending)
        except Exception as e:  # noqa: BLE001 - as in the handlers
            self.on_error(f"{type(e).__name__}: {e}")

    def receive_pose(self, data, arrival: Optional[float] = None) -> None:
        """One motion-capture sample (``arrival`` as above): kept if its
        stamp is the newest."""
        arrival = self.clock() if arrival is None else arrival
        try:
            if not self.active():
                return
            self.received["pose"] += 1
            try:
                stamp, pose = decode_pose(data)
                norm = np.linalg.norm(pose[3:])
                if not (np.all(np.isfinite(pose)) and abs(norm - 1.0) < 1e-3):
                    raise MessageError("undecodable", "a pose that is not finite or not a unit quaternion")
            except MessageError:
                self.counts["bad_pose"] += 1
                return
            self.counts["poses"] += 1
            if self.robot_clock.ready:
                self.mocap_clock.update(stamp, self.robot_clock.now(arrival))
            else:
                self._early.append((stamp, arrival))
            pose = np.concatenate([pose[:3], pose[3:] / norm])
            if self.newest is None or stamp > self.newest[0]:
                self.newest = (int(stamp), pose)
                self.newest_arrival = arrival
            elif stamp == self.newest[0]:
                self.counts["duplicate_pose"] += 1
            else:
                self.counts["old_pose"] += 1
        except Exception as e:  # noqa: BLE001 - never raise into LCM's C code
            self.on_error(f"{type(e).__name__}: {e}")

    @property
    def aligned(self) -> bool:
        return self.mocap_clock.ready

    def capture_time(self, stamp_us: int) -> float:
        """The robot time (s, ``robot_utime``'s clock) of the capture
        stamped ``stamp_us``: the robot's time at its arrival of the least
        delay, less the motion capture's stated latency (the alignment's
        ``assumed_delay``); for the newest sample at most its own arrival
        less that latency (a capture is never newer: an alignment still
        fitting a start-up transient can be tens of ms off)."""
        t = self.mocap_clock.to_receiver_time(stamp_us)
        if self.newest is not None and stamp_us == self.newest[0] and self.robot_clock.ready:
            t = min(t, self.robot_clock.now(self.newest_arrival) - self.latency)
        return t

    def silence(self, robot_time: float) -> float:
        """Seconds of the robot's clock since the newest sample arrived (inf
        before one): how long the motion capture has been silent, whatever
        its clock and the alignment say."""
        if self.newest_arrival is None or not self.robot_clock.ready:
            return math.inf
        return robot_time - self.robot_clock.now(self.newest_arrival)

    def nothing_arrived(self) -> bool:
        return not any(self.received.values())

    def arrivals(self) -> str:
        """What arrived, for a controller that never got a status to answer."""
        if self.nothing_arrived():
            return f"nothing arrived on {self.channels.status} or {self.channels.mocap}"
        parts = []
        for what, channel, bad in (("status", self.channels.status, "bad_status"),
                                   ("pose", self.channels.mocap, "bad_pose")):
            count = self.received[what]
            parts.append(f"{count} {what}{'es' if what == 'status' else 's'} on {channel}"
                         + (f" ({self.counts[bad]} undecodable)" if self.counts[bad] else ""))
        return f"{' and '.join(parts)} arrived, never a decodable status with a fresh pose"

    def alignment(self) -> dict:
        out = {}
        a = self.mocap_clock
        out["mocap"] = {"samples": self.counts["poses"], "skew_ppm": a.skew_ppm, "resets": a.resets}
        return out


# ---------------------------------------------------------------- the rest

class RestCommand:
    """The command that brings the arm to rest and holds it there:

        tau = clip(-kd v - kp (q - q_hold), +-limit), then |tau - tau_prev| <= max_step

    ``kd`` the driver's own damping gains scaled so that ``h lambda_max(M(q)^-1
    kd) = REST_H_LAMBDA`` (the design model's mass matrix where the rest
    begins; at most the driver's), ``kp = kd / REST_HOLD_TIME``, ``q_hold``
    the joints where the rest begins, ``limit`` and ``max_step`` the command
    limiter's (the drives' less its margin), ``tau_prev`` the last command
    sent.  Gravity excluded (the arm adds it)."""

    def __init__(self, robot, torque_limits, max_step, period: float, gains=KD, h_lambda: float = REST_H_LAMBDA,
                 hold_time: float = REST_HOLD_TIME):
        self.limit = np.asarray(torque_limits, dtype=float)
        self.max_step = np.asarray(max_step, dtype=float)
        self.period, self.gains = float(period), np.asarray(gains, dtype=float)
        self.h_lambda, self.hold_time = float(h_lambda), float(hold_time)
        self._plant = robot.make_plant()
        self._plant_context = self._plant.CreateDefaultContext()
        self.kd = self.kp = self.q_hold = self.previous = None

    def start(self, q, previous) -> None:
        """The rest begins at joints ``q``, after the command ``previous``."""
        self._plant.SetPositions(self._plant_context, np.asarray(q, dtype=float))
        M = self._plant.CalcMassMatrix(self._plant_context)
        lam = float(np.max(np.linalg.eigvals(np.linalg.solve(M, np.diag(self.gains))).real))
        self.kd = self.gains * min(1.0, self.h_lambda / (self.period * lam))
        self.kp = self.kd / self.hold_time
        self.q_hold = np.asarray(q, dtype=float).copy()
        self.previous = np.asarray(previous, dtype=float).copy()

    def command(self, q, v) -> np.ndarray:
        u = -self.kd * np.asarray(v, dtype=float) - self.kp * (np.asarray(q, dtype=float) - self.q_hold)
        u = np.clip(np.clip(u, -self.limit, self.limit), self.previous - self.max_step, self.previous + self.max_step)
        self.previous = u
        return u.copy()


# ---------------------------------------------------------------- the scenario

def franka_period(scenario, rate_hz=None) -> float:
    """The loop's period on the Franka: its 1 kHz.

    Raises:
        SetupError: another rate asked for, or the scenario's controller at another."""
    if rate_hz and abs(rate_hz - 1.0 / PERIOD) > 1e-9:
        raise SetupError(f"--driver franka: the Franka's control loop runs at {1 / PERIOD:g} Hz, --rate {rate_hz:g}")
    period = controller_period(scenario, rate_hz)
    c = scenario.controller
    if isinstance(c, sc.AdaptiveNn) and c.sample_rate_hz > 0 and abs(period - PERIOD) > 1e-12:
        raise SetupError(f"--driver franka: controller.sample_rate_hz {c.sample_rate_hz:g} Hz: the Franka's "
                         f"control loop runs at {1 / PERIOD:g} Hz (one command per status)")
    return PERIOD


def check_delay_budget(ticks) -> int:
    """``ticks`` as a delay budget: a whole number of ticks >= 1 (the
    protocol's own tick is the least an answer can take).

    Raises:
        SetupError: anything else."""
    if isinstance(ticks, bool) or not isinstance(ticks, (int, np.integer)) or ticks < 1:
        raise SetupError(f"delay_budget: a whole number of ticks >= 1 between a status and the driver tick its "
                         f"answer acts at (the protocol's own is 1), got {ticks!r}")
    return int(ticks)


def _ticks(delay_budget: int) -> str:
    return "the protocol's tick" if delay_budget == 1 else f"a delay budget of {delay_budget} ticks"


def franka_controller_scenario(scenario, delay_budget: int = 1):
    """The scenario the controller runs on the Franka, and what changed
    (notes, one line each).

    Refused (:class:`~.errors.SetupError`): no ``robot.sensor`` (the motion
    capture's rate and latency: the pose comes from it), drives not at 1 kHz.
    Changed, and said: ``robot.actuation`` becomes ``gravity_excluded`` (the
    arm adds its own ``g(q)``; decided so, as the robot side does), the arm's
    drives are added when left out (libfranka's filter and rate limit), the
    paper's controller given in continuous time runs at 1 kHz with the
    rate-aware robust term where the plain one would be unstable with the
    protocol's tick of delay (``command_delay=1``; ``delay_budget`` ticks
    between a status and the tick its answer acts at, the protocol's 1 or
    more, :class:`FrankaControllerConfig`), and with ``command_limits`` (the
    drives' limits kept: beyond them the driver's loop ends)."""
    delay_budget = check_delay_budget(delay_budget)
    robot = scenario.robot
    if robot.sensor is None:
        raise SetupError("--driver franka: the scenario has no robot.sensor: the pose comes from the motion "
                         "capture (<prefix>_MOCAP_POSE; the driver sends none), whose rate and latency the "
                         "controller needs; add the section")
    notes = []
    if robot.actuation != "gravity_excluded":
        notes.append("robot.actuation: gravity_excluded (the Franka adds its own g(q) to every command)")
    if robot.actuators is None:
        notes.append("robot.actuators: the arm's drives (libfranka's low-pass and rate limit at 1 kHz)")
    s = franka_scenario(scenario, FrankaDriverConfig())
    c = s.controller
    if isinstance(c, sc.AdaptiveNn):
        s = copy.deepcopy(s)
        c = s.controller
        if c.sample_rate_hz == 0:
            continuous = resolve(s, warn=False)
            plain = sampling_rule(continuous.robot, continuous.controller, PERIOD, continuous.actuators,
                                  command_delay=delay_budget)
            c.sample_rate_hz = 1.0 / PERIOD
            note = f"the paper's controller runs at the loop's {1 / PERIOD:g} Hz (controller.sample_rate_hz)"
            if not plain.stable:
                c.rate_aware_robust_term = True
                note += (f" with the rate-aware robust term (plain, h * lambda_max = {plain.h_lambda:.3g} >= "
                         f"{plain.stable_limit:.3g} would be unstable behind the drive and "
                         f"{_ticks(delay_budget)})")
            notes.append(note)
        if not c.command_limits:
            c.command_limits = True
            notes.append("controller.command_limits: true (a torque beyond a joint's limit after libfranka's filter "
                         "ends the driver's loop)")
    else:
        s, note = fixed_rate_scenario(s, PERIOD)
        if note:
            notes.append(note)
    if delay_budget != 1:
        notes.append(f"the sampling rule with {delay_budget} ticks between a status and the tick its answer acts at "
                     f"(--delay-budget; the protocol's own is 1)")
    return s, notes


def with_command_delay(resolved, delay_budget: int = 1):
    """``resolved`` with its sampling rule taken with ``delay_budget`` ticks
    of delay (``command_delay``; the protocol's own tick, 1, by default), the
    rate-aware cap and the slope schedule then capping at its limits, the
    weight step's loop (``sampling.weight_loop_warning``) warned of at it.

    Raises:
        SetupError: unstable so (unless ``allow_unstable_sampling``): the
            line says ``h lambda_max``, the limit at the delay and the factor
            on ``K1`` that brings the stiffest mode of ``K1`` alone within it."""
    delay_budget = check_delay_budget(delay_budget)
    c = resolved.controller
    if not isinstance(c, sc.AdaptiveNn) or resolved.station_period == 0:
        return resolved
    report = sampling_rule(resolved.robot, c, resolved.station_period, resolved.actuators, command_delay=delay_budget)
    path = design_path(resolved.robot, resolved.path, resolved.scenario.duration, c)
    along = path_stiffness(resolved.robot, path, c.K1, c.robust_bound, report.effective_epsilon,
                           resolved.station_period)
    report = replace(report, path_h_lambda=along.h_lambda, path_time=along.time)
    report = replace(report, stiffness_cap=stiffness_cap(report, c.network.enabled))
    if report.stiffness_cap is not None:
        check_capped_modes(resolved, report, along, delay_budget)
    if not report.stable and not c.allow_unstable_sampling:
        k1_alone = replace(c, robust_bound=[0.0] * resolved.robot.n)
        k1 = sampling_rule(resolved.robot, k1_alone, resolved.station_period, resolved.actuators,
                           command_delay=delay_budget).h_lambda
        k1 = max(k1, path_stiffness(resolved.robot, path, c.K1, np.zeros(resolved.robot.n), math.inf,
                                    resolved.station_period).h_lambda)
        advice = []
        if report.robust_slope > 0.0 and not c.rate_aware_robust_term:
            advice.append("set controller.rate_aware_robust_term: true")
        if k1 >= report.stable_limit:
            factor = math.floor(1000.0 * report.stable_limit / k1) / 1000.0
            advice.append(f"scale controller.K1 by {factor:.3f} or less (that brings K1's stiffest mode, at h * "
                          f"lambda_max = {k1:.3g} alone, below {report.stable_limit:.3g})")
        raise SetupError(f"--driver franka: controller.sample_rate_hz: unstable with {_ticks(delay_budget)} "
                         f"(h * lambda_max = {report.worst_h_lambda:.3g} >= {report.stable_limit:.3g}, the limit at "
                         f"{delay_budget} tick{'s' if delay_budget > 1 else ''}): {report.message()}; "
                         + " and ".join(advice))
    if report.chatters:
        log.warning("controller: %s", report.message())
    if c.network.enabled and (line := weight_loop_warning(report)) is not None:
        log.warning("controller: %s", line)
    elif c.network.enabled and (scale := delay_step_scale(report)) < 1.0:
        log.warning("controller: controller.network: law (26)'s fixed-rate step scaled by %.3g for %s (its "
                    "stiffest mode's loop then stable below h * lambda_max = %.3g, against %.3g here; "
                    "docs/sampling.md, a delay of several ticks)", scale, _ticks(delay_budget),
                    weight_loop_limit(report.lag, report.command_delay, scale), report.worst_h_lambda)
    return replace(resolved, sampling=report)


def stiffness_cap(report, network: bool) -> Optional[float]:
    """The ``h lambda`` at which the controller on the Franka caps ``K1``'s
    modes at every sample (``slope_schedule.capped_stiffness``):
    ``DELAY_STEP_MARGIN`` of law (26)'s unscaled step's loop limit at the
    report's delay (of the held loop's own without the network), so that a
    configuration stiffer than the start (docs/sampling.md, "Along the
    path") keeps both loops stable; None without a drive, and where the
    step has no stable mode at all at that delay (its slow modes unstable
    on their own: ``weight_loop_warning`` says so)."""
    if report.lag is None:
        return None
    limit = weight_loop_limit(report.lag, report.command_delay) if network else report.stable_limit
    return DELAY_STEP_MARGIN * limit if limit > 0.0 else None


#: The cap may soften at most this share of K1's modes at the start pose
#: (the light ones); beyond it, it reaches the heavy modes the fitted K1 holds.
MAX_CAPPED_SHARE = 0.5


def check_capped_modes(resolved, report, along, delay_budget: int) -> None:
    """Says how many of ``K1``'s modes (``h lambda`` of ``M^-1 K1``) the
    cap softens at the start pose and at the path's stiffest point; refuses
    (:class:`~.errors.SetupError`, unless ``allow_unstable_sampling``) a cap
    that softens more than :data:`MAX_CAPPED_SHARE` of them at the start,
    naming the factor on ``K1`` that leaves no more than that above it."""
    robot, c, cap = resolved.robot, resolved.controller, report.stiffness_cap
    K1 = np.diag(np.asarray(c.K1, dtype=float))
    h = resolved.station_period

    def modes(q):
        return np.sort(h * np.linalg.eigvals(np.linalg.solve(robot.mass_matrix(q), K1)).real)[::-1]

    start = modes(robot.initial_positions)
    allowed = int(MAX_CAPPED_SHARE * robot.n)
    above = int(np.sum(start > cap))
    if above > allowed and not c.allow_unstable_sampling:
        factor = math.floor(1000.0 * cap / start[allowed]) / 1000.0
        raise SetupError(f"--driver franka: controller.K1: with {_ticks(delay_budget)} K1's modes are capped at h * "
                         f"lambda = {cap:.3g} at every sample, which softens {above} of its {robot.n} modes at the "
                         f"start pose (h * lambda {', '.join(f'{x:.3g}' for x in start[:above])}), more than the "
                         f"light ones the cap is for (docs/sampling.md, along the path): scale controller.K1 by "
                         f"{factor:.3f} or less, or a smaller --delay-budget")
    words = (f"{above} of {robot.n} at the start (the stiffest {start[0]:.3g}), "
             f"{int(np.sum(modes(along.q) > cap))} at the path's stiffest point (t = {along.time:.2f} s, "
             f"{along.h_lambda:.3g})")
    log.warning("controller: K1's modes capped at h * lambda = %.3g at every sample for %s (docs/sampling.md, "
                "along the path): %s", cap, _ticks(delay_budget), words)


# ---------------------------------------------------------------- the node

@dataclass
class FrankaControllerConfig(ControllerSideConfig):
    channels: FrankaControllerChannels = field(default_factory=FrankaControllerChannels)
    pose_timeout: float = DEFAULT_POSE_TIMEOUT  # s of the motion capture's silence: rest
    relatch_blend: float = DEFAULT_RELATCH_BLEND  # s: a resume's re-latch returns to the path over this
    #: Ticks between a status and the driver tick its answer acts at, for the
    #: sampling rule (``with_command_delay``): the protocol's own is 1; more
    #: for answers that reach the driver late (docs/sampling.md, "A delay of
    #: several ticks").  >= 1 (SetupError otherwise).
    delay_budget: int = 1

    def __post_init__(self):
        check_delay_budget(self.delay_budget)


class FrankaControllerNode(ControllerNodeBase):
    """The controller side on the driver's protocol (module docstring), on
    one DrakeLcm; ``clock`` stamps arrivals and sends (default
    ``time.monotonic``; tests inject one).  Otherwise as
    :class:`~.controller_side.ControllerNodeBase`: subscribes on construction,
    checkpoints, refuses and fails the same way."""

    silence = ("control is over (drake-franka-driver sends no last status: its loop ended, by a reflex, a refused "
               "command or the end of its run, or it was killed or cut off)")

    def __init__(self, scenario, lcm, config: Optional[FrankaControllerConfig] = None,
                 clock: Callable[[], float] = time.monotonic):
        config = config or FrankaControllerConfig()
        self.clock = clock
        self.relatch_reference = config.relatch_blend
        self.resting = False
        self.rest = None
        self.last_tau = None
        self._stamp_cache = None  # (stamp_us, task stamp) of the newest sample, fixed at its first use
        self._rest_began = 0.0  # task time of the current rest's start
        self._missed = ()  # task times of the missed samples to bridge after this answer
        super().__init__(scenario, lcm, config)
        sensor = self.resolved.sensor
        self.latency, self.fresh_age = float(sensor.config.latency), sensor.config.latency + 1.5 / sensor.config.rate_hz
        limiter = drive_limits(self.resolved)
        self.limit, self.max_step = limiter
        self.rest = RestCommand(self.robot, self.limit, self.max_step, self.period)

    # ------------------------------------------------------------ set-up

    def _prepare(self, scenario):
        self.period = franka_period(scenario, self.config.rate_hz)
        s, notes = franka_controller_scenario(scenario, self.config.delay_budget)
        resolved = resolve(s, warn=False)
        if resolved.robot.n != NDOF:
            raise SetupError(f"--driver franka: drake-franka-driver drives {NDOF} joints (kNdof), the scenario's arm "
                             f"has {resolved.robot.n}")
        return s, "; ".join(notes) or None, with_command_delay(resolved, self.config.delay_budget)

    def _subscribe(self):
        self.records.counts.update({name: 0 for name in FRANKA_COUNTERS})
        self.pairing = FrankaReceive(self.lcm, self.config.channels, self.records.counts, on_status=self._on_status,
                                     on_error=self._fail, active=lambda: self.active, clock=self.clock,
                                     latency=self.resolved.sensor.config.latency)

    def _held(self):
        """The subsystems whose states hold while the arm rests: the adaptive
        laws and the command limiter."""
        d = self.step.diagram
        held = [d.GetSubsystemByName(name) for name in ("estimator", "weight_adaptation") if d.HasSubsystemNamed(name)]
        torque = d.GetSubsystemByName("torque_controller") if d.HasSubsystemNamed("torque_controller") else None
        if torque is not None and torque.HasSubsystemNamed("command_limiter"):
            held.append(torque.GetSubsystemByName("command_limiter"))
        return held

    # ------------------------------------------------------------ the update

    def _task_stamp(self, stamp_us: int) -> float:
        """The capture time of the sample stamped ``stamp_us`` in task time,
        fixed at its first use (the alignment keeps moving; the predictor
        latches by stamp)."""
        if self._stamp_cache is None or self._stamp_cache[0] != stamp_us:
            self._stamp_cache = (stamp_us, self.pairing.capture_time(stamp_us) - self._origin_time)
        return self._stamp_cache[1]

    @property
    def _origin_time(self) -> float:
        return self.k_origin * self.period

    def _on_status(self, status, t_rx):
        cpu0 = time.thread_time()
        k = sample_index(status.robot_utime, self.period)
        newest = self.pairing.newest
        first = self.k_last is None
        if first:
            if (newest is None or not self.pairing.aligned
                    or k * self.period - self.pairing.capture_time(newest[0]) > self.fresh_age):
                self.counts["status_before_pose"] += 1
                return
            if not self._start_franka(status, newest[1], k):
                return
        elif not self._in_franka_sequence(status, k):
            return
        stamp_us, pose = newest
        t = (k - self.k_origin) * self.period
        stamp = self._task_stamp(stamp_us)
        silent = self.pairing.silence(k * self.period)
        resume = False
        if not self.resting and not first and silent > self.config.pose_timeout:
            self._enter_rest(t, status, silent)
        elif self.resting and silent <= 0.5 * self.config.pose_timeout:
            resume = True
        self.step.set_sample(t, status.joint_state, pose, first, stamp=min(stamp, t))
        if resume:
            self._resume(t)
        if self.resting:
            tau = self.rest.command(status.position, status.velocity)
            self.counts["rest_updates"] += 1
        else:
            tau = self.step.command()
            if not math.isfinite(tau.sum()):  # (a NaN or an infinity in any entry)
                self.diverged = True
                self._fail(f"non-finite torque at t = {t:.4f} s: {tau}")
                return
            clipped = np.minimum(np.maximum(tau, -self.limit), self.limit)
            if (clipped != tau).any():
                self.counts["clipped_commands"] += 1
            tau = clipped
        payload = encode_command(status.utime, tau)  # the status's wall-clock utime, echoed
        self.lcm.Publish(self.config.channels.command, payload)
        t_tx = self.clock()
        # the reference of this sample, evaluated for the command (the update below invalidates it)
        ep = float(np.linalg.norm(self.step.reference_position() - pose[:3]))
        self.last_command, self.k_last, self.last_receive, self.last_tau = payload, k, t_rx, tau
        # Off the critical path: the missed samples' held updates (the answer went first), then this one's.
        held = self._held() if self.resting else ()
        if self._missed:
            self.step.bridge(self._missed, keep=held, resume_at=t)
            self._missed = ()
        if self.resting and self.step.discrete:
            self.step.advance_discrete(held)
        else:
            self.step.advance((k + 1 - self.k_origin) * self.period, hold=False)
        self.step.prefetch((k + 1 - self.k_origin) * self.period)
        self.counts["updates"] += 1
        if self.checkpoints.due(self.counts["updates"]):
            self.write_checkpoint(status, pose)
        self.last_answered = (status, pose)
        self.records.record(status.utime, t_rx, t_tx, self.clock(), time.thread_time() - cpu0, ep, self.period)

    def _start_franka(self, status, pose, k) -> bool:
        """The start-up checks on the first status with a fresh pose; True to go on."""
        problem = None
        if status.num_joints != self.robot.n:
            problem = f"the status has {status.num_joints} joints, the scenario's arm {self.robot.n}"
        elif self.resume is not None:
            if status.robot_utime <= int(self.resume["utime"]):
                problem = (f"the robot's clock (robot_utime {status.robot_utime} us) is not past the checkpoint's "
                           f"({int(self.resume['utime'])} us): the robot restarted; pass --fresh")
            else:
                problem = check_resume_position(pose, self.resume, self.config)
        else:
            problem = check_fresh_start(status, pose, self.robot, self.config)
        return self._begin(problem, pose, k, "robot time")

    def _in_franka_sequence(self, status, k) -> bool:
        """A status after the first, by ``robot_utime``: newer than the last
        answered (a repeat gets the same command again, an older one is
        dropped), at the controller's rate (``StatusSpacing``); the missed
        samples' held updates (held while resting) left for after the answer,
        :data:`MAX_BRIDGED` of them at most (the others counted
        ``skipped_samples``).  Never refused for its grid."""
        if not self._next_sample(k):
            return False
        missed = self._missed_times(k) if k - self.k_last > 1 else ()
        if len(missed) > MAX_BRIDGED:
            self.counts["skipped_samples"] += len(missed) - MAX_BRIDGED
            missed = missed[-MAX_BRIDGED:]
        self._missed = missed
        return True

    def _enter_rest(self, t, status, silent):
        self.resting = True
        self._rest_began = t
        self.counts["rests"] += 1
        previous = self.last_tau if self.last_tau is not None else np.zeros(self.robot.n)
        self.rest.start(status.position, previous)
        log.warning("controller: t = %.4f s: no motion-capture sample for %.3f s: bringing the arm to rest (damping "
                    "and a joint hold), the adaptation held", t, silent)

    def _resume(self, t):
        """Control back: the path re-latched through the predicted pose now,
        the command limiter restarted from the last rest command."""
        self.resting = False
        self.counts["resumes"] += 1
        d, ctx = self.step.diagram, self.step.context
        torque = d.GetSubsystemByName("torque_controller") if d.HasSubsystemNamed("torque_controller") else None
        if torque is not None and torque.HasOutputPort("predicted_pose"):  # the sample carried to now
            pose = torque.GetOutputPort("predicted_pose").Eval(torque.GetMyContextFromRoot(ctx)).copy()
        else:
            pose = self.pairing.newest[1]
        moved = d.GetSubsystemByName("relatched_reference")
        moved.relatch(moved.GetMyMutableContextFromRoot(ctx), pose)
        if torque is not None and torque.HasSubsystemNamed("command_limiter"):
            limiter = torque.GetSubsystemByName("command_limiter")
            limiter.restart_from(limiter.GetMyMutableContextFromRoot(ctx), self.last_tau,
                                 held_for=t - self._rest_began)
        log.warning("controller: t = %.4f s: the motion capture is back: control resumes, the path re-latched "
                    "through the arm's pose (back on the path in %g s)", t, self.config.relatch_blend)

    def spin(self, idle_exit: float = DEFAULT_IDLE_EXIT, start_timeout: float = 0.0, should_stop=None,
             busy_wait: bool = False) -> dict:
        """As :meth:`ControllerNodeBase.spin`, answering after each wait only the
        newest status that came (:class:`FrankaReceive`'s ``defer``)."""
        self.pairing.defer = True
        try:
            return super().spin(idle_exit=idle_exit, start_timeout=start_timeout, should_stop=should_stop,
                                busy_wait=busy_wait)
        finally:
            self.pairing.defer = False
            self.pairing.pending = None

    def _after_handle(self):
        """Everything that came, then the newest status answered; again while
        more came meanwhile (a long update: the first builds the path)."""
        for _ in range(100):
            for _ in range(10000):
                if self.lcm.HandleSubscriptions(0) <= 0:
                    break
            if self.pairing.pending is None or not self.active:
                break
            self.pairing.flush()
        if self.last_receive is not None and self.pairing.last_arrival is not None:  # silence: no status at all
            self.last_receive = max(self.last_receive, self.pairing.last_arrival)

    def checkpoint_data(self, status, pose) -> dict:
        data = super().checkpoint_data(status, pose)
        data["utime"] = status.robot_utime  # the robot's clock (the wall clock is not the arm's)
        data["wall_utime"] = status.utime
        return data

    def report(self) -> dict:
        out = super().report()
        out.update({"driver": "franka", "resting": self.resting, "pose_timeout": self.config.pose_timeout,
                    "alignment": self.pairing.alignment()})
        return out


def drive_limits(resolved):
    """The command limiter's limits (the drives' less its margin): per joint
    ``(torque limit, step per sample)``."""
    drives = resolved.actuators
    keep = 1.0 - LIMIT_MARGIN
    return (keep * np.asarray(drives.torque_limits, dtype=float),
            keep * np.asarray(drives.torque_rate_limits, dtype=float) * min(resolved.station_period,
                                                                            drives.drive_period))
