"""The controller side: the fixed-rate controller as its own process on LCM,
one update and one command per status.  :class:`ControllerNode` receives,
checks the start, steps the controller's diagram by hand and checkpoints;
:func:`build_controller_diagram` wires the scenario's controller, unchanged,
to the hardware station (``make_station(resolved, hardware=True)``);
:func:`fixed_rate_scenario` gives the paper's controller at the loop's rate.

See docs/hardware.md, "The controller side" (the diagram, one update, the
start-up checks, the checkpoint) and "While the robot brakes"."""

from __future__ import annotations

import copy
import logging
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, Optional

import numpy as np
from pydrake.systems.framework import DiagramBuilder

from .. import scenario as sc
from ..closed_loop import add_controller
from ..controller.target_filter import TargetFilter
from ..controller.trajectory import TaskSpaceTrajectory
from ..resolution import ResolvedScenario, resolve, sampling_rule
from ..station import make_station
from .checkpoint import CheckpointWriter, check_matches, load_checkpoint, scenario_digest
from .controller_step import ControllerStep
from .errors import SetupError
from .messages import Channels, encode_command, on_grid, sample_index
from .relatch import RelatchedReference
from .start_checks import (StatusSpacing, check_first_status, check_fresh_start, check_resume, off_grid_message,
                           transform_to_pose)
from .status_pairing import StatusPairing
from .target_stream import TargetSubscriber
from .telemetry import ControllerTelemetry


log = logging.getLogger("drake_anc.hardware.controller")


def controller_period(scenario, rate_hz=None) -> float:
    """The loop's period: the fixed-rate controller's own, else ``rate_hz``
    (1 kHz by default) for a continuous-time controller sampled over LCM.

    Raises:
        SetupError: ``rate_hz`` differs from the fixed-rate controller's."""
    c = scenario.controller
    if isinstance(c, sc.AdaptiveNn) and c.sample_rate_hz > 0:
        if rate_hz and abs(rate_hz - c.sample_rate_hz) > 1e-9:
            raise SetupError(f"--rate {rate_hz} Hz differs from the scenario's controller.sample_rate_hz "
                             f"{c.sample_rate_hz} Hz")
        return 1.0 / c.sample_rate_hz
    return 1.0 / (rate_hz or 1000.0)


def fixed_rate_scenario(scenario, period):
    """The scenario the loop runs, and a note saying what changed (or None).

    The paper's controller given in continuous time (``sample_rate_hz`` 0)
    runs as its fixed-rate form at the loop's rate: the four blocks updated
    once per sample (``docs/sampling.md``), the in-diagram sampled run that
    the LCM loop is measured against.  Where the plain robust term (23) would
    make the held loop unstable at that rate (``h lambda_max >= 2``: the
    shipped scenarios at 1 kHz), the rate-aware robust term caps its slope;
    sampled as it stands, the loop diverges within seconds.  Baselines and a
    scenario that already says its rate are returned unchanged."""
    c = scenario.controller
    if not isinstance(c, sc.AdaptiveNn) or c.sample_rate_hz > 0:
        return scenario, None
    continuous = resolve(scenario)
    plain = sampling_rule(continuous.robot, continuous.controller, period)
    s = copy.deepcopy(scenario)
    s.controller.sample_rate_hz = 1.0 / period
    note = f"the paper's controller runs at the loop's {1 / period:g} Hz (controller.sample_rate_hz)"
    if not plain.stable:
        s.controller.rate_aware_robust_term = True
        capped = resolve(s).sampling
        note += (f" with the rate-aware robust term: plain, h * lambda_max = {plain.h_lambda:.3g} >= 2 would be "
                 f"unstable; capped, {capped.h_lambda:.3g} (eps1 {continuous.controller.robust_epsilon:g} -> "
                 f"{capped.effective_epsilon:.3g})")
    return s, note


