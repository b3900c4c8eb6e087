"""Builds the closed-loop Diagram of one scenario (DESIGN.md §6).

    trajectory ─┐
    plant ─ body_poses ─> sensor ─┐
    plant ─ state ────────────────┼─> kinematic_loop ─ Z1 ─> rbf_basis ─ S ─┬─> weight_adaptation ─ W_hat ─┐
    estimator ─ phi_hat ──────────┘        │ Y_J^T Λ^T e1 ─> estimator        └────────────────────────────┼─> torque_controller ─ tau ─> plant
                                           └─ e2 ──────────────────────────────────────────────────────┘
    plant ─ state ─> joint_forces (friction, tau_ed) ─> plant.applied_generalized_force

The controller sees the true robot only through ``plant_state`` (joint
encoders) and the end-effector sensor; ``J_hat`` and ``Y_p`` come from the
estimated model ``puma560.kinematics()`` evaluated at ``phi_hat``.
"""

from dataclasses import dataclass, field
from typing import Dict, Optional

import numpy as np
from pydrake.geometry import MeshcatVisualizer, MeshcatVisualizerParams, Role
from pydrake.math import RigidTransform
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.multibody.tree import SpatialInertia
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput, Saturation, VectorLogSink

from . import puma560
from .estimator import KinematicParameterEstimator
from .joint_forces import JointFrictionAndDisturbance
from .kinematic_loop import KinematicLoop
from .rbf import network_from_config
from .rbf_basis import RbfBasis
from .scenario import Scenario, validate
from .sensor import EndEffectorPoseSensor
from .torque_controller import AdaptiveNeuralTorqueController
from .trajectory import trajectory_from_config
from .weight_adaptation import RbfWeightAdaptation

END_EFFECTOR_BODY = "link6"


@dataclass
class ClosedLoop:
    """The built diagram and handles to what runs and tests need."""

    diagram: Diagram
    plant: object
    scene_graph: object
    scenario: Scenario
    loggers: Dict[str, VectorLogSink] = field(default_factory=dict)
    visualizer: Optional[MeshcatVisualizer] = None

    def subsystem(self, name):
        return self.diagram.GetSubsystemByName(name)

    def set_initial_state(self, root_context):
        """Section V initial joint positions and velocities."""
        plant_context = self.plant.GetMyMutableContextFromRoot(root_context)
        self.plant.SetPositions(plant_context, np.asarray(self.scenario.plant.initial_positions))
        self.plant.SetVelocities(plant_context, np.asarray(self.scenario.plant.initial_velocities))


def add_payload(plant, model_instance, mass, position, radius=0.03):
    """Welds a solid sphere of ``mass`` (kg) with its centre at ``position``
    in the end-effector body's frame."""
    inertia = SpatialInertia.SolidSphereWithMass(mass, radius)
    body = plant.AddRigidBody("payload", model_instance, inertia)
    plant.WeldFrames(plant.GetBodyByName(END_EFFECTOR_BODY).body_frame(), body.body_frame(),
                     RigidTransform(np.asarray(position, dtype=float)))
    return body


@dataclass
class ControllerPlug:
    """What a controller builder is given to wire itself into the diagram.

    A controller reads only ``state`` (joint encoders), the ``sensor``'s
    measured end-effector pose and the ``trajectory``; the true ``plant`` is
    passed for its sizes and to connect the torque, never for its model."""

    builder: DiagramBuilder
    scenario: Scenario
    plant: object
    trajectory: object
    sensor: object
    state: object  # plant state output port
    kinematics: object  # the controller's estimated DH model

    def connect_trajectory(self, system, names=("pd", "pd_dot", "pd_ddot", "qd", "wd", "wd_dot")):
        for name in names:
            self.builder.Connect(self.trajectory.GetOutputPort(name), system.GetInputPort(name))

    def connect_measurements(self, system):
        """Everything a controller may read: the trajectory, the joint
        encoders (``plant_state``) and the measured end-effector pose.  A
        system with a ``reference`` input gets the stacked trajectory there,
        otherwise its six named ports; one with a ``pose`` input gets
        ``[p; q]``, otherwise ``p`` and ``q``."""
        connect = self.builder.Connect
        if system.HasInputPort("reference"):
            connect(self.trajectory.GetOutputPort("reference"), system.GetInputPort("reference"))
        else:
            self.connect_trajectory(system)
        connect(self.state, system.GetInputPort("plant_state"))
        if system.HasInputPort("pose"):
            connect(self.sensor.GetOutputPort("pose"), system.GetInputPort("pose"))
        else:
            connect(self.sensor.GetOutputPort("p"), system.GetInputPort("p"))
            connect(self.sensor.GetOutputPort("q"), system.GetInputPort("q"))


