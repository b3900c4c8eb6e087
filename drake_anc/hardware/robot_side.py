"""The robot side: the simulated arm as a Panda driver on LCM, its station
paced in real time (:class:`RealTimePacer`), the commands received
(:class:`CommandInbox`), validated, held, timed out and braked
(:class:`CommandGuard`, :class:`BrakeDamping`), the status published with the
guard's mode (:class:`StatusPublisher`); :func:`build_robot_side` builds it
around ``make_station`` and :class:`RobotSide` runs it (its report,
``controller_lost``, ``announce_end``).

See docs/hardware.md, "The robot side" (the diagram, one tick, what is never
applied, the brake, the gravity convention) and "Messages"."""

from __future__ import annotations

import copy
import json
import logging
import time
from dataclasses import dataclass, field
from typing import Dict, List, Optional

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import Rgba
from pydrake.lcm import DrakeLcm
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import BasicVector, DiagramBuilder, EventStatus, LeafSystem
from pydrake.systems.lcm import LcmScopeSystem
from pydrake.systems.primitives import LogVectorOutput, Multiplexer

from .. import scenario as sc
from ..controller.trajectory import trajectory_from_config
from ..outputs.files import json_safe
from ..outputs.metrics import steady_window
from ..outputs.playback import arm_points, frame_camera, prepare_scene
from ..resolution import resolve
from ..station import make_station
from ..station.robot_station import GravityTorque
from .errors import NoAnswer, SetupError
from .messages import (REJECT_REASONS, ROBOT_MODE_BRAKING, ROBOT_MODE_ENDED, ROBOT_MODE_IDLE, ROBOT_MODE_MOVE,
                       Channels, check_command, decode_command, encode_status, peek_utime, stamp)
from .telemetry import RobotTelemetry, write_npz

log = logging.getLogger("drake_anc.hardware.robot")

WAITING, RUNNING, BRAKING = 0, 1, 2
MODE_NAMES = {WAITING: "waiting", RUNNING: "running", BRAKING: "braking"}
#: The status's ``robot_mode`` for each guard mode (``messages`` module docstring).
ROBOT_MODES = {WAITING: ROBOT_MODE_IDLE, RUNNING: ROBOT_MODE_MOVE, BRAKING: ROBOT_MODE_BRAKING}

#: The guard's counters (its ``counters`` output, in this order).
#: received         messages taken from the inbox (or the ``messages`` input)
#: applied          valid commands that became the held torque
#: superseded       valid commands replaced by a newer one in the same update
#: late_applied     applied commands that answered an older status than the current one
#: deadline_misses  updates while running without the answer to the current status
#: brake_events     transitions into braking
#: braking_steps, waiting_steps   updates spent braking / waiting for a first command
#: overflow         messages dropped because the inbox was full
#: and one counter per ``messages.REJECT_REASONS``.
COUNTERS = ("received", "applied", "superseded", "late_applied", "deadline_misses", "brake_events",
            "braking_steps", "waiting_steps", "overflow") + REJECT_REASONS


class CommandInbox:
    """Every message on the command channel, with its arrival time
    (``time.monotonic()``, the machine-wide ``CLOCK_MONOTONIC``).

    The LCM handler only stores the bytes (it must never raise into LCM's C
    code); validation is the guard's.  ``newest_seen`` is the largest
    ``utime`` of anything received (unvalidated: it only tells the pacer it
    may stop polling).  At most ``capacity`` messages wait between two
    updates; the rest are dropped and counted (``overflow``)."""

    def __init__(self, lcm, channel: str, capacity: int = 10000):
        self.lcm = lcm
        self.channel = channel
        self.capacity = int(capacity)
        self._items: list = []
        self.overflow = 0
        self.newest_seen = -1
        lcm.Subscribe(channel, self._on_message)

    def _on_message(self, data):
        try:
            if len(self._items) >= self.capacity:
                self.overflow += 1
                return
            payload = bytes(data)
            self._items.append((payload, time.monotonic()))
            utime = peek_utime(payload)
            if utime is not None and utime > self.newest_seen:
                self.newest_seen = utime
        except BaseException:  # noqa: BLE001 - never raise into LCM's C code
            self.overflow += 1

    def push(self, payload: bytes, arrival: Optional[float] = None):
        """As if ``payload`` had been received (tests, tools)."""
        self._items.append((bytes(payload), time.monotonic() if arrival is None else arrival))

    def drain(self, until: Optional[float] = None):
        """The messages received since the last drain, oldest first, and the
        number dropped meanwhile; with ``until``, only those that arrived by
        then (the others wait for the next drain)."""
        items, self._items = self._items, []
        if until is not None:
            self._items = [item for item in items if item[1] > until]
            items = [item for item in items if item[1] <= until]
        dropped, self.overflow = self.overflow, 0
        return items, dropped

    def pending(self):
        return list(self._items)

    def pump(self, timeout_ms: int = 0, limit: int = 10000) -> int:
        """Handles the LCM messages waiting on this process's DrakeLcm (every
        subscription of it, not only the inbox's), waiting up to
        ``timeout_ms`` for the first; returns how many."""
        total = n = self.lcm.HandleSubscriptions(int(timeout_ms))
        while n > 0 and total < limit:
            n = self.lcm.HandleSubscriptions(0)
            total += n
        return total