def build_controller_diagram(resolved: ResolvedScenario, relatch: Optional[float] = None):
    """The scenario's controller (``closed_loop.add_controller``, unchanged)
    wired to the hardware station (``make_station(..., hardware=True)``).

    Args:
        resolved: the scenario the loop runs, resolved.  A path relative
            to the start begins at the first measured pose, as in the
            closed loop: ``resolved.path`` (made relative to the model's
            start pose ``X_WE_start``) served relative to the pose the
            trajectory latches at initialization.
        relatch: if given, the trajectory goes through a
            :class:`~.relatch.RelatchedReference` (``relatched_reference``)
            of this blend time (s), which the controller side can move onto
            the arm's pose.
    Returns:
        The Diagram, with the inputs ``joint_state``, ``measured_pose`` (and,
        with ``robot.sensor``, ``pose_stamp``; with a ``!Streamed``
        trajectory, ``target``: the :class:`~drake_anc.controller.target_filter.TargetFilter`'s)
        and the outputs ``command``, ``reference`` exported.
    """
    builder = DiagramBuilder()
    proxy = builder.AddNamedSystem("station", make_station(resolved, hardware=True))
    relative = bool(resolved.path.description.get("relative_to_start"))
    trajectory = builder.AddNamedSystem(
        "trajectory", TaskSpaceTrajectory.from_path(resolved.path, resolved.X_WE_start if relative else None))
    if relative:
        builder.Connect(proxy.GetOutputPort("measured_pose"), trajectory.GetInputPort("measured_pose"))
    if isinstance(trajectory, TargetFilter):  # a streamed trajectory: its targets come over LCM
        builder.ExportInput(trajectory.GetInputPort("target"), "target")
    if relatch is not None:
        moved = builder.AddNamedSystem("relatched_reference", RelatchedReference(relatch))
        builder.Connect(trajectory.GetOutputPort("reference"), moved.GetInputPort("path_reference"))
        trajectory = moved
    add_controller(builder, proxy, trajectory, resolved)
    builder.ExportInput(proxy.GetInputPort("status_joint_state"), "joint_state")
    builder.ExportInput(proxy.GetInputPort("status_measured_pose"), "measured_pose")
    if proxy.HasInputPort("status_pose_stamp"):
        builder.ExportInput(proxy.GetInputPort("status_pose_stamp"), "pose_stamp")
    builder.ExportOutput(proxy.GetOutputPort("command"), "command")
    builder.ExportOutput(trajectory.GetOutputPort("reference"), "reference")
    diagram = builder.Build()
    diagram.set_name("controller_side")
    return diagram


@dataclass
class ControllerSideConfig:
    rate_hz: Optional[float] = None  # None: the scenario's sample_rate_hz (or 1 kHz)
    channels: Channels = field(default_factory=Channels)
    checkpoint: Optional[str] = None
    checkpoint_every: int = 1000  # updates
    fresh: bool = False  # start afresh even if the checkpoint exists (it is overwritten)
    fsync: bool = False
    joint_tolerance: float = 0.05  # rad, fresh start
    pose_tolerance: float = 0.02  # m, fresh start
    orientation_tolerance: float = 0.1  # rad, fresh start
    resume_tolerance: float = 0.05  # m, resume