def add_adaptive_nn_controller(plug: ControllerPlug) -> Dict[str, object]:
    """The paper's controller: kinematic loop (15), estimator (25), RBF
    network (6) with weight law (26), torque (18).  ``network.enabled: false``
    is the ablation with ``W_hat = 0``."""
    s, builder, n = plug.scenario, plug.builder, plug.plant.num_velocities()
    c, k = s.controller, s.kinematics
    if c.sample_rate_hz > 0:
        return add_sampled_adaptive_nn_controller(plug)
    loop = builder.AddNamedSystem("kinematic_loop", KinematicLoop(
        plug.kinematics, c.Kp, c.Kv, c.null_space, c.max_condition_number,
        c.position_error, s.network.quaternion_input))
    estimator = builder.AddNamedSystem("estimator", KinematicParameterEstimator(
        k.initial_estimate, k.lower, k.upper, k.gain, k.adapt, k.composite_gain))
    network = network_from_config(s.network)
    basis = builder.AddNamedSystem("rbf_basis", RbfBasis(network))
    controller = builder.AddNamedSystem("torque_controller", AdaptiveNeuralTorqueController(
        network.num_nodes, c.K1, c.robust_bound, c.robust_epsilon))
    connect = builder.Connect
    plug.connect_measurements(loop)
    connect(estimator.GetOutputPort("phi_hat"), loop.GetInputPort("phi_hat"))
    connect(loop.GetOutputPort("regression_term"), estimator.GetInputPort("regression_term"))
    connect(loop.GetOutputPort("prediction_term"), estimator.GetInputPort("prediction_term"))
    connect(loop.GetOutputPort("Z1"), basis.GetInputPort("Z1"))
    connect(basis.GetOutputPort("S"), controller.GetInputPort("S"))
    connect(loop.GetOutputPort("e2"), controller.GetInputPort("e2"))
    ports = {
        "tau": controller.GetOutputPort("tau"),
        "e1": loop.GetOutputPort("e1"),
        "eq": loop.GetOutputPort("eq"),
        "e2": loop.GetOutputPort("e2"),
        "thd_d": loop.GetOutputPort("thd_d"),
        "jacobian_condition": loop.GetOutputPort("jacobian_condition"),
        "phi_hat": estimator.GetOutputPort("phi_hat"),
        "phi_hat_state": estimator.GetOutputPort("phi_hat_state"),
        "network_torque": controller.GetOutputPort("network_torque"),
    }
    if s.network.enabled:
        weights = builder.AddNamedSystem("weight_adaptation", RbfWeightAdaptation(
            network.num_nodes, n, s.network.gain, s.network.weight_bound, s.network.initial_weight))
        connect(basis.GetOutputPort("S"), weights.GetInputPort("S"))
        connect(loop.GetOutputPort("e2"), weights.GetInputPort("e2"))
        connect(weights.GetOutputPort("W_hat"), controller.GetInputPort("W_hat"))
        ports["Lw"] = weights.GetOutputPort("Lw")
        ports["Lw_state"] = weights.GetOutputPort("Lw_state")
    else:
        zero = builder.AddNamedSystem("zero_weights", ConstantVectorSource(np.zeros(network.num_nodes * n)))
        connect(zero.get_output_port(), controller.GetInputPort("W_hat"))
    return ports


def add_sampled_adaptive_nn_controller(plug: ControllerPlug) -> Dict[str, object]:
    """The paper's controller at ``controller.sample_rate_hz`` with zero-order
    hold; checks the sampling rule first (see ``sampled_controller``)."""
    import logging

    from .sampled_controller import SampledAdaptiveNnController, sampling_report
    s = plug.scenario
    c = s.controller
    period = 1.0 / c.sample_rate_hz
    report = sampling_report(s, period, rate_aware=c.rate_aware_robust_term)
    if not report.stable and not c.allow_unstable_sampling:
        raise ValueError(f"controller.sample_rate_hz: {report.message()}; raise the rate, set "
                         f"controller.rate_aware_robust_term: true, or controller.allow_unstable_sampling: "
                         f"true to run it anyway")
    if report.chatters:
        logging.getLogger("drake_anc").warning(report.message())
    controller = plug.builder.AddNamedSystem("sampled_controller", SampledAdaptiveNnController(
        s, network_from_config(s.network), period, robust_epsilon=report.effective_epsilon,
        kinematics=plug.kinematics))
    plug.connect_measurements(controller)
    ports = {name: controller.GetOutputPort(name) for name in ("tau", "phi_hat", "e1", "eq", "e2", "thd_d")}
    if s.network.enabled:
        ports["Lw"] = controller.GetOutputPort("Lw")
    return ports