class InlinePump:
    """No real time: at each update, handle what LCM has (in one process
    over ``memq://`` this runs the controller's handlers, whose commands are
    then handled too), and go on at once."""

    def __init__(self, inbox: CommandInbox):
        self.inbox = inbox

    def start(self, t0: float = 0.0):
        pass

    def wait(self, t: float, now_utime: int) -> float:
        self.inbox.pump()
        return 0.0


class RealTimePacer:
    """Keeps the simulation at real time: :meth:`wait` returns when the wall
    clock reaches simulated time ``t`` (from :meth:`start`), pumping LCM
    every ``poll`` seconds until the answer to the current status is in,
    then sleeping, and spinning (pumping) the last ``spin`` seconds for a
    precise tick.  ``poll = 0``: no polling, sleep to the spin at once (less
    CPU; arrival stamps then only resolve the tick).  Returns how late the
    tick is (s; 0 when on time)."""

    def __init__(self, inbox: CommandInbox, poll: float = 0.0, spin: float = 5e-5):
        self.inbox = inbox
        self.poll = float(poll)
        self.spin = float(spin)
        self.origin = None

    def start(self, t0: float = 0.0):
        self.origin = time.monotonic() - t0

    def wait(self, t: float, now_utime: int) -> float:
        if self.origin is None:
            self.start(t)
        deadline = self.origin + t
        inbox = self.inbox
        while True:
            inbox.pump()
            remaining = deadline - time.monotonic()
            if remaining <= 0.0:
                return -remaining
            answered = inbox.newest_seen >= now_utime
            if answered or self.poll <= 0.0:
                if remaining > self.spin:
                    time.sleep(remaining - self.spin)
                while time.monotonic() < deadline:
                    if inbox.newest_seen < now_utime:
                        inbox.pump()
                inbox.pump()
                return 0.0
            if remaining > self.spin + self.poll:
                time.sleep(self.poll)