class ControllerNodeBase:
    """What the controller side does on either protocol, on one DrakeLcm:
    the scenario it runs and its diagram (:class:`~.controller_step.ControllerStep`),
    the checkpoint, refusals and failures, the origin of its time, the
    sequence of the robot's samples (a repeat, an older one, the spacing,
    the missed ones), :meth:`spin` and the report.  Subscribes on
    construction; LCM's handlers run the updates (from :meth:`spin`, or, in
    one process over ``memq://``, from whoever pumps that DrakeLcm).  A
    protocol gives its receive (``_subscribe``) and its update:
    :class:`ControllerNode` (this package's robot side) and
    ``franka_controller.FrankaControllerNode`` (drake-franka-driver's).

    After a refusal (``refused``) or a non-finite torque (``failed``) the
    node ignores everything; :meth:`kill` makes it ignore everything too (a
    dead controller, for tests).

    Raises (on construction):
        SetupError: a rate the scenario's controller does not run at, a
            controller that cannot run over LCM.
        CheckpointError: a checkpoint it cannot resume from."""

    #: The blend time (s) of a :class:`~.relatch.RelatchedReference` after
    #: the trajectory (the Franka protocol's), or None: none.
    relatch_reference = None
    #: What a silence of ``idle_exit`` means (the end of :meth:`spin`'s line).
    silence = "the robot did not end its run (killed, hung or cut off)"

    def __init__(self, scenario, lcm, config: Optional[ControllerSideConfig] = None):
        self.config = cfg = config or ControllerSideConfig()
        sc.validate(scenario)
        self.period = controller_period(scenario, cfg.rate_hz)
        self.lcm = lcm
        self.scenario, self.note, self.resolved = self._prepare(scenario)
        scenario = self.scenario
        self.robot = self.resolved.robot
        self.digest = scenario_digest(scenario)
        self.refused: Optional[str] = None
        self.failed: Optional[str] = None
        self.diverged = False  # the failure was a non-finite torque (not an error inside an update)
        self.alive = True
        self.records = ControllerTelemetry()
        self.checkpoints = CheckpointWriter(cfg.checkpoint, cfg.checkpoint_every, cfg.fsync)
        self.step: Optional[ControllerStep] = None  # built at construction
        self.targets = None  # a streamed trajectory's TargetSubscriber (built with the step)
        self.k_last = None  # the sample index of the last status answered
        self.k_origin = None  # the sample index of task time 0
        self.last_command = None  # the payload of the last command, republished for a duplicate status
        self.last_receive = None  # when the last answered status arrived (monotonic s)
        self.last_answered = None  # (status, pose) of the last update, for the final checkpoint
        self.robot_ended: Optional[float] = None  # the task time of the robot's last status (its run is over)
        self.robot_lost: Optional[str] = None  # why the robot counts as gone (silent without ending its run)
        self.no_status: Optional[str] = None  # what arrived instead, when no status came within start_timeout
        self.spacing = StatusSpacing(self.period)
        self.resume = None
        if cfg.checkpoint and Path(cfg.checkpoint).exists() and not cfg.fresh:
            self.resume = check_matches(load_checkpoint(cfg.checkpoint), cfg.checkpoint, self.digest, self.period,
                                        self.robot.n)
        self._build()  # and warmed up: the first status's update costs what the others do
        self._subscribe()

    def _prepare(self, scenario):
        """``(scenario, note, resolved)``: the scenario the loop runs
        (:func:`fixed_rate_scenario`), what changed, resolved."""
        scenario, note = fixed_rate_scenario(scenario, self.period)
        return scenario, note, resolve(scenario)

    def _subscribe(self):
        """The protocol's receive: its handlers, on ``self.lcm``, as ``self.pairing``."""
        raise NotImplementedError

    @property
    def counts(self):
        """The counters (``telemetry.CONTROLLER_COUNTERS``)."""
        return self.records.counts

    def _build(self):
        diagram = build_controller_diagram(self.resolved, relatch=self.relatch_reference)
        #: A streamed trajectory's targets (``<prefix>_TARGET``), or None.
        self.targets = (TargetSubscriber(self.lcm, self.config.channels.target) if diagram.HasInputPort("target")
                        else None)
        self.step = ControllerStep(diagram, self.period, self.scenario.simulator, self.robot.initial_positions,
                                   warm_pose=transform_to_pose(self.resolved.X_WE_start),
                                   targets=None if self.targets is None else self.targets.value)
        if self.resume is not None:
            self.step.restore(self.resume, self.config.checkpoint)

    # ------------------------------------------------------------ states

    def adaptive_states(self) -> Dict[str, np.ndarray]:
        """``phi_hat`` and ``W_hat`` (when the controller has them) now."""
        return self.step.adaptive_states()

    def checkpoint_data(self, status, pose) -> dict:
        data = {"scenario_digest": self.digest, "period": self.period, "num_joints": self.robot.n,
                "utime": status.utime, "k": self.k_last, "k_origin": self.k_origin, "updates": self.counts["updates"],
                "last_joint_state": status.joint_state, "last_pose": np.asarray(pose, dtype=float)}
        data.update(self.step.state_arrays())
        data.update(self.step.adaptive_states())
        return data

    def write_checkpoint(self, status, pose):
        if self.config.checkpoint:
            self.checkpoints.write(self.checkpoint_data(status, pose))
            self.counts["checkpoints"] += 1

    # ------------------------------------------------------------ refusals and failures

    def kill(self):
        """Stops answering (as a dead process would)."""
        self.alive = False

    @property
    def active(self) -> bool:
        return self.alive and self.refused is None and self.failed is None

    def _fail(self, message):
        self.failed = message
        log.error("controller: stopped: %s", message)

    def _refuse(self, message, started=False):
        self.refused = message
        log.error("controller: %s: %s", "stopped" if started else "refusing to start", message)

    # ------------------------------------------------------------ the start and the sequence of samples

    def _begin(self, problem, pose, k, clock: str) -> bool:
        """After the start-up checks (``problem``, None if they passed): the
        refusal, or the origin of the controller's time, the checkpoint's on
        a resume (said, its time on ``clock``), else ``k``; True to go on."""
        if problem is not None:
            self._refuse(problem)
            return False
        if self.resume is not None:
            self.k_origin = int(self.resume["k_origin"])
            self.counts["updates"] = int(self.resume["updates"])
            log.warning("controller: resuming from %s (checkpoint of %s %.3f s)", self.config.checkpoint, clock,
                        int(self.resume["utime"]) * 1e-6)
        else:
            self.k_origin = k
        return True

    def _next_sample(self, k) -> bool:
        """Sample ``k`` after the last answered: a repeat gets the last
        command again and an older one is dropped (counted), the spacing is
        checked (a robot at a sub-multiple of this rate: refused), missed
        samples counted.  True to answer it."""
        gap = k - self.k_last
        if gap <= 0:
            if gap == 0 and self.last_command is not None:
                self.counts["duplicate_status"] += 1
                self.lcm.Publish(self.config.channels.command, self.last_command)
            else:
                self.counts["out_of_order_status"] += 1
            return False
        problem = self.spacing.observe(gap)
        if problem is not None:
            self._refuse(problem, started=True)
            return False
        self.counts["missed_status"] += gap - 1
        return True

    def _missed_times(self, k):
        """The controller's times of the samples missed between the last answered and ``k``."""
        return [(j - self.k_origin) * self.period for j in range(self.k_last + 1, k)]

    # ------------------------------------------------------------ running

    def spin(self, idle_exit: float = 2.0, start_timeout: float = 0.0, should_stop=None,
             busy_wait: bool = False) -> dict:
        """Handles LCM until the robot ends its run (its last status), has
        been silent for ``idle_exit`` seconds after the first update without
        ending it (``robot_lost``), no status came within ``start_timeout``
        (if > 0; ``no_status``), a refusal, a failure, or ``should_stop()``;
        writes a last checkpoint; returns :meth:`report`.  ``busy_wait``:
        poll without sleeping once started (a core kept hot, no wake-up
        latency; costs a whole core)."""
        start = time.monotonic()
        while self.active and self.robot_ended is None:
            self.lcm.HandleSubscriptions(0 if busy_wait and self.last_receive is not None else 20)
            self._after_handle()
            now = time.monotonic()
            if self.last_receive is not None and now - self.last_receive > idle_exit and self.robot_ended is None:
                t_last = (self.k_last - self.k_origin) * self.period
                self.robot_lost = (f"no status for {idle_exit:g} s after the one of t = {t_last:.3f} s, and "
                                   f"{self.silence}")
                log.warning("controller: %s; stopping", self.robot_lost)
                break
            if self.last_receive is None and start_timeout > 0 and now - start > start_timeout:
                self.no_status = self.pairing.arrivals()
                break
            if should_stop is not None and should_stop():
                break
        self.finish()
        return self.report()

    def _after_handle(self):
        """After each wait for messages in :meth:`spin` (here: nothing)."""

    def finish(self):
        """A last checkpoint (of the last update), if any."""
        if self.last_answered is not None and self.active and self.config.checkpoint:
            self.write_checkpoint(*self.last_answered)

    def telemetry_array(self) -> np.ndarray:
        """One row ``(utime, t_rx, t_tx, t_done, cpu, ep)`` per update."""
        return self.records.array()

    def report(self) -> dict:
        out = {**self.records.summary(), "refused": self.refused, "failed": self.failed, "rate_hz": 1.0 / self.period,
               "robot_ended": self.robot_ended, "robot_lost": self.robot_lost}
        if self.checkpoints.seconds:
            out["checkpoint_write_max"] = float(max(self.checkpoints.seconds))
        if self.targets is not None:
            out["targets"] = {"channel": self.targets.channel, **self.targets.counts}
        return out


