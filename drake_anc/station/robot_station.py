"""The simulated station: plant, scene graph, end-effector sensor, friction
and disturbance, optional torque limits or drives and a payload picked up
mid-run, behind named ports."""

from __future__ import annotations

import numpy as np
from pydrake.geometry import MeshcatVisualizer, MeshcatVisualizerParams, Role
from pydrake.math import RigidTransform
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.multibody.tree import SpatialInertia, UnitInertia
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import Adder, PassThrough, Saturation

from ..resolution import ResolvedScenario, RobotModel
from .command_replay import CommandReplay
from .drives import ArmDrives
from .hardware_interface import HardwareStationInterface
from .joint_forces import JointFrictionAndDisturbance
from .pose_sensor import BENCH_SENSOR_PORTS, PoseSensor
from .sensor import EndEffectorPoseSensor
from .station_base import StationBase


class GravityTorque:
    """``theta -> g(theta)``: the actuation that holds the arm against gravity
    in ``plant`` (finalized; zeros for a state that is not finite: a diverged
    run, which the monitor stops)."""

    def __init__(self, plant):
        self._plant = plant
        self._context = plant.CreateDefaultContext()
        self._Bt = plant.MakeActuationMatrix().T

    def __call__(self, theta):
        if not np.all(np.isfinite(theta)):
            return np.zeros(self._Bt.shape[0])
        self._plant.SetPositions(self._context, theta)
        return -self._Bt @ self._plant.CalcGravityGeneralizedForces(self._context)


class GravityCompensation(LeafSystem):
    """The arm's own gravity compensation (a ``gravity_excluded`` station):
    :class:`GravityTorque` of the station's true model.

    .. pydrake_system::

        name: GravityCompensation
        input_ports:
        - joint_state
        output_ports:
        - gravity_torque

    Args:
        robot: the resolved arm; its model file's inertias (and payload) are used.
    """

    def __init__(self, robot: RobotModel):
        super().__init__()
        self._gravity = GravityTorque(robot.make_plant(payload=True))
        self._n = robot.n
        self._state = self.DeclareVectorInputPort("joint_state", 2 * robot.n)
        self.DeclareVectorOutputPort("gravity_torque", robot.n, self._calc,
                                     prerequisites_of_calc={self._state.ticket()})

    def _calc(self, context, output):
        output.SetFromVector(self._gravity(self._state.Eval(context)[:self._n]))