class CommandGuard(LeafSystem):
    """Validates, holds and times out the commanded torque (module docstring).

    .. pydrake_system::

        name: CommandGuard
        input_ports:
        - joint_state
        - messages
        output_ports:
        - actuation
        - commanded_torque
        - guard_status
        - counters

    Input ports:
        joint_state  ``[q; v]`` (2n), for the braking law and gravity.
        messages     (abstract, optional) raw ``lcmt_panda_command`` bytes
                     received since the previous update, as a list; for tests
                     and other feeds.  A value left fixed is received again
                     at every update.  The production feed is ``inbox``.
    Output ports:
        actuation         torque to the station (n): the held command (plus
                          ``g(q)`` with ``gravity_compensation``), or the brake.
        commanded_torque  the held command, or ``-D v`` while braking or
                          waiting (n; what the status reports as desired torque).
        guard_status      ``[mode, applied_utime, newest_valid_utime]``
                          (mode 0 waiting, 1 running, 2 braking; -1: none yet).
        counters          :data:`COUNTERS`.

    State: one discrete vector ``[mode, applied_utime, newest_utime, tau (n),
    counters]`` written by a periodic unrestricted update at ``period``
    (offset 0).  ``pacer`` (optional) is called at the start of each update
    (real time, LCM pumping); ``telemetry`` records wall-clock stamps.
    ``torque_limit`` (n, or None): a command with a larger ``|torque|`` on
    any joint is refused (``over_limit``) like any other bad command."""

    def __init__(self, num_joints, period, timeout, damping, gravity=None, *, gravity_compensation=False,
                 brake_holds_gravity=True, resume_after_brake=True, inbox=None, pacer=None, telemetry=None,
                 torque_limit=None):
        super().__init__()
        n = self._n = int(num_joints)
        self._period = float(period)
        self._timeout_us = float(timeout) * 1e6
        if callable(damping):  # q -> the (n, n) damping matrix, e.g. BrakeDamping
            self._D = damping
        else:
            diagonal = np.broadcast_to(np.asarray(damping, dtype=float), (n,)).copy()
            if np.any(diagonal < 0) or not np.all(np.isfinite(diagonal)):
                raise SetupError(f"brake damping must be finite and >= 0, got {diagonal}")
            self._D = lambda q, D=np.diag(diagonal): D
        if (gravity_compensation or brake_holds_gravity) and gravity is None:
            raise SetupError("gravity compensation needs the gravity torque function")
        self._gravity = gravity
        self._add_gravity = bool(gravity_compensation)
        self._hold_gravity = bool(brake_holds_gravity)
        self._resume = bool(resume_after_brake)
        self._inbox, self._pacer, self._telemetry = inbox, pacer, telemetry
        self.torque_limit = None if torque_limit is None else np.broadcast_to(
            np.asarray(torque_limit, dtype=float), (n,)).copy()
        self._counter_index = {name: 3 + n + i for i, name in enumerate(COUNTERS)}
        x0 = np.zeros(3 + n + len(COUNTERS))
        x0[0], x0[1], x0[2] = WAITING, -1, -1
        self._joint_state = self.DeclareVectorInputPort("joint_state", 2 * n)
        self._messages = self.DeclareAbstractInputPort("messages", AbstractValue.Make([]))
        self._xd = self.DeclareDiscreteState(BasicVector(x0))
        self.DeclarePeriodicUnrestrictedUpdateEvent(self._period, 0.0, self._update)
        xd, u = {self.discrete_state_ticket(self._xd)}, self._joint_state.ticket()
        self.DeclareVectorOutputPort("actuation", n, self._calc_actuation, prerequisites_of_calc=xd | {u})
        self.DeclareVectorOutputPort("commanded_torque", n, self._calc_commanded, prerequisites_of_calc=xd | {u})
        self.DeclareVectorOutputPort("guard_status", 3, self._calc_status, prerequisites_of_calc=xd)
        self.DeclareVectorOutputPort("counters", len(COUNTERS), self._calc_counters, prerequisites_of_calc=xd)

    # ------------------------------------------------------------ queries

    def damping(self, q) -> np.ndarray:
        """The brake's damping matrix ``D(q)`` (n x n)."""
        return np.array(self._D(np.asarray(q, dtype=float)), dtype=float)

    def counters(self, context) -> Dict[str, int]:
        x = context.get_discrete_state(self._xd).get_value()
        return {name: int(x[i]) for name, i in self._counter_index.items()}

    def mode(self, context) -> str:
        return MODE_NAMES[int(context.get_discrete_state(self._xd).get_value()[0])]

    def applied_utime(self, context) -> int:
        return int(context.get_discrete_state(self._xd).get_value()[1])

    # ------------------------------------------------------------ outputs

    def _brake(self, q, v):
        tau = -self._D(q) @ v
        if self._hold_gravity:
            tau = tau + self._gravity(q)
        return tau

    def _calc_actuation(self, context, output):
        x = context.get_discrete_state(self._xd).get_value()
        n = self._n
        state = self._joint_state.Eval(context)
        q, v = state[:n], state[n:]
        if x[0] == RUNNING:
            tau = x[3:3 + n]
            output.SetFromVector(tau + self._gravity(q) if self._add_gravity else tau)
        else:
            output.SetFromVector(self._brake(q, v))

    def _calc_commanded(self, context, output):
        x = context.get_discrete_state(self._xd).get_value()
        n = self._n
        if x[0] == RUNNING:
            output.SetFromVector(x[3:3 + n])
        else:
            state = self._joint_state.Eval(context)
            output.SetFromVector(-self._D(state[:n]) @ state[n:])

    def _calc_status(self, context, output):
        output.SetFromVector(context.get_discrete_state(self._xd).get_value()[:3])

    def _calc_counters(self, context, output):
        output.SetFromVector(context.get_discrete_state(self._xd).get_value()[3 + self._n:])

    # ------------------------------------------------------------ events

    def _update(self, context, state):
        t = context.get_time()
        now = stamp(t)  # the utime of the status published for this step
        lateness = self._pacer.wait(t, now) if self._pacer is not None else 0.0
        wall = time.monotonic()
        messages, dropped = self._inbox.drain() if self._inbox is not None else ([], 0)
        if self._messages.HasValue(context):
            messages = messages + [(m, wall) for m in self._messages.Eval(context)]
        x = context.get_discrete_state(self._xd).get_value().copy()
        n, c = self._n, self._counter_index
        mode = int(x[0])
        x[c["overflow"]] += dropped
        self._take_newest_valid(x, messages, now, wall, t)
        applied = int(x[1])
        if applied < 0:
            new_mode = WAITING
        elif now - applied > self._timeout_us:
            new_mode = BRAKING
        elif mode == BRAKING and not self._resume:
            new_mode = BRAKING
        else:
            new_mode = RUNNING
        if new_mode == BRAKING:
            x[3:3 + n] = 0.0  # the commanded torque is dropped
            x[c["braking_steps"]] += 1
            if mode != BRAKING:
                x[c["brake_events"]] += 1
                log.warning("robot: t = %.4f s: the newest valid command answers the status of t = %.4f s, "
                            "older than the %.1f ms timeout: braking", t, applied * 1e-6, self._timeout_us * 1e-3)
        elif new_mode == WAITING:
            x[c["waiting_steps"]] += 1
        else:
            if applied < now:
                x[c["deadline_misses"]] += 1
            if mode == BRAKING:
                log.warning("robot: t = %.4f s: fresh commands again: braking ends", t)
        x[0] = new_mode
        state.get_mutable_discrete_state(self._xd).SetFromVector(x)
        if self._telemetry is not None:
            self._telemetry.updates.append((now, wall, lateness, new_mode, applied))
        return EventStatus.Succeeded()

    def _warn_over_limit(self, payload, t):
        """The first command refused for a torque over the limit, said once."""
        torque = decode_command(payload)[1]
        joint = int(np.argmax(np.abs(torque) / self.torque_limit))
        log.warning("robot: t = %.4f s: refusing a command of %.4g N m on joint %d, beyond its limit of %.4g N m "
                    "(such commands are counted as over_limit)", t, torque[joint], joint + 1,
                    self.torque_limit[joint])

    def _take_newest_valid(self, x, messages, now, wall, t):
        """Validates ``messages`` (each counted by reason) and makes the
        newest valid one the held command, in the state vector ``x``."""
        n, c = self._n, self._counter_index
        newest = int(x[2])
        best = None
        for payload, arrival in messages:
            x[c["received"]] += 1
            try:
                reason, utime, torque = check_command(payload, n, newest, now, self.torque_limit)
            except Exception:  # noqa: BLE001 - check_command raises nothing; belt and braces
                reason, utime, torque = "undecodable", None, None
            if reason is not None:
                if reason == "over_limit" and not x[c[reason]]:
                    self._warn_over_limit(payload, t)
                x[c[reason]] += 1
                continue
            if best is not None:
                x[c["superseded"]] += 1
            best = (utime, torque, arrival)
            newest = utime
        x[2] = newest
        if best is not None:
            utime, torque, arrival = best
            x[1] = utime
            x[3:3 + n] = torque
            x[c["applied"]] += 1
            if utime < now:
                x[c["late_applied"]] += 1
            if self._telemetry is not None:
                self._telemetry.applied.append((utime, arrival, wall))


