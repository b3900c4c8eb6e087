"""The controller's diagram stepped by hand, one sample per status
(docs/hardware.md, "The controller side", "One update", steps 1 to 3): the
inputs fixed to the status and pose, the command evaluated, then the
adaptive states advanced (the unique periodic discrete update of a
fixed-rate controller, or a Simulator integrating a continuous-time one to
the next sample)."""

from __future__ import annotations

from typing import Dict

import numpy as np
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator

from ..controller.target_filter import NO_STAMP, target_vector
from .errors import CheckpointError, SetupError

#: A pose to warm the kernels up with when no start pose is known yet.
IDENTITY_POSE = np.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
#: A streamed trajectory's ``target`` input before any target (the generator holds the start).
NO_TARGET = target_vector(IDENTITY_POSE, NO_STAMP)


#: Samples the kernels are warmed up on before the first status
#: (:meth:`ControllerStep._warm_up`).
WARM_UP_SAMPLES = 20


class ControllerStep:
    """The controller side's diagram (inputs ``joint_state``,
    ``measured_pose``; outputs ``command``, ``reference``) and its context.

    Args:
        diagram: the built controller diagram.
        period: the loop's period (s); a fixed-rate controller must update
            at it.
        simulator_config: the scenario's ``SimulatorConfig`` (a
            continuous-time controller's integrator).
        initial_positions: joint angles to warm the kernels up at.
        warm_pose: the pose to warm them up with (default
            :data:`IDENTITY_POSE`).
        targets: for a diagram with a ``target`` input (a ``!Streamed``
            trajectory), ``() -> [p; q_wxyz; stamp]``, the newest target
            (``TargetSubscriber.value``), read at each sample; None: the
            input is left at "no target yet".

    Raises:
        SetupError: a controller with both continuous states and periodic
            updates, or one updating at another period than the loop's."""

    def __init__(self, diagram, period: float, simulator_config, initial_positions, warm_pose=None, targets=None):
        self.diagram = diagram
        self.period = float(period)
        self._kept_start = None  # on a resume, the trajectory's latched states (restore)
        self._last_pose, self._last_stamp = None, None  # the pose input's array (by identity) and stamp
        n = len(initial_positions)
        self._warm_up(np.concatenate([initial_positions, np.zeros(n)]),
                      IDENTITY_POSE if warm_pose is None else warm_pose)
        context = diagram.CreateDefaultContext()
        self._joint_state = diagram.GetInputPort("joint_state").FixValue(context, np.zeros(2 * n))
        self._pose = diagram.GetInputPort("measured_pose").FixValue(context, np.zeros(7))
        self._stamp = (diagram.GetInputPort("pose_stamp").FixValue(context, np.zeros(1))
                       if diagram.HasInputPort("pose_stamp") else None)
        self._targets = targets
        self._target = (diagram.GetInputPort("target").FixValue(context, NO_TARGET)
                        if diagram.HasInputPort("target") else None)
        self._target_stamp = NO_STAMP
        self._command = diagram.GetOutputPort("command")
        self._reference = diagram.GetOutputPort("reference")
        self.continuous = context.num_continuous_states() > 0
        attribute = diagram.GetUniquePeriodicDiscreteUpdateAttribute()
        if self.continuous and attribute is not None:
            raise SetupError("a controller with both continuous states and periodic updates is not supported "
                             "over LCM")
        if attribute is not None and abs(attribute.period_sec() - self.period) > 1e-12:
            raise SetupError(f"the controller updates every {attribute.period_sec()} s, the loop runs every "
                             f"{self.period} s")
        self.discrete = attribute is not None
        if self.continuous:
            self.simulator = Simulator(diagram, context)
            ApplySimulatorConfig(simulator_config, self.simulator)
            self.context = self.simulator.get_mutable_context()
        else:
            self.simulator = None
            self.context = context

    def _warm_up(self, joint_state, pose):
        """Compiles (or loads) the kernels on a scratch context: the
        initialization events, then :data:`WARM_UP_SAMPLES` samples at the
        loop's period, held still, a new pose stamp every eighth (a pose
        predictor's branches for a new sample and a carried one), so that
        the first status's update costs what any other does."""
        diagram = self.diagram
        scratch = diagram.CreateDefaultContext()
        diagram.GetInputPort("joint_state").FixValue(scratch, joint_state)
        diagram.GetInputPort("measured_pose").FixValue(scratch, pose)
        stamp = (diagram.GetInputPort("pose_stamp").FixValue(scratch, np.zeros(1))
                 if diagram.HasInputPort("pose_stamp") else None)
        if diagram.HasInputPort("target"):  # no target yet: the generator holds the start
            diagram.GetInputPort("target").FixValue(scratch, NO_TARGET)
        diagram.ExecuteInitializationEvents(scratch)
        discrete = diagram.GetUniquePeriodicDiscreteUpdateAttribute() is not None
        for i in range(WARM_UP_SAMPLES if discrete else 1):
            scratch.SetTime(i * self.period)
            if stamp is not None:
                stamp.GetMutableData().get_mutable_value().SetFromVector([(i // 8) * 8 * self.period])
            diagram.GetOutputPort("command").Eval(scratch)
            if discrete:
                scratch.SetDiscreteState(diagram.EvalUniquePeriodicDiscreteUpdate(scratch))
        if scratch.num_continuous_states():
            diagram.EvalTimeDerivatives(scratch)

    # ------------------------------------------------------------ one sample

    def bridge(self, missed_times, keep=(), resume_at=None) -> None:
        """The held update of each missed sample (at its task time) of a
        fixed-rate controller (``keep``: as for :meth:`advance_discrete`),
        with the inputs as they are; then the time set back to ``resume_at``
        (if given: bridging after a sample's answer, before its own update).
        A continuous-time one integrates across them in :meth:`set_sample`."""
        if self.discrete and len(missed_times):
            for t in missed_times:
                self.context.SetTime(t)
                self.advance_discrete(keep)
            if resume_at is not None:
                self.context.SetTime(resume_at)

    def set_sample(self, t: float, joint_state, pose, first: bool, stamp=None) -> None:
        """Task time ``t`` and this sample's inputs; at the ``first`` sample
        the diagram's initialization events run (e.g. a filter started at
        the measured pose), with the first inputs.  ``stamp``: the pose's
        capture time (task time) for a diagram with ``pose_stamp`` (None:
        ``t``, the pose taken as of this sample).  The pose input is set only
        for a new sample: another array object or another stamp (a caller
        hands a new array for each sample, never one changed in place)."""
        if self.continuous and not first:
            if t > self.context.get_time() + 1e-12:
                self.simulator.AdvanceTo(t)  # the inputs held across the missed samples
        elif first or t != self.context.get_time():  # (at t already: prefetched)
            self.context.SetTime(t)
        self._joint_state.GetMutableData().get_mutable_value().SetFromVector(joint_state)
        stamp = t if stamp is None else stamp
        if first or pose is not self._last_pose or stamp != self._last_stamp:  # (a new sample: 120 Hz, not 1 kHz)
            self._pose.GetMutableData().get_mutable_value().SetFromVector(pose)
            if self._stamp is not None:
                self._stamp.GetMutableData().get_mutable_value().SetFromVector([stamp])
            self._last_pose, self._last_stamp = pose, stamp
        if self._targets is not None:
            target = self._targets()
            if target[-1] != self._target_stamp:  # a new target (10-50 Hz)
                self._target.GetMutableData().get_mutable_value().SetFromVector(target)
                self._target_stamp = target[-1]
        if first:
            if self.continuous:
                self.simulator.Initialize()
            else:
                self.diagram.ExecuteInitializationEvents(self.context)
            if self._kept_start is not None:  # a resume: the path keeps the start it latched
                self._set_trajectory_states(self._kept_start)

    def command(self) -> np.ndarray:
        """The torque of this sample from this sample's inputs."""
        return self._command.Eval(self.context)

    def advance(self, t_next: float, hold: bool) -> None:
        """This sample's update of the states: the discrete update unless
        ``hold`` (the robot braking), or integration to ``t_next``."""
        if self.discrete:
            if not hold:
                self.advance_discrete()
        elif self.continuous:
            self.simulator.AdvanceTo(t_next)

    def prefetch(self, t_next: float) -> None:
        """Off the critical path, after a fixed-rate controller's update: the
        time set to the next sample's ``t_next`` and the reference evaluated
        there (it depends on time and states alone), so that the next
        status's update starts from it; a status at another time sets its own."""
        if self.discrete:
            self.context.SetTime(t_next)
            self._reference.Eval(self.context)

    def advance_discrete(self, keep=()) -> None:
        """The unique periodic discrete update at the context's time; the
        subsystems in ``keep`` (of the diagram, at any depth) keep their
        discrete states (held)."""
        kept = []
        for system in keep:
            sub = system.GetMyMutableContextFromRoot(self.context)
            kept.append((sub, [sub.get_discrete_state(i).CopyToVector()
                               for i in range(sub.num_discrete_state_groups())]))
        # Context.SetDiscreteState(DiscreteValues): every group at once, one
        # out-of-date notification (group by group, each notified all
        # dependents: 45 us of a Panda update's 200; the same torques, bit for bit).
        self.context.SetDiscreteState(self.diagram.EvalUniquePeriodicDiscreteUpdate(self.context))
        for sub, groups in kept:
            for i, value in enumerate(groups):
                sub.SetDiscreteState(i, value)

    def reference_position(self) -> np.ndarray:
        return self._reference.Eval(self.context)[:3]

    # ------------------------------------------------------------ states

    def adaptive_states(self) -> Dict[str, np.ndarray]:
        """``phi_hat`` and ``W_hat`` (when the controller has them)."""
        out = {}
        for name, system_name, port_name in (("phi_hat", "estimator", "phi_hat"),
                                             ("W_hat", "weight_adaptation", "W_hat")):
            if self.diagram.HasSubsystemNamed(system_name):
                system = self.diagram.GetSubsystemByName(system_name)
                out[name] = system.GetOutputPort(port_name).Eval(system.GetMyContextFromRoot(self.context)).copy()
        return out

    def _trajectory_context(self):
        trajectory = self.diagram.GetSubsystemByName("trajectory")
        return trajectory.GetMyMutableContextFromRoot(self.context)

    def trajectory_states(self):
        """The trajectory block's discrete states (a relative path's latched start pose)."""
        ctx = self._trajectory_context()
        return [ctx.get_discrete_state(i).get_value().copy() for i in range(ctx.num_discrete_state_groups())]

    def _set_trajectory_states(self, states) -> None:
        ctx = self._trajectory_context()
        for i, value in enumerate(states):
            ctx.SetDiscreteState(i, value)

    def state_arrays(self) -> Dict[str, np.ndarray]:
        """Every state of the diagram (``xd_0``, ..., ``xc``), for a checkpoint."""
        ctx = self.context
        data = {f"xd_{i}": ctx.get_discrete_state(i).get_value().copy()
                for i in range(ctx.num_discrete_state_groups())}
        if ctx.num_continuous_states():
            data["xc"] = ctx.get_continuous_state_vector().CopyToVector()
        return data

    def restore(self, data, where: str) -> None:
        """The states of :meth:`state_arrays` from a checkpoint (``where``
        names it in an error).

        Raises:
            CheckpointError: a state missing or of another size."""
        ctx = self.context
        for i in range(ctx.num_discrete_state_groups()):
            key = f"xd_{i}"
            if key not in data or data[key].size != ctx.get_discrete_state(i).size():
                raise CheckpointError(f"{where}: discrete state {i} missing or of another size")
            ctx.SetDiscreteState(i, data[key])
        if ctx.num_continuous_states():
            if "xc" not in data or data["xc"].size != ctx.num_continuous_states():
                raise CheckpointError(f"{where}: continuous state missing or of another size")
            ctx.SetContinuousState(data["xc"])
        # The start a relative path latched (among the groups above), which
        # the first sample's initialization would latch anew.
        self._kept_start = self.trajectory_states() or None