class RobotStation(StationBase):
    """The simulated arm behind the station's ports.

    .. pydrake_system::

        name: station
        input_ports:
        - actuation
        output_ports:
        - joint_state
        - measured_pose
        - applied_torque
        - joint_force
        - plant_state
        - body_poses
        - query_object

    ``actuation`` is the commanded joint torque (n) in the station's
    ``actuation_convention``; ``joint_state`` the encoders ``[theta; thd]``;
    ``measured_pose`` the end-effector sensor ``[p_WE; q_WE]`` (7, wxyz);
    ``applied_torque`` what the arm applied, in the same convention (the
    command after the torque limits, or the drives' output, ``ArmDrives``:
    a ``gravity_excluded`` arm adds its ``g(theta)`` after them);
    ``joint_force`` the friction and disturbance acting; ``plant_state``
    the true state, for logs.  The arm starts at the scenario's initial joint
    angles, at rest, in the station's default context.  With a bench sensor
    (``pose_sensor``) ``measured_pose`` is its latest delivered sample
    ``[p_SE; q_SE]``, and the station also exports ``pose_stamp``,
    ``true_pose``, ``world_pose`` and ``sensor_dropout``
    (:class:`~drake_anc.station.pose_sensor.PoseSensor`).

    Args:
        robot: the resolved arm.
        time_step: 0 for a continuous plant (the paper); > 0 a discrete
            plant at that period, its outputs computed from the current state
            and without joint position limits (as the continuous plant).
        meshcat: a Meshcat to draw the arm in (illustration geometry).
        actuation_convention: one of :data:`ACTUATION_CONVENTIONS`.
        actuators: the arm's drives (``resolved.actuators``), or None: the
            command applied as it is (or saturated at ``robot.torque_limits``).
        pickup: ``robot.pickup``: a body ``pickup_payload`` welded to the
            end-effector frame at ``pickup.position``, of zero mass until
            :meth:`set_payload_mass` (``run.simulate_closed_loop`` calls it at
            ``pickup.time``; a discrete plant feels it from its first step
            at or after it); None: no such body.  Only this plant has it.
        pose_sensor: the resolved ``robot.sensor`` (None: the ideal sensor).
        duration: the run's duration (s), with ``pose_sensor`` (its tables).
        command_ages: a driver's recorded delays to replay before the drives
            (:class:`~.command_replay.CommandReplay`, a discrete station
            only), or None: the command as it comes.
    """

    def __init__(self, robot: RobotModel, *, time_step=0.0, meshcat=None, actuation_convention="joint_torque",
                 name="station", actuators=None, pickup=None, pose_sensor=None, duration=None, command_ages=None):
        super().__init__(robot, time_step, actuation_convention)
        c = robot.config
        builder = DiagramBuilder()
        plant, scene_graph = AddMultibodyPlantSceneGraph(builder, time_step=self.time_step)
        plant.set_name("plant")
        scene_graph.set_name("scene_graph")
        instance = robot.add_to_plant(plant, joint_limits=self.time_step == 0.0)
        self.pickup, self._payload = None, None
        if pickup is not None:  # welded at the point, massless until picked up
            self.pickup = (float(pickup.time), float(pickup.mass))
            self._payload = plant.AddRigidBody("pickup_payload", instance, point_mass(0.0))
            plant.WeldFrames(plant.GetFrameByName(c.end_effector_frame, instance), self._payload.body_frame(),
                             RigidTransform(np.asarray(pickup.position, dtype=float)))
        if self.time_step > 0:
            plant.SetUseSampledOutputPorts(False)  # before Finalize
        plant.Finalize()
        plant.SetDefaultPositions(instance, robot.initial_positions)
        assert plant.num_velocities() == robot.n

        sensor = builder.AddNamedSystem("sensor", EndEffectorPoseSensor(robot.true_chain()) if pose_sensor is None
                                        else PoseSensor(robot.true_chain(), pose_sensor, robot.initial_positions,
                                                        duration, self.time_step > 0))
        forces = builder.AddNamedSystem("joint_forces", JointFrictionAndDisturbance(
            robot.coulomb_positive, robot.coulomb_negative, c.friction_smoothing_velocity,
            c.friction_scale, robot.disturbance_scale))
        state = plant.get_state_output_port()
        builder.Connect(state, sensor.GetInputPort("joint_state"))
        builder.Connect(state, forces.GetInputPort("joint_state"))
        builder.Connect(forces.GetOutputPort("generalized_force"), plant.get_applied_generalized_force_input_port())

        command_in, applied = self._limited_command(builder, robot, actuators)
        if command_ages is not None:
            if not self.time_step > 0:
                raise ValueError("command_ages: a replay of a driver's ticks needs a discrete station")
            replay = builder.AddNamedSystem("command_replay", CommandReplay(robot.n, self.time_step, command_ages))
            builder.Connect(replay.get_output_port(), command_in)
            command_in = replay.get_input_port()
        if actuation_convention == "gravity_excluded":
            gravity = builder.AddNamedSystem("gravity", GravityCompensation(robot))
            total = builder.AddNamedSystem("command_plus_gravity", Adder(2, robot.n))
            builder.Connect(state, gravity.GetInputPort("joint_state"))
            builder.Connect(applied, total.get_input_port(0))
            builder.Connect(gravity.GetOutputPort("gravity_torque"), total.get_input_port(1))
            builder.Connect(total.get_output_port(), plant.get_actuation_input_port())
        else:
            builder.Connect(applied, plant.get_actuation_input_port())
        builder.ExportInput(command_in, "actuation")
        builder.ExportOutput(state, "joint_state")
        builder.ExportOutput(sensor.GetOutputPort("measured_pose"), "measured_pose")
        for port in BENCH_SENSOR_PORTS if pose_sensor is not None else ():
            builder.ExportOutput(sensor.GetOutputPort(port), port)
        builder.ExportOutput(applied, "applied_torque")
        builder.ExportOutput(forces.GetOutputPort("generalized_force"), "joint_force")
        builder.ExportOutput(state, "plant_state")
        builder.ExportOutput(plant.get_body_poses_output_port(), "body_poses")
        builder.ExportOutput(scene_graph.get_query_output_port(), "query_object")
        self.visualizer = None
        if meshcat is not None:
            self.visualizer = MeshcatVisualizer.AddToBuilder(
                builder, scene_graph, meshcat, MeshcatVisualizerParams(role=Role.kIllustration, prefix="robot"))
        builder.BuildInto(self)
        self.set_name(name)
        self.plant = plant
        self.scene_graph = scene_graph

    def set_payload_mass(self, context, mass: float) -> None:
        """Sets the mass of ``pickup_payload`` (a point mass at its origin) in
        ``context``: the root context (of the station, or of a diagram holding
        it) or the plant's own."""
        try:
            self.plant.ValidateContext(context)  # the plant's own
        except RuntimeError:
            context = self.plant.GetMyMutableContextFromRoot(context)
        self._payload.SetSpatialInertiaInBodyFrame(context, point_mass(mass))

    @staticmethod
    def _limited_command(builder, robot, actuators):
        """The command's way in and the torque the arm applies: through the
        drives, a ``Saturation`` at the torque limits, or unchanged."""
        limits = robot.torque_limits
        if actuators is not None:
            through = builder.AddNamedSystem("drives", ArmDrives(
                actuators.torque_limits, actuators.torque_rate_limits, actuators.low_pass_hz, actuators.drive_period))
        elif limits is None:
            through = builder.AddNamedSystem("command", PassThrough(robot.n))
        else:
            through = builder.AddNamedSystem("torque_limits", Saturation(-limits, limits))
        return through.get_input_port(), through.get_output_port()