class StatusPublisher(LeafSystem):
    """Publishes the status every period (and when forced).

    .. pydrake_system::

        name: StatusPublisher
        input_ports:
        - joint_state
        - torque_commanded
        - torque_measured
        - guard_status

    The fields
    Drake's ``PandaStatusSender`` fills, plus ``robot_mode`` from the guard's
    mode (:data:`ROBOT_MODES`), encoded by ``messages.encode_status``
    (Drake's sender has no input for the mode, and its message is opaque to
    Python).  With ``telemetry`` it first records ``(utime,
    time.monotonic())``: added to the diagram before the pose's publisher (a
    Diagram dispatches publish events in subsystem order), the stamp is
    taken just before the status and the pose go out, so a latency measured
    from it includes their encoding and sending.  (After them, the stamp
    would be late whenever the receiving controller, woken by the packet,
    preempts the robot on a busy core.)

    Input ports: ``joint_state`` (2n), ``torque_commanded`` (n),
    ``torque_measured`` (n), ``guard_status`` (3, the guard's)."""

    def __init__(self, num_joints, period, lcm, channel, telemetry=None):
        super().__init__()
        n = self._n = int(num_joints)
        self._lcm, self._channel, self._telemetry = lcm, channel, telemetry
        self._joint_state = self.DeclareVectorInputPort("joint_state", 2 * n)
        self._commanded = self.DeclareVectorInputPort("torque_commanded", n)
        self._measured = self.DeclareVectorInputPort("torque_measured", n)
        self._guard = self.DeclareVectorInputPort("guard_status", 3)
        self.DeclarePeriodicPublishEvent(period, 0.0, self._publish)
        self.DeclareForcedPublishEvent(self._publish)

    def _publish(self, context):
        utime = stamp(context.get_time())
        if self._telemetry is not None:
            self._telemetry.status.append((utime, time.monotonic()))
        self._lcm.Publish(self._channel, self._encode(context, utime, ROBOT_MODES[int(self._guard.Eval(context)[0])]))
        return EventStatus.Succeeded()

    def publish_end(self, context, copies: int = 3):
        """The last status (``robot_mode = kUserStopped``, ``messages``
        module docstring), ``copies`` times (UDP may lose one); not recorded
        in the telemetry."""
        payload = self._encode(context, stamp(context.get_time()), ROBOT_MODE_ENDED)
        for _ in range(copies):
            self._lcm.Publish(self._channel, payload)

    def _encode(self, context, utime, robot_mode) -> bytes:
        n = self._n
        x = self._joint_state.Eval(context)
        return encode_status(utime, x[:n], x[n:], self._commanded.Eval(context), self._measured.Eval(context),
                             robot_mode)


