"""Each LeafSystem against its equation, at fixed inputs (Drake style)."""

import numpy as np
import pytest
from pydrake.math import RollPitchYaw, RotationMatrix
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import DiagramBuilder

from drake_anc import puma560
from drake_anc.estimator import KinematicParameterEstimator
from drake_anc.joint_forces import JointFrictionAndDisturbance, section_v_disturbance
from drake_anc.kinematic_loop import KinematicLoop
from drake_anc.quaternion import orientation_error, rotation_from_wxyz
from drake_anc.rbf import RbfNetwork, Z1_SIZE, latin_hypercube, network_from_config
from drake_anc.rbf_basis import RbfBasis
from drake_anc.scenario import NetworkConfig
from drake_anc.sensor import EndEffectorPoseSensor
from drake_anc.torque_controller import KU, AdaptiveNeuralTorqueController
from drake_anc.trajectory import ConstantOrientation, SectionVPath, TaskSpaceTrajectory
from drake_anc.weight_adaptation import RbfWeightAdaptation

RNG = np.random.default_rng(7)


def random_unit_quaternion(rng):
    q = rng.normal(size=4)
    return q / np.linalg.norm(q)


# ------------------------------------------------------------------ trajectory

def test_trajectory_outputs_match_section_v_and_their_derivatives():
    path = SectionVPath([0.02, -0.25, 0.40], [0.1, 0.1, 0.1], 0.1, 0.01)
    qd = [-0.5, 0.5, 0.5, 0.5]
    system = TaskSpaceTrajectory(path, ConstantOrientation(qd))
    context = system.CreateDefaultContext()
    for t in (0.0, 1.3, 7.0, 19.5):
        context.SetTime(t)
        pd = system.GetOutputPort("pd").Eval(context)
        expected = 0.1 * np.sin(0.1 * t) * (1 - np.exp(-0.01 * t ** 3)) + np.array([0.02, -0.25, 0.40])
        np.testing.assert_allclose(pd, expected, atol=1e-15)
        h = 1e-5
        p_plus, v_plus, _ = path(t + h)
        p_minus, v_minus, _ = path(max(t - h, 0.0) if t > 0 else t)
        span = 2 * h if t > 0 else h
        np.testing.assert_allclose(system.GetOutputPort("pd_dot").Eval(context),
                                   (p_plus - p_minus) / span, atol=1e-8)
        np.testing.assert_allclose(system.GetOutputPort("pd_ddot").Eval(context),
                                   (v_plus - v_minus) / span, atol=1e-7)
        np.testing.assert_array_equal(system.GetOutputPort("qd").Eval(context), qd)
        np.testing.assert_array_equal(system.GetOutputPort("wd").Eval(context), np.zeros(3))
        np.testing.assert_array_equal(system.GetOutputPort("wd_dot").Eval(context), np.zeros(3))
        stacked = np.concatenate([system.GetOutputPort(name).Eval(context) for name in
                                  ("pd", "pd_dot", "pd_ddot", "qd", "wd", "wd_dot")])
        np.testing.assert_array_equal(system.GetOutputPort("reference").Eval(context), stacked)


# ------------------------------------------------------------------ sensor

def test_sensor_reports_the_plant_end_effector_pose():
    builder = DiagramBuilder()
    plant = builder.AddSystem(MultibodyPlant(0.0))
    puma560.add_puma560(plant)
    plant.Finalize()
    sensor = builder.AddSystem(EndEffectorPoseSensor(plant, plant.GetBodyByName("link6")))
    builder.Connect(plant.get_body_poses_output_port(), sensor.GetInputPort("body_poses"))
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    kin = puma560.kinematics()
    for _ in range(5):
        theta = RNG.uniform(-2, 2, 6)
        plant.SetPositions(plant.GetMyMutableContextFromRoot(context), theta)
        sc = sensor.GetMyContextFromRoot(context)
        np.testing.assert_allclose(sensor.GetOutputPort("p").Eval(sc), kin.position(theta, puma560.PHI),
                                   atol=1e-12)
        q = sensor.GetOutputPort("q").Eval(sc)
        assert q[0] >= 0
        np.testing.assert_allclose(rotation_from_wxyz(q), kin.frames(theta).R, atol=1e-12)
        np.testing.assert_array_equal(sensor.GetOutputPort("pose").Eval(sc),
                                      np.concatenate([sensor.GetOutputPort("p").Eval(sc), q]))


# ------------------------------------------------------------------ kinematic loop

