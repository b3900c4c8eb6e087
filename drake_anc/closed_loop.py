"""The closed loop of one resolved scenario: station + trajectory +
controller + log, as one Diagram (docs/architecture.md draws it)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Dict, List, Optional, Tuple

import numpy as np
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput, Multiplexer

from . import scenario as sc
from .baselines.adaptive_jacobian import add_adaptive_jacobian_controller
from .baselines.computed_torque import add_computed_torque_controller
from .baselines.joint_pd import add_joint_pd_gravity_controller
from .controller.adaptive_nn import add_adaptive_nn_controller
from .controller.trajectory import REFERENCE_LAYOUT, REFERENCE_SIZE, TaskSpaceTrajectory
from .resolution import ResolvedScenario
from .station import make_station

#: The builder of each controller variant; every one has the signature of
#: :func:`add_controller`.
CONTROLLER_BUILDERS = {
    sc.AdaptiveNn: add_adaptive_nn_controller,
    sc.ComputedTorque: add_computed_torque_controller,
    sc.JointPdGravity: add_joint_pd_gravity_controller,
    sc.AdaptiveJacobian: add_adaptive_jacobian_controller,
}


def add_controller(builder, station, trajectory, resolved: ResolvedScenario) -> Dict[str, object]:
    """Adds the controller of ``resolved`` and wires it to ``station``.

    Args:
        builder: the DiagramBuilder holding ``station`` and ``trajectory``.
        station: a station (``make_station``, simulated or hardware): the
            controller reads its ``joint_state`` and ``measured_pose`` and
            writes its ``actuation``.
        trajectory: a system with a 19-wide ``reference`` output port.
        resolved: the resolved scenario (its ``controller`` section).
    Returns:
        The controller's named signal ports (``tau`` among them), for logs.
    """
    kind = type(resolved.controller)
    if kind not in CONTROLLER_BUILDERS:
        raise ValueError(f"no builder for controller {kind.__name__}")
    return CONTROLLER_BUILDERS[kind](builder, station, trajectory, resolved)


#: The station's bench-sensor outputs logged when it has them (``robot.sensor``).
BENCH_SIGNALS = ("true_pose", "world_pose", "pose_stamp", "sensor_dropout")


@dataclass
class ClosedLoop:
    """The built diagram and handles to what runs and tests need.

    ``controller_kind`` names the controller variant; ``trajectory_description``
    says which path ran (the scenario's, or a user's system by class)."""

    diagram: Diagram
    station: object
    trajectory: object
    resolved: ResolvedScenario
    logger: object
    log_layout: List[Tuple[str, int]]
    controller_kind: str
    trajectory_description: dict
    visualizer: Optional[object] = None

    @property
    def scenario(self) -> sc.Scenario:
        return self.resolved.scenario

    @property
    def plant(self):
        return self.station.plant

    @property
    def robot(self):
        return self.resolved.robot

    def subsystem(self, name):
        return self.diagram.GetSubsystemByName(name)

    def logs(self, root_context) -> Dict[str, np.ndarray]:
        """The logged samples as named arrays of shape (samples, size), plus
        ``t``, and the parts of the stacked ones: ``p``, ``q`` (of
        ``measured_pose``) and ``pd`` ... ``wd_dot`` (of ``reference``)."""
        log = self.logger.FindLog(root_context)
        data = log.data().T
        out = {"t": log.sample_times().copy()}
        start = 0
        for name, size in self.log_layout:
            out[name] = data[:, start:start + size].copy()
            start += size
        out["p"], out["q"] = out["measured_pose"][:, :3], out["measured_pose"][:, 3:]
        start = 0
        for name, size in REFERENCE_LAYOUT:
            out[name] = out["reference"][:, start:start + size]
            start += size
        return out


def build_closed_loop(resolved: ResolvedScenario, meshcat=None, trajectory=None, command_ages=None) -> ClosedLoop:
    """One Diagram from one resolved scenario.

    Args:
        resolved: ``drake_anc.resolve(scenario)``.
        meshcat: if given, the station draws the arm there.
        trajectory: a user-written trajectory system to use instead of the
            scenario's (any System with a 19-wide ``reference`` output port,
            ``[pd; pd_dot; pd_ddot; qd; wd; wd_dot]``); the run says which ran.
        command_ages: a driver's recorded command delays, replayed in the
            station before its drives (``make_station``), or None.
    Returns:
        The :class:`ClosedLoop`.
    """
    if not isinstance(resolved, ResolvedScenario):
        raise TypeError(f"build_closed_loop takes a ResolvedScenario (drake_anc.resolve(scenario)), "
                        f"got {type(resolved).__name__}")
    s = resolved.scenario
    builder = DiagramBuilder()
    station = builder.AddNamedSystem("station", make_station(resolved, meshcat=meshcat, command_ages=command_ages))
    latch = False
    if trajectory is None:
        # On a bench sensor a path relative to the start begins at the measured start pose.
        latch = resolved.sensor is not None and bool(resolved.path.description.get("relative_to_start"))
        trajectory = TaskSpaceTrajectory.from_path(resolved.path, resolved.X_WE_start if latch else None)
        description = trajectory.description
    else:
        port = trajectory.GetOutputPort("reference") if trajectory.HasOutputPort("reference") else None
        if port is None or port.size() != REFERENCE_SIZE:
            raise ValueError(f"a trajectory system needs a {REFERENCE_SIZE}-wide output port named 'reference'")
        description = {"kind": "user", "class": f"{type(trajectory).__module__}.{type(trajectory).__qualname__}"}
    builder.AddNamedSystem("trajectory", trajectory)
    if latch:
        builder.Connect(station.GetOutputPort("measured_pose"), trajectory.GetInputPort("measured_pose"))
    controller_ports = add_controller(builder, station, trajectory, resolved)

    signals = {
        "plant_state": station.GetOutputPort("plant_state"),
        "measured_pose": station.GetOutputPort("measured_pose"),
        "joint_force": station.GetOutputPort("joint_force"),
        "reference": trajectory.GetOutputPort("reference"),
        **controller_ports,
    }
    for name in BENCH_SIGNALS:  # the bench sensor's (present only with robot.sensor)
        if station.HasOutputPort(name):
            signals[name] = station.GetOutputPort(name)
    if resolved.robot.torque_limits is not None or resolved.actuators is not None:
        signals["tau_applied"] = station.GetOutputPort("applied_torque")
    layout = [(name, port.size()) for name, port in signals.items()]
    mux = builder.AddNamedSystem("log_signals", Multiplexer([size for _, size in layout]))
    for i, port in enumerate(signals.values()):
        builder.Connect(port, mux.get_input_port(i))
    logger = LogVectorOutput(mux.get_output_port(), builder, publish_period=s.log_period)
    logger.set_name("log")
    diagram = builder.Build()
    diagram.set_name("drake_anc")
    return ClosedLoop(diagram=diagram, station=station, trajectory=trajectory, resolved=resolved, logger=logger,
                      log_layout=layout, controller_kind=type(s.controller).__name__,
                      trajectory_description=description, visualizer=station.visualizer)


__all__ = ["ClosedLoop", "build_closed_loop", "add_controller", "CONTROLLER_BUILDERS"]