class ControllerNode(ControllerNodeBase):
    """The controller side on this package's protocol (docs/hardware.md, "The
    controller side"): every status with the pose of the same ``utime`` is
    one update and one command, a braking robot's statuses hold the adaptive
    laws.  Its construction, refusals, :meth:`spin` and report are
    :class:`ControllerNodeBase`'s."""

    #: The robot brakes: the adaptive laws are held (docs/hardware.md, "While the robot brakes").
    adaptation_held = False

    def _subscribe(self):
        """The receive (this protocol's: a status and its pose of the same ``utime``)."""
        self.pairing = StatusPairing(self.lcm, self.config.channels, self.records.counts, on_pair=self._on_pair,
                                     on_end=self._on_end, on_error=self._fail, active=lambda: self.active)

    # ------------------------------------------------------------ the update

    def _start(self, status, pose) -> bool:
        """The start-up checks (docs/hardware.md, "The controller side") on the first status; True to go on."""
        problem = check_first_status(status, pose, self.robot.n, self.period)
        if problem is None and self.resume is not None:
            problem = check_resume(status, pose, self.resume, self.config)
        elif problem is None:
            problem = check_fresh_start(status, pose, self.robot, self.config)
        return self._begin(problem, pose, sample_index(status.utime, self.period), "t =")

    def _on_end(self, status):
        """The robot's last status: its run is over (ignored before the first update)."""
        if self.k_last is not None:
            self.robot_ended = (sample_index(status.utime, self.period) - self.k_origin) * self.period
            log.info("controller: the robot ended its run at t = %.3f s", self.robot_ended)

    def _on_pair(self, status, pose, t_rx):
        cpu0 = time.thread_time()
        first = self.k_last is None
        if first:
            if not self._start(status, pose):
                return
        elif not self._in_sequence(status):
            return
        k = sample_index(status.utime, self.period)
        t = (k - self.k_origin) * self.period
        self.step.set_sample(t, status.joint_state, pose, first)
        tau = self.step.command()
        if not np.all(np.isfinite(tau)):
            self.diverged = True
            self._fail(f"non-finite torque at t = {t:.4f} s: {tau}")
            return
        payload = encode_command(status.utime, tau)
        self.lcm.Publish(self.config.channels.command, payload)
        t_tx = time.monotonic()
        # the reference of this sample, evaluated for the command (the update below invalidates it)
        ep = float(np.linalg.norm(self.step.reference_position() - pose[:3]))
        self.last_command, self.k_last, self.last_receive = payload, k, t_rx
        self._after_publishing(status, pose, k, t)
        t_done = time.monotonic()
        self.records.record(status.utime, t_rx, t_tx, t_done, time.thread_time() - cpu0, ep, self.period)

    def _in_sequence(self, status) -> bool:
        """A status after the first: on the grid and newer than the last one
        answered (else republished for a duplicate, dropped when older);
        missed samples before it bridged.  True to answer it."""
        if not on_grid(status.utime, self.period):  # the first status (utime 0) is on every grid
            self._refuse(f"{off_grid_message(status.utime, self.period)} (give both sides the same --rate)",
                         started=True)
            return False
        k = sample_index(status.utime, self.period)
        if not self._next_sample(k):
            return False
        if k - self.k_last > 1 and not status.braking:  # the held update of each missed sample (held while braking)
            self.step.bridge(self._missed_times(k))
        return True

    def _after_publishing(self, status, pose, k, t):
        """Off the critical path: this sample's update of the adaptive
        states, held while the robot brakes (docs/hardware.md, "While the
        robot brakes"); the checkpoint when due."""
        self.step.advance((k + 1 - self.k_origin) * self.period, hold=status.braking)
        self.step.prefetch((k + 1 - self.k_origin) * self.period)
        if self.step.discrete:
            if status.braking:
                self.counts["frozen_updates"] += 1
            if status.braking != self.adaptation_held:
                self.adaptation_held = status.braking
                log.info("controller: t = %.4f s: the robot %s", t, "brakes: adaptation held"
                         if self.adaptation_held else "applies the commands again: adaptation resumes")
        self.counts["updates"] += 1
        if self.checkpoints.due(self.counts["updates"]):
            self.write_checkpoint(status, pose)
        self.last_answered = (status, pose)