def make_loop(**kw):
    args = dict(Kp=[2, 3, 4], Kv=[5, 6, 7], null_space=np.zeros(6))
    args.update(kw)
    return KinematicLoop(puma560.kinematics(), **args)


def fix_loop_inputs(loop, context, theta, thd, p, q, phi_hat, pd, pd_dot, qd, wd):
    loop.GetInputPort("plant_state").FixValue(context, np.concatenate([theta, thd]))
    loop.GetInputPort("pose").FixValue(context, np.concatenate([p, q]))
    loop.GetInputPort("phi_hat").FixValue(context, phi_hat)
    loop.GetInputPort("reference").FixValue(context, np.concatenate(
        [pd, pd_dot, [0.1, 0.2, 0.3], qd, wd, [0.4, 0.5, 0.6]]))


def test_kinematic_loop_implements_eq_15_with_the_estimated_jacobian():
    loop = make_loop()
    context = loop.CreateDefaultContext()
    kin = puma560.kinematics()
    theta = np.array([0.3, 0.9, -0.4, 0.8, 0.7, -0.2])
    thd = RNG.normal(size=6)
    phi_hat = np.array([0.3, 0.05, 0.2, 0.35])
    p = np.array([0.1, -0.2, 0.3])
    q = random_unit_quaternion(RNG)
    pd, pd_dot = np.array([0.12, -0.18, 0.33]), np.array([0.01, -0.02, 0.03])
    qd = random_unit_quaternion(RNG)
    wd = np.array([0.2, -0.1, 0.3])
    fix_loop_inputs(loop, context, theta, thd, p, q, phi_hat, pd, pd_dot, qd, wd)

    e1 = loop.GetOutputPort("e1").Eval(context)
    ep = pd - p  # E1
    np.testing.assert_allclose(e1[:3], ep, atol=1e-15)
    Rd, R = rotation_from_wxyz(qd), rotation_from_wxyz(q)
    eq = loop.GetOutputPort("eq").Eval(context)
    assert eq[0] >= 0
    np.testing.assert_allclose(rotation_from_wxyz(eq), Rd.T @ R, atol=1e-12)  # E9
    np.testing.assert_allclose(e1[3:], eq[1:], atol=1e-15)

    thd_d = loop.GetOutputPort("thd_d").Eval(context)
    J_hat = kin.jacobian(theta, phi_hat)
    Kp, Kv = np.array([2, 3, 4.0]), np.array([5, 6, 7.0])
    # Lambda J_hat thd_d = -[pd_dot + Kp ep; -Rd^T wd + Kv ev]
    np.testing.assert_allclose(J_hat[:3] @ thd_d, pd_dot + Kp * ep, atol=1e-12)
    np.testing.assert_allclose(Rd.T @ (J_hat[3:] @ thd_d), Rd.T @ wd - Kv * eq[1:], atol=1e-12)
    np.testing.assert_allclose(loop.GetOutputPort("e2").Eval(context), thd - thd_d, atol=1e-15)

    Z1 = loop.GetOutputPort("Z1").Eval(context)
    q_in = q if q @ qd >= 0 else -q
    np.testing.assert_allclose(Z1, np.concatenate(
        [e1, thd - thd_d, pd, pd_dot, [0.1, 0.2, 0.3], q_in, wd, [0.4, 0.5, 0.6]]), atol=1e-15)
    assert Z1.size == Z1_SIZE == 31

    # Law (25)'s input: Y_J(theta, thd_d)^T Lambda^T e1 = -Y_p^T ep, and
    # Y_p phi = Jp(phi) v for any phi (Property 3).
    term = loop.GetOutputPort("regression_term").Eval(context)
    Yp = kin.position_regressor(theta, thd_d)
    np.testing.assert_allclose(term, -Yp.T @ ep, atol=1e-15)
    np.testing.assert_allclose(Yp @ phi_hat, J_hat[:3] @ thd_d, atol=1e-12)
    Lam = np.block([[-np.eye(3), np.zeros((3, 3))], [np.zeros((3, 3)), Rd.T]])
    YJ = np.vstack([Yp, np.zeros((3, 4))])
    np.testing.assert_allclose(term, YJ.T @ Lam.T @ e1, atol=1e-15)

    cond = loop.GetOutputPort("jacobian_condition").Eval(context)[0]
    np.testing.assert_allclose(cond, np.linalg.cond(Lam @ J_hat), rtol=1e-10)