class BrakeDamping:
    """``q -> c(q) diag(M(q0)) / time_constant`` of the robot side's own (true)
    plant: each joint's velocity decays with ``time_constant`` at the start
    pose, and ``c(q) <= 1`` is the largest scale with ``h lambda_max(M(q)^-1
    D) <= target`` (one symmetric eigenvalue problem per braking step), so
    the brake held over a step of ``h`` stays stable where the arm has a mode
    much lighter than its joints' own inertias (the explicit-step limit is 2)."""

    def __init__(self, plant, time_constant, period, target=1.0):
        self._plant = plant
        self._context = plant.CreateDefaultContext()
        self._D0 = np.diag(plant.CalcMassMatrix(self._context)) / float(time_constant)
        self._sqrt = np.sqrt(self._D0)
        self._limit = float(target) / float(period)

    def __call__(self, q):
        n = self._D0.size
        if not np.all(np.isfinite(q)):
            return np.zeros((n, n))  # a diverged simulation; the monitor stops it
        self._plant.SetPositions(self._context, q)
        M = self._plant.CalcMassMatrix(self._context)
        # lambda(M^-1 D) = lambda(D^1/2 M^-1 D^1/2), symmetric
        stiffest = float(np.linalg.eigvalsh(self._sqrt[:, None] * np.linalg.inv(M) * self._sqrt[None, :])[-1])
        return min(1.0, self._limit / stiffest) * np.diag(self._D0)


@dataclass
class RobotSideConfig:
    """The robot side's options (module docstring); ``main`` sets them from
    the command line."""

    rate_hz: float = 1000.0
    timeout: float = 0.005  # s; a few periods
    brake_time_constant: float = 0.02  # s
    brake_damping: List[float] = field(default_factory=list)  # N m s/rad, one or per joint; empty: BrakeDamping
    brake_holds_gravity: bool = True
    gravity_compensation: bool = False
    resume_after_brake: bool = True
    wait_for_controller: bool = True
    handshake_timeout: float = 60.0  # wall s; 0: wait forever
    republish_period: float = 0.1  # wall s, while waiting
    channels: Channels = field(default_factory=Channels)
    log_period: Optional[float] = None  # s; None: the scenario's
    poll: float = 0.0  # s, the pacer's polling interval (0: none)
    spin: float = 5e-5  # s, the pacer's final spin
    #: Commands beyond this multiple of the model file's effort limits are
    #: refused (0: no limit); the paper's Section V commands up to 7.6 times
    #: the PUMA's wrist limits in its start transient.
    torque_limit_factor: float = 20.0
    #: A run that ends with no valid command for this long (simulated s, as
    #: long in wall time) lost its controller (:meth:`RobotSide.controller_lost`).
    controller_lost_after: float = 0.5
    #: Publish the true tool pose ``[p_WE; q_WE]`` on ``channels.ground_truth``
    #: every period, with the status's ``utime`` (a motion capture's input).
    ground_truth: bool = False

    def validate(self):
        """Raises :class:`~.errors.SetupError` naming a field out of range."""
        if not self.torque_limit_factor >= 0:
            raise SetupError(f"torque_limit_factor must be >= 0, got {self.torque_limit_factor}")
        if not self.controller_lost_after > 0:
            raise SetupError(f"controller_lost_after must be > 0, got {self.controller_lost_after}")
        if not self.rate_hz > 0:
            raise SetupError(f"rate_hz must be > 0, got {self.rate_hz}")
        if not self.timeout > 0:
            raise SetupError(f"timeout must be > 0, got {self.timeout}")
        if not self.brake_time_constant > 0:
            raise SetupError(f"brake_time_constant must be > 0, got {self.brake_time_constant}")
        if self.ground_truth and len(self.channels.ground_truth) > 63:
            raise SetupError(f"the ground truth's channel {self.channels.ground_truth!r} is longer than LCM's 63 "
                             f"characters; give a shorter channel prefix")


