"""The pose predictor (``drake_anc.controller.pose_prediction``) and what it
changes in the paper's controller on a bench sensor: the prediction against
the true pose (exact with exact kinematics, the interpolation's bound, the
estimated kinematics' error), the hold, the fresh flag and the held law, the
time-aligned composite term, the sensor offset estimated (and not without the
composite term), the trajectory's latch of the measured start pose; the
anchor filter (``pose_filter_time``: exact with exact kinematics, its noise
reduction against the filters' factors, the recursion and its hold through a
dropout, 0 = the predictor without it); and that nothing of it exists without
a sensor.  The station's own sensor is built
elsewhere: a stand-in (``pose_sensor_stand_in``) gives the samples."""

import dataclasses

import numpy as np
import pytest
from pydrake.common.eigen_geometry import AngleAxis
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem

import drake_anc.closed_loop as closed_loop
from drake_anc.controller.estimator import KinematicParameterEstimator
from drake_anc.controller.pose_prediction import (ANCHOR_SIZE, CONTINUOUS_HISTORY_PERIOD, OFFSET_BOUND,
                                                  PosePredictor, SensorModel, history_step, with_offset)
from drake_anc.controller.rbf import network_from_config
from drake_anc.controller.torque_controller import AdaptiveNeuralTorqueController
from drake_anc.controller.trajectory import TaskSpaceTrajectory
from drake_anc.core.quaternion import rotation_from_wxyz
from drake_anc.resolution import resolve
from drake_anc.resolution.task_path import task_path
from drake_anc.run import simulate_closed_loop
from drake_anc.scenario import NetworkConfig, load_scenario
from drake_anc.station import make_station
from pose_sensor_stand_in import StandInPoseSensor, StandInStation, pose_vector

LATENCY, RATE, H = 0.008, 120.0, CONTINUOUS_HISTORY_PERIOD


class JointMotion(LeafSystem):
    """``joint_state = [theta0 + a sin(w t); a w cos(w t)]``."""

    def __init__(self, theta0, amplitude, frequency):
        super().__init__()
        self.theta0, self.a, self.w = (np.asarray(v, dtype=float) for v in (theta0, amplitude, frequency))
        self.DeclareVectorOutputPort("joint_state", 2 * self.a.size, self._calc,
                                     prerequisites_of_calc={self.time_ticket()})

    def theta(self, t):
        return self.theta0 + self.a * np.sin(self.w * t)

    def _calc(self, context, output):
        t = context.get_time()
        output.SetFromVector(np.concatenate([self.theta(t), self.a * self.w * np.cos(self.w * t)]))

    def interpolation_bound(self, h):
        """``sum_j h^2 / 8 max |theta_j''|``: linear interpolation's error over a step ``h``, summed."""
        return float(np.sum(h * h / 8.0 * np.abs(self.a) * self.w ** 2))


@pytest.fixture(scope="module")
def arm(puma):
    """The PUMA's controller chain, true chain, true parameters, its reach and a motion."""
    true = puma.true_chain()
    L = true.lengths(true.nominal_parameters())
    phi = L[puma.chain.uncertain_index]
    reach = float(np.linalg.norm(L.reshape(-1, 3), axis=1).sum())  # |dp/dtheta_j| <= reach for every joint
    motion = JointMotion(puma.initial_positions, [0.4, 0.5, 0.6, 0.7, 0.8, 0.9], [3.0, 2.5, 2.0, 3.5, 4.0, 3.0])
    return dict(chain=puma.chain, true=true, phi=phi, reach=reach, motion=motion, puma=puma)


def sensor(mode="encoders", offset=False, period=H, filter_time=0.0, rate=RATE):
    return SensorModel(mode, LATENCY, rate, period, offset, filter_time)


def predictor_at(arm, t, sample, stamp, phi_hat, mode="encoders", offset=False, filter_time=0.0):
    """A predictor whose history holds the motion's angles at ``t`` (newest at
    the grid point before ``t``), its inputs fixed; returns (system, context)."""
    p = PosePredictor(arm["chain"], sensor(mode, offset, filter_time=filter_time), (arm["puma"].lower,
                                                                                   arm["puma"].upper))
    context = p.CreateDefaultContext()
    context.SetTime(t)
    newest = np.floor(t / H) * H
    m = arm["motion"]
    rows = [m.theta(newest - i * H) for i in range(p.sensor.history_length)]
    context.SetDiscreteState(0, np.concatenate([[newest, -np.inf], np.zeros(6), np.concatenate(rows)]))
    p.GetInputPort("joint_state").FixValue(context, np.concatenate([m.theta(t), np.zeros(6)]))
    p.GetInputPort("measured_pose").FixValue(context, sample)
    p.GetInputPort("pose_stamp").FixValue(context, [stamp])
    p.GetInputPort("phi_hat").FixValue(context, phi_hat)
    return p, context


def split(p, context):
    out = p.get_output_port().Eval(context)
    return out[:7], out[7], out[8:]