def test_kinematic_loop_eq_9_as_printed_flips_the_error():
    loop = make_loop(position_error="p_minus_pd")
    context = loop.CreateDefaultContext()
    p, pd = np.array([0.1, -0.2, 0.3]), np.array([0.12, -0.18, 0.33])
    fix_loop_inputs(loop, context, np.full(6, 0.7), np.zeros(6), p, np.array([1.0, 0, 0, 0]),
                    puma560.PHI, pd, np.zeros(3), np.array([1.0, 0, 0, 0]), np.zeros(3))
    np.testing.assert_allclose(loop.GetOutputPort("e1").Eval(context)[:3], p - pd)


def test_kinematic_loop_damps_a_singular_estimated_jacobian():
    """E14: phi_hat = 0 (inside the paper's bounds) makes J_hat singular;
    the loop must still return a finite command and report the condition."""
    loop = make_loop(max_condition_number=100.0)
    context = loop.CreateDefaultContext()
    fix_loop_inputs(loop, context, np.full(6, 0.7), np.zeros(6), np.array([0.1, 0.1, 0.1]),
                    np.array([1.0, 0, 0, 0]), np.zeros(4), np.array([0.2, 0.1, 0.1]), np.zeros(3),
                    np.array([1.0, 0, 0, 0]), np.zeros(3))
    assert loop.GetOutputPort("jacobian_condition").Eval(context)[0] > 1e12
    thd_d = loop.GetOutputPort("thd_d").Eval(context)
    assert np.all(np.isfinite(thd_d))
    assert np.linalg.norm(thd_d) < 100.0


def test_damped_inverse_is_continuous_and_off_below_the_limit():
    """Shrinking phi_hat towards 0 raises cond(Lambda J_hat) through the limit:
    below it thd_d solves (15) exactly, across it thd_d does not jump."""
    limit = 50.0
    loop = make_loop(max_condition_number=limit)
    theta = np.array([0.3, 0.9, -0.4, 0.8, 0.7, -0.2])
    x = np.concatenate([theta, np.zeros(6)])
    p, q = np.array([0.1, -0.2, 0.3]), np.array([1.0, 0, 0, 0])
    pd, pd_dot, z = np.array([0.12, -0.18, 0.33]), np.array([0.01, -0.02, 0.03]), np.zeros(3)

    def out(alpha):
        return loop.compute(x, p, q, alpha * puma560.PHI, pd, pd_dot, z, q, z, z)

    def cond(alpha):
        return out(alpha)[53]

    lo, hi = 1e-3, 1.0
    assert cond(lo) > limit > cond(hi)
    for _ in range(60):  # bisect for the alpha where cond crosses the limit
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if cond(mid) > limit else (lo, mid)
    a_star = hi
    inside = out(a_star * 1.01)
    J = puma560.kinematics().jacobian(theta, a_star * 1.01 * puma560.PHI)
    np.testing.assert_allclose(J[:3] @ inside[10:16], pd_dot + np.array([2, 3, 4.0]) * (pd - p), atol=1e-10)
    assert cond(a_star * 0.99) > limit  # damped there
    for d in (1e-4, 1e-6):
        jump = np.linalg.norm(out(a_star * (1 + d))[10:16] - out(a_star * (1 - d))[10:16])
        assert jump < 100 * d * np.linalg.norm(inside[10:16]), (d, jump)


# ------------------------------------------------------------------ estimator

def make_estimator(adapt=True):
    return KinematicParameterEstimator([0.1, 0.1, 0.1, 0.1], [0.0] * 4, [0.5] * 4, [2.0, 3.0, 4.0, 5.0],
                                       adapt=adapt)


def test_estimator_law_25_inside_the_box():
    est = make_estimator()
    context = est.CreateDefaultContext()
    np.testing.assert_array_equal(est.GetOutputPort("phi_hat").Eval(context), [0.1] * 4)
    term = np.array([0.3, -0.2, 0.1, -0.4])
    est.GetInputPort("regression_term").FixValue(context, term)
    np.testing.assert_allclose(est.EvalTimeDerivatives(context).CopyToVector(),
                               np.array([2.0, 3.0, 4.0, 5.0]) * term)