@dataclass
class RobotSide:
    """The robot side's diagram and its parts (:func:`build_robot_side`)."""

    diagram: object
    station: object
    guard: CommandGuard
    inbox: CommandInbox
    pacer: object
    config: RobotSideConfig
    scenario: object
    logger: object
    log_layout: list
    telemetry: Optional[RobotTelemetry]
    publishers: tuple = ()
    simulator: Optional[Simulator] = None
    diverged: Optional[str] = None
    pickup: Optional[PayloadPickup] = None  # robot.pickup on the way (set from the station)

    def __post_init__(self):
        if self.pickup is None:
            self.pickup = PayloadPickup(self.station)

    @property
    def period(self) -> float:
        return 1.0 / self.config.rate_hz

    @property
    def context(self):
        return self.simulator.get_context()

    def guard_context(self):
        return self.guard.GetMyContextFromRoot(self.context)

    def counters(self) -> Dict[str, int]:
        return self.guard.counters(self.guard_context())

    def mode(self) -> str:
        return self.guard.mode(self.guard_context())

    def logs(self) -> Dict[str, np.ndarray]:
        data = self.logger.FindLog(self.context)
        out = {"t": data.sample_times().copy()}
        values = data.data().T
        start = 0
        for name, size in self.log_layout:
            out[name] = values[:, start:start + size].copy()
            start += size
        return out

    def initialize(self):
        """The Simulator (status of ``t = 0`` published), not yet started."""
        if self.simulator is None:
            self.simulator = Simulator(self.diagram)
            self.simulator.set_target_realtime_rate(0.0)  # the pacer keeps real time
            self.simulator.set_monitor(self._monitor)
            self.simulator.Initialize()
        return self.simulator

    def _monitor(self, root_context):
        """Stops the run when the simulated arm diverges (a non-finite state
        or a joint faster than the scenario's ``max_joint_speed``): finite
        but destabilising commands can do that to a simulation, where a real
        arm would trip a reflex.  Messages never stop the robot side; a
        dead simulation does, with this message (``diverged``)."""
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

    def handshake(self) -> float:
        """Holds the clock at 0, republishing the first status, until a
        valid command answers it; returns the wall seconds waited."""
        self.initialize()
        cfg = self.config
        n = self.station.robot.n
        limit = self.guard.torque_limit
        start = last = time.monotonic()
        while True:
            self.inbox.pump(timeout_ms=10)
            if any(check_command(p, n, -1, 0, limit)[0] is None for p, _ in self.inbox.pending()):
                break
            now = time.monotonic()
            if now - last >= cfg.republish_period:
                self.republish()
                last = now
            if cfg.handshake_timeout > 0 and now - start > cfg.handshake_timeout:
                raise NoAnswer(f"no valid command answered the robot's first status within "
                               f"{cfg.handshake_timeout} s: {self._arrived_instead()}")
        return time.monotonic() - start

    def _arrived_instead(self) -> str:
        """What the inbox holds instead of a valid answer to the first status."""
        n = self.station.robot.n
        pending = self.inbox.pending()
        reasons = {}
        for payload, _ in pending:
            reason = check_command(payload, n, -1, 0, self.guard.torque_limit)[0]
            reasons[reason] = reasons.get(reason, 0) + 1
        channel, url = self.inbox.channel, self.inbox.lcm.get_lcm_url()
        if not pending and not self.inbox.overflow:
            return f"nothing arrived on {channel} (is the controller running on {url!r}?)"
        told = ", ".join(f"{reason} {count}" for reason, count in sorted(reasons.items()))
        overflow = f", and {self.inbox.overflow} more dropped (the inbox was full)" if self.inbox.overflow else ""
        return f"{len(pending)} messages arrived on {channel}, none usable ({told}){overflow}"

    def republish(self):
        """Publishes the current status and pose again (the guard stamps it),
        nothing else (the log is not forced)."""
        for system in self.publishers:
            system.ForcedPublish(system.GetMyContextFromRoot(self.context))

    def run(self, duration: float, report_period: float = 1.0, should_stop=None) -> dict:
        """Runs to simulated ``duration`` (handshake first when configured),
        logging a report line every ``report_period`` simulated seconds;
        ``should_stop()`` is asked between them.  Returns :meth:`report`."""
        simulator = self.initialize()
        if self.config.wait_for_controller and self.context.get_time() == 0.0:
            waited = self.handshake()
            log.info("robot: controller answered after %.2f s; starting", waited)
        self.pacer.start(self.context.get_time())
        t = self.context.get_time()
        while t < duration - 1e-12 and self.diverged is None:
            t = min(duration, t + report_period)
            self.pickup.advance(simulator, t, lambda: self.diverged is not None)
            log.info("robot: %s", self.summary_line())
            if should_stop is not None and should_stop():
                break
        return self.report()

    def summary_line(self) -> str:
        c = self.counters()
        rejected = {r: c[r] for r in REJECT_REASONS if c[r]}
        return (f"t = {self.context.get_time():.3f} s, {self.mode()}, applied {c['applied']}, deadline misses "
                f"{c['deadline_misses']}, brake events {c['brake_events']}, rejected {rejected or 0}")

    def position_error(self):
        """``(t, |pd(t) - p(t)|)`` over the log: the measured position against
        the scenario's path (built, as the controller builds it, from the
        arm's start pose)."""
        logs = self.logs()
        pd = path_positions(self.scenario, self.station.robot, logs["t"])
        return logs["t"], np.linalg.norm(pd - logs["measured_pose"][:, :3], axis=1)

    def tracking(self, steady_after: float = 5.0) -> dict:
        """RMS and peak position error (m) after ``steady_after`` (the whole
        run if it ends before), as the simulation summaries give them."""
        t, e = self.position_error()
        window, keep, _ = steady_window(t, steady_after)
        e = e[keep]
        e = e[np.isfinite(e)]
        if not len(e):
            return {"after_s": window, "samples": 0}
        return {"after_s": window, "samples": int(len(e)), "position_error_rms_m": float(np.sqrt(np.mean(e * e))),
                "position_error_peak_m": float(e.max())}

    def controller_lost(self):
        """Why the run ended without its controller, or None: no valid
        command for the last ``controller_lost_after`` s of the run (the
        controller died, hung or was cut off: the arm braked), or no valid
        command at all; with the commands refused in the run."""
        t = self.context.get_time()
        applied = self.guard.applied_utime(self.guard_context())
        counters = self.counters()
        refused = ", ".join(f"{reason} {counters[reason]}" for reason in REJECT_REASONS if counters[reason])
        refused = f" (commands refused in the run: {refused})" if refused else ""
        if applied < 0:
            return f"no controller answered in the {t:.3f} s of the run: the arm braked throughout{refused}"
        silent = t - applied * 1e-6
        if silent <= self.config.controller_lost_after:
            return None
        return (f"the controller stopped answering at t = {applied * 1e-6:.3f} s: no valid command for the last "
                f"{silent:.3f} s of the run, the arm braked{refused}")

    def announce_end(self):
        """Tells the controller that the run is over: the last status
        (``StatusPublisher.publish_end``)."""
        for system in self.publishers:
            if isinstance(system, StatusPublisher):
                system.publish_end(system.GetMyContextFromRoot(self.context))

    def report(self) -> dict:
        limit = self.guard.torque_limit
        out = {"time": self.context.get_time(), "mode": "diverged" if self.diverged else self.mode(),
               "counters": self.counters(), "rate_hz": self.config.rate_hz, "timeout": self.config.timeout,
               "diverged": self.diverged, "controller_lost": self.controller_lost(),
               "torque_limit": None if limit is None else limit.tolist()}
        try:
            out["tracking"] = self.tracking()
        except Exception as e:  # a report never costs the run: say why it is missing
            out["tracking"] = {"error": str(e)}
        if self.telemetry is not None:
            out["latency"] = self.telemetry.latency()
            updates = self.telemetry.arrays()["updates"]
            if len(updates):
                out["tick_lateness_max"] = float(updates[:, 2].max())
                out["ticks_late_over_period"] = int(np.sum(updates[:, 2] > self.period))
        return out