def point_mass(mass: float) -> SpatialInertia:
    """A point mass at the body's origin."""
    return SpatialInertia(mass, np.zeros(3), UnitInertia(0.0, 0.0, 0.0))


def make_station(resolved: ResolvedScenario, *, meshcat=None, hardware=False, time_step=None, name="station",
                 command_ages=None):
    """The station of a resolved scenario.

    Args:
        resolved: the scenario, resolved (``drake_anc.resolve``).
        meshcat: a Meshcat to draw the arm in (simulation only).
        hardware: False for the simulated :class:`RobotStation`; True for
            the same ports fed from a driver's messages
            (:class:`HardwareStationInterface`, in the controller's process).
        time_step: the station's period; default the scenario's (the
            fixed-rate controller's, or 0 for continuous time).
        command_ages: a driver's recorded command delays, replayed before
            the drives (``RobotStation``; simulation only).
    Returns:
        The station, a ``Diagram`` with the ports listed on its class.
    """
    if not isinstance(resolved, ResolvedScenario):
        raise TypeError(f"make_station takes a ResolvedScenario (drake_anc.resolve(scenario)), "
                        f"got {type(resolved).__name__}")
    period = resolved.station_period if time_step is None else float(time_step)
    convention = resolved.scenario.robot.actuation
    if hardware:
        return HardwareStationInterface(resolved.robot, time_step=period, actuation_convention=convention,
                                        name=name, pose_stamp=resolved.sensor is not None)
    return RobotStation(resolved.robot, time_step=period, meshcat=meshcat, actuation_convention=convention,
                        name=name, actuators=resolved.actuators, pickup=resolved.scenario.robot.pickup,
                        pose_sensor=resolved.sensor, duration=resolved.scenario.duration, command_ages=command_ages)