def test_estimator_projection_at_the_bounds():
    est = make_estimator()
    context = est.CreateDefaultContext()
    # Components on the lower bound, upper bound, past the lower bound, inside.
    context.SetContinuousState([0.0, 0.5, -1e-6, 0.2])
    outward = np.array([-1.0, 1.0, -1.0, -1.0])
    est.GetInputPort("regression_term").FixValue(context, outward)
    np.testing.assert_allclose(est.EvalTimeDerivatives(context).CopyToVector(), [0, 0, 0, -5.0])
    inward = -outward
    est.GetInputPort("regression_term").FixValue(context, inward)
    np.testing.assert_allclose(est.EvalTimeDerivatives(context).CopyToVector(), [2.0, -3.0, 4.0, 5.0])


def test_estimator_frozen_when_not_adapting():
    est = make_estimator(adapt=False)
    context = est.CreateDefaultContext()
    est.GetInputPort("regression_term").FixValue(context, np.ones(4))
    np.testing.assert_array_equal(est.EvalTimeDerivatives(context).CopyToVector(), np.zeros(4))


def test_estimator_refuses_an_initial_estimate_outside_its_bounds():
    with pytest.raises(ValueError, match="27"):
        KinematicParameterEstimator([0.6, 0.1, 0.1, 0.1], [0.0] * 4, [0.5] * 4, [2.0] * 4)


# ------------------------------------------------------------------ RBF network

def test_rbf_basis_is_eq_6():
    net = RbfNetwork(RNG.uniform(-1, 1, (8, 5)), RNG.uniform(0.5, 2, 8), RNG.uniform(0.5, 2, 5))
    system = RbfBasis(net)
    context = system.CreateDefaultContext()
    Z = RNG.normal(size=5)
    system.GetInputPort("Z1").FixValue(context, Z)
    z = Z / net.input_scale
    expected = np.exp(-np.sum((z - net.centers) ** 2, axis=1) / net.widths ** 2)
    np.testing.assert_allclose(system.GetOutputPort("S").Eval(context), expected, rtol=1e-12)


def test_latin_hypercube_centres_cover_every_stratum():
    c = latin_hypercube(16, 31, 1.0, seed=3)
    assert c.shape == (16, 31)
    strata = np.floor((c + 1.0) / 2.0 * 16).astype(int)
    for j in range(31):
        assert sorted(strata[:, j]) == list(range(16))
    np.testing.assert_array_equal(c, latin_hypercube(16, 31, 1.0, seed=3))


def test_default_network_answers_on_the_task():
    """With the default scales a typical Section V input activates the nodes
    (a network whose S is ~0 everywhere could not learn)."""
    net = network_from_config(NetworkConfig())
    Z = np.concatenate([np.full(6, 0.01), np.zeros(6), [0.02, -0.25, 0.4], np.zeros(6),
                        [-0.5, 0.5, 0.5, 0.5], np.zeros(6)])
    S = net.basis(Z)
    assert S.shape == (64,)
    assert 1e-3 < S.max() <= 1.0


# ------------------------------------------------------------------ weight law

def make_weights(gain=4.0, bound=10.0, initial=0.0, l=5):
    return RbfWeightAdaptation(l, 6, gain, bound, initial)


def test_weight_law_26_inside_the_bound():
    system = make_weights()
    context = system.CreateDefaultContext()
    S, e2 = RNG.uniform(0, 1, 5), RNG.normal(size=6)
    system.GetInputPort("S").FixValue(context, S)
    system.GetInputPort("e2").FixValue(context, e2)
    rate = system.EvalTimeDerivatives(context).CopyToVector().reshape(5, 6)
    np.testing.assert_allclose(rate, -4.0 * np.outer(S, e2))
    assert system.GetOutputPort("Lw").Eval(context)[0] == 0.0


def test_weight_law_26_on_the_bound_keeps_Lw_constant():
    """E2/E3: on Lw = Wm with e2^T W^T S <= 0 the corrected law gives dLw/dt = 0;
    with e2^T W^T S > 0 the plain law already decreases Lw."""
    gain, bound = 4.0, 10.0
    system = make_weights(gain, bound)
    context = system.CreateDefaultContext()
    W = RNG.normal(size=(5, 6))
    W *= np.sqrt(bound * gain / np.sum(W * W))  # Lw = Wm exactly
    context.SetContinuousState(W.ravel())
    np.testing.assert_allclose(system.GetOutputPort("Lw").Eval(context)[0], bound, rtol=1e-12)
    S = RNG.uniform(0.1, 1, 5)
    for sign in (+1.0, -1.0):
        e2 = RNG.normal(size=6)
        if np.sign(e2 @ W.T @ S) != sign:
            e2 = -e2
        system.GetInputPort("S").FixValue(context, S)
        system.GetInputPort("e2").FixValue(context, e2)
        rate = system.EvalTimeDerivatives(context).CopyToVector().reshape(5, 6)
        dLw = 2.0 * np.sum(W * rate) / gain  # d/dt Tr(W^T Gamma^-1 W)
        if sign < 0:
            np.testing.assert_allclose(rate, -gain * np.outer(S, e2) + (e2 @ W.T @ S) / bound * W)
            assert abs(dLw) < 1e-12
        else:
            np.testing.assert_allclose(rate, -gain * np.outer(S, e2))
            assert dLw < 0