#: Ticks a scratch copy of a real-time side runs before the real one starts
#: (:func:`warm_up_side`).
WARM_UP_TICKS = 20


class PayloadPickup:
    """``robot.pickup`` on a robot side: :meth:`advance` is the side's
    ``AdvanceTo``, stopping at the pickup's time on the way to set the
    payload's mass there, as the in-diagram run does
    (``run.simulate_closed_loop``), once."""

    def __init__(self, station):
        self.station = station
        self.pending = getattr(station, "pickup", None)  # (time, mass), or None (none, or done)

    def advance(self, simulator, t: float, stopped=lambda: False) -> None:
        """``AdvanceTo(t)``; ``stopped()``: the run ended on the way (its
        monitor stopped it: no later step, no pick-up)."""
        pending = self.pending
        if pending is not None and pending[0] <= t:
            simulator.AdvanceTo(pending[0])
            if stopped() or simulator.get_context().get_time() < pending[0] - 1e-12:
                return
            self.station.set_payload_mass(simulator.get_mutable_context(), pending[1])
            log.info("robot: t = %.3f s: payload of %.3g kg picked up", pending[0], pending[1])
            self.pending = None
        simulator.AdvanceTo(t)


def warm_up_side(build, scenario, config, period: float) -> None:
    """Builds a side again on an in-memory LCM (``memq://``: nothing leaves
    the process), not in real time, and runs it :data:`WARM_UP_TICKS` ticks:
    numba's kernels loaded and the first evaluations made, so that the real
    side's first ticks keep time (cold, its first tick took 20 ms and its
    ninth 14 ms on the Panda: ticks a real arm never loses).

    Args:
        build: :func:`build_robot_side` or ``franka_driver.build_franka_side``.
        scenario: the side's scenario.
        config: the side's config (copied; its channels are kept, on the
            scratch LCM).
        period: the side's tick (s).
    """
    side = build(scenario, DrakeLcm("memq://"), copy.deepcopy(config), realtime=False, telemetry=False)
    side.initialize().AdvanceTo(WARM_UP_TICKS * period)