def _controllers():
    from .baselines import adaptive_jacobian, computed_torque, joint_pd
    return {
        "adaptive_nn": add_adaptive_nn_controller,
        "computed_torque": computed_torque.add_computed_torque_controller,
        "joint_pd_gravity": joint_pd.add_joint_pd_gravity_controller,
        "adaptive_jacobian": adaptive_jacobian.add_adaptive_jacobian_controller,
    }


def build_closed_loop(scenario: Scenario, meshcat=None, true_phi=None) -> ClosedLoop:
    """One Diagram from one scenario.

    Args:
        scenario: a validated ``Scenario`` (validated again here).
        meshcat: if given, a ``MeshcatVisualizer`` of the illustration geometry.
        true_phi: the true kinematic lengths of the simulated robot (default:
            the PUMA 560 of DESIGN §5); the controller never sees them.
    """
    validate(scenario)
    s = scenario
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, time_step=0.0)
    plant.set_name("plant")
    scene_graph.set_name("scene_graph")
    model = puma560.add_puma560(plant, phi=true_phi)
    if s.plant.payload_mass > 0:
        add_payload(plant, model, s.plant.payload_mass, s.plant.payload_position)
    plant.Finalize()
    n = plant.num_velocities()
    kinematics = puma560.kinematics()
    if n != kinematics.n or plant.num_actuators() != n:
        raise ValueError(f"the controller's model has {kinematics.n} joints but the plant has "
                         f"{n} velocities and {plant.num_actuators()} actuators")

    trajectory = builder.AddNamedSystem("trajectory", trajectory_from_config(s.trajectory))
    sensor = builder.AddNamedSystem(
        "sensor", EndEffectorPoseSensor(plant, plant.GetBodyByName(END_EFFECTOR_BODY)))
    positive, negative = puma560.coulomb_link_side()
    forces = builder.AddNamedSystem("joint_forces", JointFrictionAndDisturbance(
        positive, negative, s.plant.friction_smoothing_velocity,
        s.plant.friction_scale, s.plant.disturbance_scale))
    state = plant.get_state_output_port()
    builder.Connect(plant.get_body_poses_output_port(), sensor.GetInputPort("body_poses"))
    builder.Connect(state, forces.GetInputPort("plant_state"))
    builder.Connect(forces.GetOutputPort("generalized_force"), plant.get_applied_generalized_force_input_port())

    plug = ControllerPlug(builder=builder, scenario=s, plant=plant, trajectory=trajectory,
                          sensor=sensor, state=state, kinematics=kinematics)
    controller_ports = _controllers()[s.controller.kind](plug)
    if s.plant.torque_limits:
        limit = np.asarray(s.plant.torque_limit_values, dtype=float)
        saturation = builder.AddNamedSystem("torque_limits", Saturation(-limit, limit))
        builder.Connect(controller_ports["tau"], saturation.get_input_port())
        builder.Connect(saturation.get_output_port(), plant.get_actuation_input_port())
        controller_ports["tau_applied"] = saturation.get_output_port()
    else:
        builder.Connect(controller_ports["tau"], plant.get_actuation_input_port())

    ports = {
        "plant_state": state,
        "p": sensor.GetOutputPort("p"),
        "q": sensor.GetOutputPort("q"),
        "pd": trajectory.GetOutputPort("pd"),
        "qd": trajectory.GetOutputPort("qd"),
        "joint_force": forces.GetOutputPort("generalized_force"),
        **controller_ports,
    }
    loggers = {}
    for name, port in ports.items():
        logger = LogVectorOutput(port, builder, publish_period=s.log_period)
        logger.set_name(f"log_{name}")
        loggers[name] = logger

    visualizer = None
    if meshcat is not None:
        visualizer = MeshcatVisualizer.AddToBuilder(
            builder, scene_graph, meshcat,
            MeshcatVisualizerParams(role=Role.kIllustration, prefix="robot"))

    diagram = builder.Build()
    diagram.set_name("drake_anc")
    return ClosedLoop(diagram=diagram, plant=plant, scene_graph=scene_graph, scenario=s,
                      loggers=loggers, visualizer=visualizer)