def test_weight_adaptation_refuses_initial_weights_violating_28():
    with pytest.raises(ValueError, match="28"):
        make_weights(gain=1.0, bound=1.0, initial=1.0)


# ------------------------------------------------------------------ torque

def test_torque_is_eq_18_with_robust_term_23():
    l = 5
    K1 = np.arange(1.0, 7.0)
    system = AdaptiveNeuralTorqueController(l, K1, robust_bound=20.0, robust_epsilon=0.5)
    context = system.CreateDefaultContext()
    S, W, e2 = RNG.uniform(0, 1, l), RNG.normal(size=(l, 6)), RNG.normal(scale=0.1, size=6)
    system.GetInputPort("S").FixValue(context, S)
    system.GetInputPort("W_hat").FixValue(context, W.ravel())
    system.GetInputPort("e2").FixValue(context, e2)
    gamma1 = 20.0 * np.tanh(2 * 0.2785 * 20.0 * e2 / 0.5)
    np.testing.assert_allclose(system.GetOutputPort("tau").Eval(context), W.T @ S - K1 * e2 - gamma1)
    np.testing.assert_allclose(system.GetOutputPort("network_torque").Eval(context), W.T @ S)
    assert KU == 0.2785


def test_robust_term_properties_24():
    """(24a) e2^T gamma1 >= 0 and (24b) dM1 |e2| - e2 gamma1 <= eps1 per joint."""
    from drake_anc.torque_controller import robust_term
    e = np.linspace(-2, 2, 20001)
    g = robust_term(e, 20.0, 0.5)
    assert np.all(e * g >= 0)
    # |x| - x tanh(x / a) <= ku a with x = dM1 e, a = eps1 / (2 ku): eps1 / 2 per joint.
    gap = 20.0 * np.abs(e) - e * g
    assert np.max(gap) <= 0.5 / 2.0 + 1e-12
    assert np.max(gap) > 0.5 / 2.0 * 0.99  # and the bound is tight


# ------------------------------------------------------------------ joint forces

def test_joint_forces_are_minus_friction_minus_disturbance():
    pos, neg = puma560.coulomb_link_side()
    system = JointFrictionAndDisturbance(pos, neg, smoothing_velocity=0.01)
    context = system.CreateDefaultContext()
    thd = np.array([1.0, -1.0, 0.5, -0.5, 2.0, 0.0])
    system.GetInputPort("plant_state").FixValue(context, np.concatenate([np.zeros(6), thd]))
    context.SetTime(1.7)
    f = system.GetOutputPort("generalized_force").Eval(context)
    coulomb = np.where(thd > 0, pos, np.where(thd < 0, neg, 0.0))  # tanh(100 rad/s / v) = 1
    np.testing.assert_allclose(f, -(coulomb + section_v_disturbance(1.7)), atol=1e-12)
    # Inside the smoothing band the sign is tanh(thd / v).
    thd = np.array([0.01, -0.01, 0.005, 0.0, -0.02, 0.001])
    system.GetInputPort("plant_state").FixValue(context, np.concatenate([np.zeros(6), thd]))
    s = np.tanh(thd / 0.01)
    expected = np.where(s > 0, pos * s, -neg * s)
    np.testing.assert_allclose(system.GetOutputPort("generalized_force").Eval(context),
                               -(expected + section_v_disturbance(1.7)), atol=1e-12)
    assert expected[0] == pytest.approx(pos[0] * np.tanh(1.0))
    assert expected[1] == pytest.approx(neg[1] * np.tanh(1.0))
    d = section_v_disturbance(1.7)
    np.testing.assert_allclose(d[:3], [5 * np.cos(np.pi * 1.7 / 2), 4 * np.sin(np.pi * 1.7 / 2) + np.exp(-1.7),
                                       2 * np.cos(1.7) + 3 * np.sin(np.pi * 1.7 / 3)])
    np.testing.assert_array_equal(d[3:], 0.0)  # E12