def build_robot_side(scenario, lcm, config: Optional[RobotSideConfig] = None, *, realtime: bool = True,
                     telemetry: bool = True, meshcat=None) -> RobotSide:
    """The robot side of ``scenario`` on ``lcm`` (module docstring).

    ``realtime``: pace with :class:`RealTimePacer` (two processes), or with
    :class:`InlinePump` (as fast as it goes: one process over ``memq://``,
    where pumping LCM runs the controller in the same thread).  ``meshcat``:
    draw the arm live there, with the scenario's path (red) and the camera
    on both."""
    cfg = config or RobotSideConfig()
    cfg.validate()
    resolved = resolve(scenario)
    robot = resolved.robot
    n = robot.n
    h = 1.0 / cfg.rate_hz
    if realtime:
        warm_up_side(build_robot_side, scenario, cfg, h)
    station = make_station(resolved, time_step=h, meshcat=meshcat)
    if meshcat is not None:
        show_path(meshcat, resolved.scenario, station)
    builder = DiagramBuilder()
    builder.AddNamedSystem("station", station)

    inbox = CommandInbox(lcm, cfg.channels.command)
    pacer = RealTimePacer(inbox, cfg.poll, cfg.spin) if realtime else InlinePump(inbox)
    record = RobotTelemetry() if telemetry else None
    damping = (np.asarray(cfg.brake_damping, dtype=float) if len(cfg.brake_damping)
               else BrakeDamping(station.plant, cfg.brake_time_constant, h))
    gravity = GravityTorque(station.plant) if (cfg.gravity_compensation or cfg.brake_holds_gravity) else None
    limit = cfg.torque_limit_factor * robot.effort_limits if cfg.torque_limit_factor > 0 else None
    guard = builder.AddNamedSystem("command_guard", CommandGuard(
        n, h, cfg.timeout, damping, gravity, gravity_compensation=cfg.gravity_compensation,
        brake_holds_gravity=cfg.brake_holds_gravity, resume_after_brake=cfg.resume_after_brake,
        inbox=inbox, pacer=pacer, telemetry=record, torque_limit=limit))
    builder.Connect(station.GetOutputPort("joint_state"), guard.GetInputPort("joint_state"))
    builder.Connect(guard.GetOutputPort("actuation"), station.GetInputPort("actuation"))

    publisher = builder.AddNamedSystem("status_publisher", StatusPublisher(n, h, lcm, cfg.channels.status, record))
    builder.Connect(station.GetOutputPort("joint_state"), publisher.GetInputPort("joint_state"))
    builder.Connect(guard.GetOutputPort("commanded_torque"), publisher.GetInputPort("torque_commanded"))
    builder.Connect(station.GetOutputPort("applied_torque"), publisher.GetInputPort("torque_measured"))
    builder.Connect(guard.GetOutputPort("guard_status"), publisher.GetInputPort("guard_status"))
    scope, pose_publisher = LcmScopeSystem.AddToBuilder(builder, lcm, station.GetOutputPort("measured_pose"),
                                                        cfg.channels.pose, h)
    scope.set_name("pose_scope")
    pose_publisher.set_name("pose_publisher")
    publishers = (publisher, pose_publisher)
    if cfg.ground_truth:  # X_WE: the station's world_pose with a bench sensor, else its exact measured_pose
        truth = station.GetOutputPort("world_pose" if station.HasOutputPort("world_pose") else "measured_pose")
        truth_scope, truth_publisher = LcmScopeSystem.AddToBuilder(builder, lcm, truth, cfg.channels.ground_truth, h)
        truth_scope.set_name("ground_truth_scope")
        truth_publisher.set_name("ground_truth_publisher")
        publishers += (truth_publisher,)

    signals = {"measured_pose": station.GetOutputPort("measured_pose"),
               "plant_state": station.GetOutputPort("plant_state"),
               "applied_torque": station.GetOutputPort("applied_torque"),
               "guard_status": guard.GetOutputPort("guard_status")}
    layout = [(name, port.size()) for name, port in signals.items()]
    mux = builder.AddNamedSystem("log_signals", Multiplexer([size for _, size in layout]))
    for i, port in enumerate(signals.values()):
        builder.Connect(port, mux.get_input_port(i))
    logger = LogVectorOutput(mux.get_output_port(), builder,
                             publish_period=cfg.log_period if cfg.log_period else scenario.log_period)
    logger.set_name("log")
    diagram = builder.Build()
    diagram.set_name("robot_side")
    return RobotSide(diagram=diagram, station=station, guard=guard, inbox=inbox, pacer=pacer, config=cfg,
                     scenario=resolved.scenario, logger=logger, log_layout=layout, telemetry=record,
                     publishers=publishers)


def path_positions(scenario, robot, times) -> np.ndarray:
    """``pd(t)`` ((len(times), 3)) of the scenario's trajectory built, as the
    controller builds it, from the arm's start pose."""
    traj = trajectory_from_config(scenario.trajectory, start_pose=robot.start_pose())
    context = traj.CreateDefaultContext()
    port = traj.GetOutputPort("reference")
    out = np.empty((len(times), 3))
    for i, t in enumerate(times):
        context.SetTime(t)
        out[i] = port.Eval(context)[:3]
    return out


def show_path(meshcat, scenario, station):
    """The scenario's path (from the arm's start pose) as a red line in
    ``meshcat``, the ground under the arm and the camera framing both."""
    robot = station.robot
    path = path_positions(scenario, robot, np.arange(0.0, scenario.duration + 1e-9, 0.01))
    prepare_scene(meshcat, robot)
    meshcat.SetLine("paths/desired", path.T.copy(), 3.0, Rgba(0.85, 0.1, 0.1, 1.0))
    frame_camera(meshcat, np.vstack([path, arm_points(station.plant, robot.initial_positions)]))


def default_rate(scenario) -> float:
    """The fixed-rate controller's rate, else the Panda driver's 1 kHz."""
    c = scenario.controller
    return float(c.sample_rate_hz) if isinstance(c, sc.AdaptiveNn) and c.sample_rate_hz > 0 else 1000.0


def save_telemetry(path, side: RobotSide, report: dict):
    """Stamps, counters and logs in one ``.npz``, written atomically (its
    missing folders made).

    Raises:
        OSError: the system refused (a disk full)."""
    arrays = side.telemetry.arrays() if side.telemetry is not None else {}
    logs = side.logs()
    write_npz(path, report=json.dumps(json_safe(report)), **arrays, **{f"log_{k}": v for k, v in logs.items()})