def pose_error(a, b):
    """Position error (m) and rotation angle (rad) between two ``[p; q]``."""
    R = rotation_from_wxyz(a[3:]).T @ rotation_from_wxyz(b[3:])
    sine = 0.5 * np.linalg.norm([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    return np.linalg.norm(a[:3] - b[:3]), np.arctan2(sine, 0.5 * (np.trace(R) - 1.0))


T = 0.5234  # between two history samples


# ------------------------------------------------------------------ the prediction at fixed inputs

def test_encoders_exact_with_exact_kinematics_and_no_latency(arm):
    theta = arm["motion"].theta(T)
    sample = arm["true"].pose(theta)
    p, context = predictor_at(arm, T, sample, T, arm["phi"])
    predicted, fresh, _ = split(p, context)
    np.testing.assert_allclose(predicted, arm["true"].pose(theta), atol=1e-13)
    assert fresh == 1.0


@pytest.mark.parametrize("age", [LATENCY, LATENCY + 7 * H, LATENCY + 20 * H])
def test_encoders_exact_on_the_history_grid_with_latency(arm, age):
    """A stamp on a history sample: ``theta(t_m)`` is that sample, and the
    prediction is the true pose now to rounding, however old the sample."""
    stamp = np.floor(T / H) * H - round(age / H) * H
    m = arm["motion"]
    p, context = predictor_at(arm, T, arm["true"].pose(m.theta(stamp)), stamp, arm["phi"])
    predicted, _, _ = split(p, context)
    dp, angle = pose_error(predicted, arm["true"].pose(m.theta(T)))
    assert dp < 1e-12 and angle < 1e-12
    hold_dp, _ = pose_error(arm["true"].pose(m.theta(stamp)), arm["true"].pose(m.theta(T)))
    assert hold_dp > 2e-3  # what the prediction removed (mm: the motion is fast)


@pytest.mark.parametrize("stamp", [T - LATENCY - 0.37 * H, T - LATENCY - 1.5 / RATE + 0.21 * H, T - 0.3 * H])
def test_encoders_within_the_interpolation_bound_off_the_grid(arm, stamp):
    """Off the grid ``theta(t_m)`` is interpolated (the last stamp lies
    between the newest sample and now): the error is at most ``reach sum_j
    h^2/8 max|theta_j''|`` in position and ``sum_j h^2/8 max|theta_j''|`` in angle."""
    m = arm["motion"]
    p, context = predictor_at(arm, T, arm["true"].pose(m.theta(stamp)), stamp, arm["phi"])
    predicted, _, _ = split(p, context)
    dp, angle = pose_error(predicted, arm["true"].pose(m.theta(T)))
    bound = m.interpolation_bound(H)
    assert 0 < dp <= arm["reach"] * bound
    assert angle <= bound


def test_estimated_kinematics_error_is_the_change_of_F_times_the_parameter_error(arm):
    """With ``phi_hat != phi`` the position error is ``(F(theta) -
    F(theta_m))(phi_hat - phi)`` exactly (the known terms cancel); the
    orientation does not depend on ``phi`` (E10) and stays exact."""
    m, chain = arm["motion"], arm["chain"]
    stamp = np.floor(T / H) * H - 9 * H
    phi_hat = arm["phi"] + np.array([0.03, -0.02, 0.04, -0.05])
    p, context = predictor_at(arm, T, arm["true"].pose(m.theta(stamp)), stamp, phi_hat)
    predicted, _, _ = split(p, context)
    F, _ = chain.position_basis(m.theta(T))
    F_m, _ = chain.position_basis(m.theta(stamp))
    truth = arm["true"].pose(m.theta(T))
    np.testing.assert_allclose(predicted[:3] - truth[:3], (F - F_m) @ (phi_hat - arm["phi"]), atol=1e-13)
    assert pose_error(predicted, truth)[1] < 1e-12


def test_a_turned_sensor_frame_keeps_the_orientation_exact(arm):
    """In a sensor frame turned by ``R_SW`` the predicted orientation is
    still exact (``R_m R(theta_m)^T`` is ``R_SW``); the position is off by
    ``(I - R_SW)(p(theta) - p(theta_m))``: the controller takes S for W."""
    m = arm["motion"]
    X_SW = RigidTransform(RollPitchYaw(0.02, -0.03, 0.05), [0.01, 0.02, -0.03])
    stamp = np.floor(T / H) * H - 9 * H

    def in_S(theta):
        return pose_vector(X_SW @ RigidTransform(RotationMatrix(rotation_from_wxyz(arm["true"].pose(theta)[3:])),
                                                 arm["true"].pose(theta)[:3]))

    p, context = predictor_at(arm, T, in_S(m.theta(stamp)), stamp, arm["phi"])
    predicted, _, _ = split(p, context)
    truth = in_S(m.theta(T))
    assert pose_error(predicted, truth)[1] < 1e-12
    step = arm["true"].pose(m.theta(T))[:3] - arm["true"].pose(m.theta(stamp))[:3]
    np.testing.assert_allclose(predicted[:3] - truth[:3], (np.eye(3) - X_SW.rotation().matrix()) @ step,
                               atol=1e-13)


def test_hold_is_the_sample(arm):
    m = arm["motion"]
    stamp = T - LATENCY - 0.4 / RATE
    sample = arm["true"].pose(m.theta(stamp)) + np.array([1e-3, -2e-3, 3e-3, 0, 0, 0, 0])
    p, context = predictor_at(arm, T, sample, stamp, arm["phi"], mode="hold")
    predicted, fresh, _ = split(p, context)
    np.testing.assert_array_equal(predicted, sample)
    assert fresh == 1.0


@pytest.mark.parametrize("mode", ["encoders", "hold"])
def test_fresh_flag_at_its_edges(arm, mode):
    """Fresh while ``t - stamp <= latency + 1.5 / rate``; the composite term is 0 when not."""
    edge = LATENCY + 1.5 / RATE
    m = arm["motion"]
    for age, expected in ((edge - 1e-7, 1.0), (edge + 1e-7, 0.0)):
        stamp = T - age
        p, context = predictor_at(arm, T, arm["true"].pose(m.theta(stamp)), stamp, arm["phi"] + 0.01, mode=mode)
        _, fresh, term = split(p, context)
        assert fresh == expected
        assert (np.abs(term).max() > 0) == bool(expected)


def test_composite_term_is_time_aligned_with_the_sample(arm):
    """``[F(theta_m)^T r; r]``, ``r = p_hat(theta_m) + d_hat - p_m``: the
    model at the sample's angles against the sample, whatever the encoders now."""
    m, chain = arm["motion"], arm["chain"]
    stamp = np.floor(T / H) * H - 10 * H
    d_true, d_hat = np.array([0.02, -0.03, 0.01]), np.array([0.005, 0.0, -0.01])
    phi_hat = arm["phi"] + np.array([0.01, 0.0, -0.02, 0.03])
    sample = arm["true"].pose(m.theta(stamp)) + np.concatenate([d_true, np.zeros(4)])
    p, context = predictor_at(arm, T, sample, stamp, np.concatenate([phi_hat, d_hat]), offset=True)
    predicted, _, term = split(p, context)
    theta_m = m.theta(stamp)
    F_m, _ = chain.position_basis(theta_m)
    r = chain.position(theta_m, phi_hat) + d_hat - sample[:3]
    np.testing.assert_allclose(term, np.concatenate([F_m.T @ r, r]), atol=1e-13)
    # d_hat cancels in the prediction (a constant offset moves no displacement)
    np.testing.assert_allclose(predicted[:3], sample[:3] + chain.position(m.theta(T), phi_hat)
                               - chain.position(theta_m, phi_hat), atol=1e-13)


def test_the_box_clips_phi_hat_and_d_hat(arm):
    m = arm["motion"]
    stamp = T - LATENCY
    sample = arm["true"].pose(m.theta(stamp))
    outside = np.concatenate([arm["puma"].upper + 0.2, [0.3, -0.3, 0.0]])
    inside = np.concatenate([arm["puma"].upper, [OFFSET_BOUND, -OFFSET_BOUND, 0.0]])
    a = split(*predictor_at(arm, T, sample, stamp, outside, offset=True))
    b = split(*predictor_at(arm, T, sample, stamp, inside, offset=True))
    np.testing.assert_array_equal(np.concatenate([a[0], a[2]]), np.concatenate([b[0], b[2]]))


# ------------------------------------------------------------------ inside the torque controller

def make_controller(puma, pose_sensor):
    network = network_from_config(NetworkConfig(num_nodes=5), 6)
    return AdaptiveNeuralTorqueController(puma.chain, network, Kp=2.0, Kv=5.0, K1=20.0, robust_bound=20.0,
                                          robust_epsilon=0.5, parameter_box=(puma.lower, puma.upper),
                                          weight_set=(4.0, 10.0), pose_sensor=pose_sensor)


@pytest.mark.parametrize("offset", [False, True])
def test_torque_controller_runs_on_the_prediction_and_holds_the_law_in_a_dropout(arm, offset):
    puma, m = arm["puma"], arm["motion"]
    system = make_controller(puma, sensor(offset=offset))
    k = 3 if offset else 0
    assert system.GetInputPort("phi_hat").size() == 4 + k
    for name in ("regression_term", "prediction_term"):
        assert system.GetOutputPort(name).size() == 4 + k
    context = system.CreateDefaultContext()
    context.SetTime(T)
    theta = m.theta(T)
    system.GetInputPort("joint_state").FixValue(context, np.concatenate([theta, 0.1 * np.ones(6)]))
    system.GetInputPort("phi_hat").FixValue(context, np.concatenate([arm["phi"] - 0.05, np.full(k, 0.01)]))
    system.GetInputPort("reference").FixValue(context, np.concatenate(
        [arm["true"].pose(theta)[:3] + 0.01, [0.01, 0, 0], np.zeros(3), arm["true"].pose(theta)[3:], np.zeros(6)]))
    system.GetInputPort("W_hat").FixValue(context, np.zeros(system.l * 6))
    system.GetInputPort("measured_pose").FixValue(context, arm["true"].pose(theta))
    for stamp, fresh in ((T - LATENCY, 1.0), (T - LATENCY - 2.0 / RATE, 0.0)):
        system.GetInputPort("pose_stamp").FixValue(context, [stamp])
        assert system.GetOutputPort("pose_fresh").Eval(context)[0] == fresh
        predicted = system.GetOutputPort("predicted_pose").Eval(context)
        e1 = system.GetOutputPort("e1").Eval(context)
        np.testing.assert_allclose(e1[:3], arm["true"].pose(theta)[:3] + 0.01 - predicted[:3], atol=1e-15)
        regression = system.GetOutputPort("regression_term").Eval(context)
        prediction = system.GetOutputPort("prediction_term").Eval(context)
        assert np.all(regression[4:] == 0.0)  # no column for d_hat in Y_J
        assert (np.abs(regression[:4]).max() > 0) == bool(fresh)
        assert (np.abs(prediction).max() > 0) == bool(fresh)
        if offset and fresh:
            assert np.abs(prediction[4:]).max() > 0


def test_nothing_is_declared_without_a_sensor(puma):
    system = make_controller(puma, None)
    names = [system.get_input_port(i).get_name() for i in range(system.num_input_ports())]
    assert names == ["joint_state", "measured_pose", "reference", "phi_hat", "W_hat"]
    assert not system.HasOutputPort("predicted_pose") and system.predictor is None
    assert system.GetInputPort("phi_hat").size() == 4
    trajectory = TaskSpaceTrajectory.from_path(resolve(load_scenario(data="{}")).path)
    assert trajectory.num_input_ports() == 0 and trajectory.num_discrete_state_groups() == 0


# ------------------------------------------------------------------ the history, in time, with a stand-in sensor

def test_history_and_latch_carry_the_prediction_through_latency_and_a_long_dropout(arm):
    """A stand-in sensor at 120 Hz, 8 ms late, losing every sample taken in
    0.30-0.40 s (longer than the history): the prediction stays within the
    interpolation bound of the true pose (the sample's angles latched),
    the flag is 0 once the last sample is too old; the hold lags by far more."""
    m, puma = arm["motion"], arm["puma"]
    builder = DiagramBuilder()
    motion = builder.AddSystem(JointMotion(m.theta0, m.a, m.w))
    stand_in = builder.AddSystem(StandInPoseSensor(arm["true"], m.theta0, RATE, LATENCY, dropouts=[(0.30, 0.40)]))
    p = builder.AddSystem(PosePredictor(arm["chain"], sensor(), (puma.lower, puma.upper)))
    builder.Connect(motion.get_output_port(), stand_in.GetInputPort("joint_state"))
    builder.Connect(motion.get_output_port(), p.GetInputPort("joint_state"))
    builder.Connect(stand_in.GetOutputPort("measured_pose"), p.GetInputPort("measured_pose"))
    builder.Connect(stand_in.GetOutputPort("pose_stamp"), p.GetInputPort("pose_stamp"))
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    p.GetInputPort("phi_hat").FixValue(p.GetMyMutableContextFromRoot(context), arm["phi"])
    simulator.Initialize()
    bound = arm["reach"] * m.interpolation_bound(H)
    edge = LATENCY + 1.5 / RATE
    worst, hold_worst, stale = 0.0, 0.0, 0
    for t in np.arange(0.0005, 0.6, 0.0013):
        simulator.AdvanceTo(t)
        pc = p.GetMyContextFromRoot(context)
        predicted, fresh, _ = split(p, pc)
        truth = arm["true"].pose(m.theta(t))
        stamp = stand_in.GetOutputPort("pose_stamp").Eval(stand_in.GetMyContextFromRoot(context))[0]
        assert fresh == (1.0 if t - stamp <= edge + 1e-9 else 0.0)
        stale += fresh == 0.0
        worst = max(worst, pose_error(predicted, truth)[0])
        hold_worst = max(hold_worst, pose_error(p.GetInputPort("measured_pose").Eval(pc), truth)[0])
    assert stale > 40  # the dropout was seen (0.10 s less the threshold, every 1.3 ms)
    assert worst <= bound
    assert hold_worst > 1000 * bound


# ------------------------------------------------------------------ the sensor offset

class TrueReference(LeafSystem):
    """The true arm's pose and velocity in ``S`` as the reference (a stand-in
    for a loop that tracks perfectly; ``S`` only translated from ``W``)."""

    def __init__(self, stand_in, true_chain):
        super().__init__()
        self._sensor, self._true = stand_in, true_chain
        self._x = self.DeclareVectorInputPort("joint_state", 12)
        self.DeclareVectorOutputPort("reference", 19, self._calc, prerequisites_of_calc={self._x.ticket()})

    def _calc(self, context, output):
        x = self._x.Eval(context)
        pose = self._sensor.true_pose(x[:6])
        V = self._true.jacobian(x[:6], self._true.nominal_parameters()) @ x[6:]
        output.SetFromVector(np.concatenate([pose[:3], V[:3], np.zeros(3), pose[3:], V[3:], np.zeros(3)]))


@pytest.mark.parametrize("g", [0.0, 5.0])
def test_sensor_offset_is_seen_by_the_composite_term_only(arm, g):
    """A sensor frame translated by ``frame_offset`` (``d = p_SE - p_WE =
    -frame_offset``), 120 Hz, 8 ms late, the arm moving through a rich
    motion, the reference its true pose (a loop tracking perfectly).  With
    composite gain 0 and law (25) moving ``phi_hat`` from 30 % off, ``d_hat``
    stays 0: ``Y_J`` has no column for a constant offset.  With gain 5 and
    the chain's parameters known (their gain 0), ``d_hat`` converges to
    ``d`` at the rate ``Gamma g`` (the term is time-aligned: no latency
    error).  With both adapting the two separate only as fast as the motion
    turns ``F`` (docs: the offset estimation), which this test does not wait for."""
    puma, m = arm["puma"], arm["motion"]
    offset = np.array([-0.02, 0.03, -0.01])
    builder = DiagramBuilder()
    motion = builder.AddSystem(JointMotion(m.theta0, m.a, m.w))
    stand_in = builder.AddSystem(StandInPoseSensor(arm["true"], m.theta0, RATE, LATENCY,
                                                   X_WS=RigidTransform(offset)))
    reference = builder.AddSystem(TrueReference(stand_in, arm["true"]))
    network = network_from_config(NetworkConfig(num_nodes=5), 6)
    torque = builder.AddSystem(AdaptiveNeuralTorqueController(
        puma.chain, network, Kp=2.0, Kv=5.0, K1=20.0, robust_bound=20.0, robust_epsilon=0.5,
        parameter_box=(puma.lower, puma.upper), pose_sensor=sensor(offset=True)))
    phi0 = 0.7 * arm["phi"] if g == 0.0 else arm["phi"]
    initial, lower, upper, gain = with_offset(phi0, puma.lower, puma.upper, np.full(4, 2.0))
    np.testing.assert_array_equal(np.concatenate([initial[4:], lower[4:], upper[4:], gain[4:]]),
                                  [0, 0, 0, -OFFSET_BOUND, -OFFSET_BOUND, -OFFSET_BOUND, OFFSET_BOUND,
                                   OFFSET_BOUND, OFFSET_BOUND, 2.0, 2.0, 2.0])
    if g > 0:
        gain[:4] = 0.0  # the chain's parameters known
    estimator = builder.AddSystem(KinematicParameterEstimator(initial, lower, upper, gain, composite_gain=g))
    for source, sink in ((motion.get_output_port(), stand_in.GetInputPort("joint_state")),
                         (motion.get_output_port(), reference.GetInputPort("joint_state")),
                         (motion.get_output_port(), torque.GetInputPort("joint_state")),
                         (reference.get_output_port(), torque.GetInputPort("reference")),
                         (stand_in.GetOutputPort("measured_pose"), torque.GetInputPort("measured_pose")),
                         (stand_in.GetOutputPort("pose_stamp"), torque.GetInputPort("pose_stamp")),
                         (estimator.GetOutputPort("phi_hat"), torque.GetInputPort("phi_hat")),
                         (torque.GetOutputPort("regression_term"), estimator.GetInputPort("regression_term")),
                         (torque.GetOutputPort("prediction_term"), estimator.GetInputPort("prediction_term"))):
        builder.Connect(source, sink)
    simulator = Simulator(builder.Build())
    simulator.Initialize()
    simulator.AdvanceTo(1.0)
    phi_hat = estimator.GetOutputPort("phi_hat").Eval(estimator.GetMyContextFromRoot(simulator.get_context()))
    d = -offset
    if g == 0.0:
        assert np.all(phi_hat[4:] == 0.0)
        assert np.abs(phi_hat[:4] - phi0).max() > 1e-3  # law (25) did act
    else:
        np.testing.assert_array_equal(phi_hat[:4], arm["phi"])
        # e^(-Gamma g t) = e^-10 of the initial error, plus the history's interpolation
        assert np.linalg.norm(phi_hat[4:] - d) < 1e-3 * np.linalg.norm(d)


# ------------------------------------------------------------------ closed loop on a stand-in station

SCENARIO = """
duration: 1.0
robot:
  kinematic_parameters: {initial_estimate: [0.4318, 0.0203, 0.15005, 0.4318]}
  sensor: {rate_hz: 120.0, latency: 0.008, frame_offset: [-0.02, 0.03, -0.01]}
trajectory: !Sinusoid {relative_to_start: true, center: [0.0, 0.0, 0.0], frequency: 1.0, ramp_rate: 5.0}
controller: !AdaptiveNn {estimate_sensor_offset: true}
"""


def test_closed_loop_on_a_stand_in_station(monkeypatch):
    """The paper's controller on the PUMA with a stand-in sensor (120 Hz,
    8 ms, a translated frame, a dropout 0.5-0.6 s), its kinematic estimate
    starting exact: the bench's signals logged, the reference beginning at
    the measured start pose, ``d_hat`` at 0 without the composite term, the
    law held exactly while the sample is stale, the predicted pose 20
    times closer to the true one than the held sample (measured: 0.016 mm
    against 2.5 mm RMS; from Section V's estimate, 0.1 m for all four, 2.3 against 3.7 mm)."""
    resolved = resolve(load_scenario(data=SCENARIO))
    bare = dataclasses.replace(resolved, sensor=None)

    def stand_in_station(resolved, meshcat=None, command_ages=None):
        assert command_ages is None  # (no recorded delays to replay here)
        c = resolved.sensor.config
        return StandInStation(make_station(bare), StandInPoseSensor(
            resolved.robot.true_chain(), resolved.robot.initial_positions, c.rate_hz, c.latency,
            X_WS=resolved.sensor.X_WS, dropouts=[(0.5, 0.6)], duration=resolved.scenario.duration))

    monkeypatch.setattr(closed_loop, "make_station", stand_in_station)
    loop = closed_loop.build_closed_loop(resolved)
    assert loop.subsystem("torque_controller").predictor is not None
    result = simulate_closed_loop(loop, chunks=4)
    assert not result.diverged
    logs = result.logs
    for name, size in (("predicted_pose", 7), ("true_pose", 7), ("world_pose", 7), ("pose_stamp", 1),
                       ("sensor_dropout", 1), ("phi_hat", 7)):
        assert logs[name].shape[1] == size
    assert "tau_applied" not in logs
    np.testing.assert_allclose(logs["pd"][0], logs["p"][0], atol=1e-12)  # the latch: it starts at the sample
    assert np.all(logs["phi_hat"][:, 4:] == 0.0)
    # the dropout: the law held while the sample is older than latency + 1.5 / rate, and only then
    t, stale = logs["t"], logs["t"] - logs["pose_stamp"][:, 0] > LATENCY + 1.5 / RATE + 1e-9
    assert np.all(logs["sensor_dropout"][(t >= 0.5) & (t < 0.6), 0] == 1.0) and stale.sum() >= 5
    last, first = (np.ceil(0.5 * RATE) - 1) / RATE, np.ceil(0.6 * RATE) / RATE  # around the lost samples
    assert np.all(stale == ((t > last + LATENCY + 1.5 / RATE) & (t < first + LATENCY)))
    still = np.all(np.diff(logs["phi_hat"][:, :4], axis=0) == 0.0, axis=1)
    np.testing.assert_array_equal(still[stale[:-1] & stale[1:]], True)  # both ends stale: held throughout
    assert not np.any(still[~stale[:-1] & ~stale[1:] & (t[:-1] > 0.1)])
    moving = logs["t"] > 0.3
    predicted = np.linalg.norm(logs["predicted_pose"][moving, :3] - logs["true_pose"][moving, :3], axis=1)
    held = np.linalg.norm(logs["p"][moving] - logs["true_pose"][moving, :3], axis=1)
    assert np.sqrt(np.mean(predicted ** 2)) < 0.05 * np.sqrt(np.mean(held ** 2))


@pytest.mark.parametrize("kind", ["sinusoid", "waypoints"])
def test_trajectory_latches_the_measured_start_pose(kind):
    """With a start pose, the block's reference is the path made relative to
    the pose on ``measured_pose`` at initialization, as ``task_path`` makes
    it (the default state: the start pose, the reference unchanged)."""
    text = {"sinusoid": "trajectory: !Sinusoid {relative_to_start: true, orientation: {rocking_amplitude: 0.3}}",
            "waypoints": "trajectory: !Waypoints {waypoints: [{time: 0}, {time: 2, position: [0.1, 0, 0.05], "
                         "rpy_deg: [0, 20, 30]}]}"}[kind]
    resolved = resolve(load_scenario(data=text))
    cfg, X0 = resolved.scenario.trajectory, resolved.X_WE_start
    block = TaskSpaceTrajectory.from_path(resolved.path, start_pose=X0)
    plain = TaskSpaceTrajectory.from_path(resolved.path)
    X_m = RigidTransform(RollPitchYaw(0.01, -0.02, 0.03), [0.004, -0.003, 0.002]) @ X0
    latched = TaskSpaceTrajectory.from_path(task_path(cfg, X_m))
    context, plain_context, latched_context = (s.CreateDefaultContext() for s in (block, plain, latched))
    block.GetInputPort("measured_pose").FixValue(context, pose_vector(X_m))
    for t in (0.0, 0.7, 1.9):
        for c in (context, plain_context):
            c.SetTime(t)
        np.testing.assert_allclose(block.GetOutputPort("reference").Eval(context),
                                   plain.GetOutputPort("reference").Eval(plain_context), atol=1e-15)
    block.ExecuteInitializationEvents(context)
    for t in (0.0, 0.7, 1.9):
        context.SetTime(t)
        latched_context.SetTime(t)
        np.testing.assert_allclose(block.GetOutputPort("reference").Eval(context),
                                   latched.GetOutputPort("reference").Eval(latched_context), atol=1e-12)


# ------------------------------------------------------------------ the anchor filter (pose_filter_time)

GRID_RATE = 125.0  # samples every 8 ms: on the 1 ms history grid, so theta(t_m) is exact


def filtered_run(arm, filter_time, times, phi_hat=None, noise=(0.0, 0.0), dropouts=(), X_WS=None, duration=1.0):
    """The motion, a stand-in sensor at ``GRID_RATE``, 8 ms late, and a
    predictor with ``filter_time``; per instant of ``times``: the prediction,
    the true pose, the stamp, the flag, the anchor (the filter's state)."""
    m, puma = arm["motion"], arm["puma"]
    builder = DiagramBuilder()
    motion = builder.AddSystem(JointMotion(m.theta0, m.a, m.w))
    stand_in = builder.AddSystem(StandInPoseSensor(arm["true"], m.theta0, GRID_RATE, LATENCY, X_WS=X_WS,
                                                   position_noise=noise[0], orientation_noise_deg=noise[1],
                                                   dropouts=dropouts, duration=duration, seed=7))
    p = builder.AddSystem(PosePredictor(arm["chain"], sensor(filter_time=filter_time, rate=GRID_RATE),
                                        (puma.lower, puma.upper)))
    builder.Connect(motion.get_output_port(), stand_in.GetInputPort("joint_state"))
    builder.Connect(motion.get_output_port(), p.GetInputPort("joint_state"))
    builder.Connect(stand_in.GetOutputPort("measured_pose"), p.GetInputPort("measured_pose"))
    builder.Connect(stand_in.GetOutputPort("pose_stamp"), p.GetInputPort("pose_stamp"))
    simulator = Simulator(builder.Build())
    context = simulator.get_mutable_context()
    p.GetInputPort("phi_hat").FixValue(p.GetMyMutableContextFromRoot(context), arm["phi"] if phi_hat is None
                                       else phi_hat)
    simulator.Initialize()
    out = []
    for t in times:
        simulator.AdvanceTo(t)
        pc = p.GetMyContextFromRoot(context)
        predicted, fresh, _ = split(p, pc)
        out.append(dict(t=t, predicted=predicted, truth=stand_in.true_pose(m.theta(t)), fresh=fresh,
                        stamp=p.GetInputPort("pose_stamp").Eval(pc)[0],
                        anchor=pc.get_discrete_state(1).get_value().copy()))
    return out, stand_in, p


def test_filtered_prediction_exact_with_exact_kinematics_and_no_noise(arm):
    """Exact kinematics, no noise, the sensor frame translated by 3 cm: the
    residual ``p_m - p_hat(theta_m)`` is the frame's offset at every sample
    and the orientation residual ``R_m R_hat(theta_m)^T`` the identity, so the
    filtered prediction is the true pose to rounding, through a 0.1 s dropout
    too; the residual's rate stays 0."""
    times = np.arange(0.0005, 0.6, 0.0013)
    out, _, _ = filtered_run(arm, 0.03, times, dropouts=[(0.30, 0.40)],
                             X_WS=RigidTransform([0.01, -0.02, 0.02]))
    errors = np.array([pose_error(o["predicted"], o["truth"]) for o in out])
    assert sum(o["fresh"] == 0.0 for o in out) > 40  # the dropout was seen
    assert errors[:, 0].max() < 1e-11 and errors[:, 1].max() < 1e-11
    assert max(np.abs(o["anchor"][8:]).max() for o in out) < 1e-9


def line_filter_response(xi, period, age, count=2000):
    """The filters' responses to one unit of noise on one axis at sample 0:
    the fading-memory line's prediction ``p_a + b age`` after each sample, and
    the first-order filter's (the orientation's); for their variance and autocovariance."""
    line, first = np.zeros(count), np.zeros(count)
    level, rate, x = 0.0, 0.0, 0.0
    for k in range(count):
        z = 1.0 if k == 0 else 0.0
        y = z - (level + rate * period)
        level, rate = level + rate * period + (1 - xi * xi) * y, rate + (1 - xi) ** 2 / period * y
        x += (1 - xi) * (z - x)
        line[k], first[k] = level + rate * age, x
    return line, first


def rms_and_sampling_error(h, samples, axes=3):
    """The expected RMS of a filtered white noise (unit variance, response
    ``h``) over ``samples`` consecutive samples on ``axes`` independent axes,
    and the standard error of that RMS (Gaussian: Var(mean e^2) = 2/N sum_l c_l^2)."""
    c = np.correlate(h, h, mode="full")[h.size - 1:]
    variance = c[0]
    var_of_mean_square = 2.0 / (samples * axes) * (c[0] ** 2 + 2.0 * np.sum(c[1:samples] ** 2))
    return 3 ** 0.5 * np.sqrt(variance), 3 ** 0.5 * np.sqrt(var_of_mean_square) / (2.0 * np.sqrt(variance))


def test_filter_reduces_the_noise_by_the_filters_factors(arm):
    """Exact kinematics, the lab's noise (0.2 mm, 0.1 deg per axis), 125 Hz,
    8 ms late, filter time 30 ms (``xi = exp(-T / tau)``): evaluated 0.5 ms
    after each delivery (age ``u = 8.5 ms``), the orientation's error is the
    first-order filter's, RMS ``sqrt(3) sigma sqrt((1 - xi) / (1 + xi))``
    (``N = (1 + xi) / (1 - xi)`` effective samples), and the position's the
    fading-memory line's at ``u`` (docs: the variance ``V(u)``), both within
    4 standard errors of the run's sampling error; the samples themselves
    carry the full noise."""
    tau, T, sigma_p, sigma_o = 0.03, 1.0 / GRID_RATE, 2e-4, np.radians(0.1)
    xi, age = np.exp(-T / tau), LATENCY + 0.0005
    stamps = np.arange(60, 500) * T  # after the start (xi^60 < 1e-6 of the initial sample's weight)
    out, stand_in, _ = filtered_run(arm, tau, stamps + age, noise=(sigma_p, 0.1), duration=4.2)
    assert all(abs(o["stamp"] - s) < 1e-9 for o, s in zip(out, stamps))
    dp = np.array([o["predicted"][:3] - o["truth"][:3] for o in out])
    angle = np.array([pose_error(o["predicted"], o["truth"])[1] for o in out])
    line, first = line_filter_response(xi, T, age)
    # the closed forms of docs/blocks.md, "The anchor filter"
    u = age / T
    V = ((1 - xi) * (1 + 4 * xi + 5 * xi ** 2) + 2 * u * (1 - xi) ** 2 * (1 + 3 * xi)
         + 2 * u * u * (1 - xi) ** 3) / (1 + xi) ** 3
    np.testing.assert_allclose([np.sum(line ** 2), np.sum(first ** 2)], [V, (1 - xi) / (1 + xi)], rtol=1e-9)
    for errors, h, sigma in ((np.linalg.norm(dp, axis=1), line, sigma_p), (angle, first, sigma_o)):
        expected, standard_error = rms_and_sampling_error(h, len(out))
        measured = np.sqrt(np.mean(errors ** 2)) / sigma
        assert abs(measured - expected) < 4 * standard_error, (measured, expected, standard_error)
        assert expected + 4 * standard_error < 3 ** 0.5  # a reduction that the test tells from none
    raw = np.array([stand_in.sample(arm["motion"].theta(s), int(round(s * GRID_RATE)))[:3]
                    - stand_in.true_pose(arm["motion"].theta(s))[:3] for s in stamps])
    raw_rms = np.sqrt(np.mean(np.sum(raw ** 2, axis=1))) / sigma_p
    assert abs(raw_rms - 3 ** 0.5) < 4 * rms_and_sampling_error(np.array([1.0]), len(out))[1]


def reference_anchor(arm, phi_hat, stand_in, stamps, tau):
    """The filter's recursion written out (numpy and Drake) over the samples
    delivered at ``stamps``: ``{stamp: (p_a, R_a, b, theta_a)}``."""
    chain, m = arm["chain"], arm["motion"]
    first = stamps[0]
    p_a, R_a = stand_in.true_pose(m.theta0)[:3], rotation_from_wxyz(stand_in.true_pose(m.theta0)[3:])
    b, theta_a, last = np.zeros(3), m.theta0, first
    out = {first: (p_a, R_a, b, theta_a)}
    for s in stamps[1:]:
        theta = m.theta(s)
        sample = stand_in.sample(theta, int(round(s * GRID_RATE)))
        dt = s - last
        xi = np.exp(-dt / tau)
        prior = p_a + chain.position(theta, phi_hat) - chain.position(theta_a, phi_hat) + b * dt
        prior_R = R_a @ chain.rotation(theta_a).T @ chain.rotation(theta)
        y = sample[:3] - prior
        p_a, b = prior + (1 - xi * xi) * y, b + (1 - xi) ** 2 / dt * y
        turn = RotationMatrix(prior_R).inverse() @ RotationMatrix(rotation_from_wxyz(sample[3:]))
        step = turn.ToAngleAxis()
        R_a = prior_R @ RotationMatrix(AngleAxis((1 - xi) * step.angle(), step.axis())).matrix()
        theta_a, last = theta, s
        out[s] = (p_a, R_a, b, theta_a)
    return out


def test_filter_recursion_and_its_residual_held_through_a_dropout(arm):
    """Estimated kinematics (``phi_hat != phi``: the residual drifts, its
    rate ``b`` is not 0), noise, a dropout 0.30-0.45 s: at every instant the
    prediction is the recursion's anchor carried to now, ``p_a + b min(t -
    t_a, fresh_age) + p_hat(theta) - p_hat(theta_a)``, ``R_a R_hat(theta_a)^T
    R_hat(theta)``, computed apart (the first sample after the dropout with its
    long ``dt``); while the sample is stale the anchor does not move and the
    residual ``predicted - p_hat(theta)`` is held."""
    tau = 0.03
    chain, m = arm["chain"], arm["motion"]
    phi_hat = arm["phi"] + np.array([0.03, -0.02, 0.04, -0.05])
    times = np.arange(0.0005, 0.7, 0.0011)
    out, stand_in, p = filtered_run(arm, tau, times, phi_hat=phi_hat, noise=(2e-4, 0.1),
                                    dropouts=[(0.30, 0.45)])
    stamps = sorted({o["stamp"] for o in out} | {-1.0 / GRID_RATE})
    reference = reference_anchor(arm, phi_hat, stand_in, stamps, tau)
    fresh_age = LATENCY + 1.5 / GRID_RATE
    worst = 0.0
    for o in out:
        p_a, R_a, b, theta_a = reference[o["stamp"]]
        theta = m.theta(o["t"])
        position = p_a + b * min(o["t"] - o["stamp"], fresh_age) + chain.position(theta, phi_hat) - chain.position(
            theta_a, phi_hat)
        R = R_a @ chain.rotation(theta_a).T @ chain.rotation(theta)
        worst = max(worst, np.abs(o["predicted"][:3] - position).max(),
                    np.abs(rotation_from_wxyz(o["predicted"][3:]) - R).max())
    assert worst < 1e-12
    stale = [o for o in out if o["fresh"] == 0.0]
    assert len(stale) > 80 and max(np.abs(o["anchor"][8:]).max() for o in out) > 1e-3  # b moved
    residual = np.array([o["predicted"][:3] - chain.position(m.theta(o["t"]), phi_hat) for o in stale])
    assert np.abs(residual - residual[0]).max() < 1e-13
    assert all(np.array_equal(o["anchor"], stale[-1]["anchor"]) for o in stale[1:])


def test_filter_time_zero_is_the_predictor_without_a_filter(arm):
    """``pose_filter_time`` 0 declares nothing (the predictor as it was); a
    filter starts from the sample, so at the first sample the two agree; the
    composite term is the raw sample's with a filter too; ``hold`` ignores the
    filter time; the scenario's field reaches the controller's predictor."""
    m = arm["motion"]
    stamp = np.floor(T / H) * H - 9 * H
    phi_hat = arm["phi"] + np.array([0.01, 0.0, -0.02, 0.03])
    sample = arm["true"].pose(m.theta(stamp)) + np.array([3e-4, -2e-4, 1e-4, 0, 0, 0, 0])
    plain, plain_context = predictor_at(arm, T, sample, stamp, phi_hat)
    assert plain_context.num_discrete_state_groups() == 1 and not plain.sensor.filtered
    filtered, context = predictor_at(arm, T, sample, stamp, phi_hat, filter_time=0.03)
    assert context.num_discrete_state_groups() == 2
    assert context.get_discrete_state(1).size() == ANCHOR_SIZE
    a, b = split(plain, plain_context), split(filtered, context)  # no anchor yet: the sample
    np.testing.assert_allclose(b[0], a[0], atol=1e-15)
    np.testing.assert_array_equal(b[2], a[2])
    # an anchor elsewhere moves the prediction, not the composite term (of the raw sample, at theta_m)
    context.SetDiscreteState(0, np.concatenate([context.get_discrete_state(0).get_value()[:1], [stamp],
                                                m.theta(stamp), context.get_discrete_state(0).get_value()[8:]]))
    context.SetDiscreteState(1, np.concatenate([[1.0], sample + np.array([2e-3, 0, 0, 0, 0, 0, 0]), [0.1, 0, 0]]))
    c = split(filtered, context)
    np.testing.assert_array_equal(c[2], a[2])
    assert abs(c[0][0] - a[0][0] - 2e-3 - 0.1 * (T - stamp)) < 1e-12
    hold, hold_context = predictor_at(arm, T, sample, stamp, phi_hat, mode="hold", filter_time=0.03)
    assert hold_context.num_discrete_state_groups() == 1
    np.testing.assert_array_equal(split(hold, hold_context)[0], sample)
    for written, expected in (("", 0.0), ("pose_filter_time: 0.0", 0.0), ("pose_filter_time: 0.04", 0.04)):
        resolved = resolve(load_scenario(data=SCENARIO.replace("estimate_sensor_offset: true", written)))
        predictor = closed_loop.build_closed_loop(resolved).subsystem("torque_controller").predictor
        assert predictor.sensor.filter_time == expected and predictor.sensor.filtered == (expected > 0)
        assert predictor.CreateDefaultContext().num_discrete_state_groups() == 1 + (expected > 0)


def test_a_gap_of_samples_is_filled_so_each_history_row_stays_on_its_time():
    """``history_step`` at ``t`` three periods after the newest row (two
    samples not run: a controller over LCM that skipped them) gives the
    rows of three single steps with the angles interpolated between: row
    ``i`` stays at ``t - i h``; one period after it, the single step (the
    in-diagram case) is the shift by one row, exactly."""
    n, rows, h = 3, 8, 1e-3
    rng = np.random.default_rng(4)
    history = rng.normal(size=rows * n)
    state = np.concatenate([[0.05, -1.0], rng.normal(size=n), history])  # newest at 0.05 s, latched stamp -1
    start = 2 + n
    theta = rng.normal(size=n)
    gap = history_step(0.05 + 3 * h, theta, -1.0, state, h)
    old = state[start:start + n]
    steps = state
    for i in (1, 2, 3):
        steps = history_step(0.05 + i * h, old + i / 3 * (theta - old), -1.0, steps, h)
    np.testing.assert_allclose(gap[start:], steps[start:], rtol=0, atol=1e-12)
    assert gap[0] == pytest.approx(0.05 + 3 * h)
    one = history_step(0.05 + h, theta, -1.0, state, h)
    np.testing.assert_array_equal(one[start:start + n], theta)
    np.testing.assert_array_equal(one[start + n:], state[start:state.size - n])
