"""The paper's controller wired from its blocks: the torque controller, the
kinematic-parameter estimator and the RBFNN weight adaptation, on the
trajectory's reference (docs/architecture.md draws it)."""

from __future__ import annotations

import numpy as np

from ..resolution import ResolvedScenario
from ..resolution.gains import weight_step_factor
from ..resolution.sampling import delay_step_scale
from .command_limits import command_limiter
from .estimator import KinematicParameterEstimator
from .pose_prediction import sensor_model, with_offset
from .rbf import network_from_config
from .slope_schedule import ScheduledRobustSlope
from .torque_controller import AdaptiveNeuralTorqueController
from .weight_adaptation import RbfWeightAdaptation


def add_adaptive_nn_controller(builder, station, trajectory, resolved: ResolvedScenario):
    """Adds the paper's controller (a resolved ``scenario.AdaptiveNn``).

    Args:
        builder: the DiagramBuilder holding ``station`` and ``trajectory``.
        station: reads its ``joint_state`` and ``measured_pose`` (and, with
            ``robot.sensor``, ``pose_stamp``), writes its ``actuation``.  In
            fixed-rate form (``sample_rate_hz > 0``) the station must step at
            the controller's period.
        trajectory: a system with the 19-wide ``reference`` port.
        resolved: the resolved scenario (per-joint gains, sampling rule).
    Returns:
        The named signal ports (for the logs).
    """
    robot = resolved.robot
    cfg = resolved.controller
    n = robot.n
    period = resolved.station_period
    if abs(period - station.time_step) > 1e-12:
        raise ValueError(f"the controller runs every {period} s but the station steps every {station.time_step} s")
    K1, bound = np.asarray(cfg.K1, dtype=float), np.asarray(cfg.robust_bound, dtype=float)
    epsilon = cfg.robust_epsilon
    schedule = None
    if period > 0:
        report = resolved.sampling
        epsilon = report.effective_epsilon
        schedule = ScheduledRobustSlope(robot, K1, bound, cfg.robust_epsilon, period,
                                        max(report.smooth_limit, report.h_lambda),
                                        stiffness_target=report.stiffness_cap)
    network = network_from_config(cfg.network, n)
    w = cfg.network
    centre, half = robot.joint_centre()
    sensor = resolved.sensor
    offset = sensor is not None and cfg.estimate_sensor_offset
    pose_sensor = None if sensor is None else sensor_model(sensor, cfg.pose_prediction, period, offset,
                                                          cfg.pose_filter_time)
    torque = builder.AddNamedSystem("torque_controller", AdaptiveNeuralTorqueController(
        robot.chain, network, Kp=cfg.Kp, Kv=cfg.Kv, K1=K1, robust_bound=bound, robust_epsilon=epsilon,
        parameter_box=(robot.lower, robot.upper),
        weight_set=(w.gain, w.weight_bound) if w.enabled else None,
        max_condition_number=cfg.max_condition_number, position_error=cfg.position_error,
        quaternion_input=w.quaternion_input, null_space_gain=cfg.null_space_gain, joint_center=centre,
        joint_half_range=half, slope_schedule=schedule, pose_sensor=pose_sensor,
        command_limiter=command_limiter(resolved)))
    e = cfg.estimator
    box = (robot.initial_estimate, robot.lower, robot.upper, np.asarray(e.gain, dtype=float))
    estimator = builder.AddNamedSystem("estimator", KinematicParameterEstimator(
        *(with_offset(*box) if offset else box), e.adapt, e.composite_gain, period=period))
    connect = builder.Connect
    connect(station.GetOutputPort("joint_state"), torque.GetInputPort("joint_state"))
    connect(station.GetOutputPort("measured_pose"), torque.GetInputPort("measured_pose"))
    connect(trajectory.GetOutputPort("reference"), torque.GetInputPort("reference"))
    connect(estimator.GetOutputPort("phi_hat"), torque.GetInputPort("phi_hat"))
    connect(torque.GetOutputPort("regression_term"), estimator.GetInputPort("regression_term"))
    connect(torque.GetOutputPort("prediction_term"), estimator.GetInputPort("prediction_term"))
    connect(torque.GetOutputPort("tau"), station.GetInputPort("actuation"))
    ports = {name: torque.GetOutputPort(name) for name in
             ("tau", "e1", "eq", "e2", "thd_d", "jacobian_condition", "network_torque")}
    if sensor is not None:  # the bench's sensor: its stamp, and the pose the loop used
        connect(station.GetOutputPort("pose_stamp"), torque.GetInputPort("pose_stamp"))
        ports["predicted_pose"] = torque.GetOutputPort("predicted_pose")
    if torque.HasOutputPort("tau_law"):
        ports.update({name: torque.GetOutputPort(name) for name in ("tau_law", "xi", "saturated")})
    ports["phi_hat"] = estimator.GetOutputPort("phi_hat")
    if w.enabled:
        weights = builder.AddNamedSystem("weight_adaptation", RbfWeightAdaptation(
            network.num_nodes, n, w.gain, w.weight_bound, w.initial_weight, period=period,
            lag_factor=(weight_step_factor(resolved.sampling.lag) * delay_step_scale(resolved.sampling)
                        if period > 0 else 1.0)))
        connect(torque.GetOutputPort("S"), weights.GetInputPort("S"))
        connect(torque.GetOutputPort(torque.weight_error), weights.GetInputPort("e2"))
        connect(weights.GetOutputPort("W_hat"), torque.GetInputPort("W_hat"))
        if period > 0:
            connect(torque.GetOutputPort("feedback_gain"), weights.GetInputPort("feedback_gain"))
        ports["Lw"] = weights.GetOutputPort("Lw")
    return ports
