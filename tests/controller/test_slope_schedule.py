"""The robust term's slope scheduled per sample
(``drake_anc.controller.slope_schedule``): the sampling rule held along the
Panda's path, the cap a discrete state."""

import numpy as np
import pytest

from drake_anc.closed_loop import build_closed_loop
from drake_anc.controller.rbf import network_from_config
from drake_anc.controller.slope_schedule import ScheduledRobustSlope, capped_stiffness
from drake_anc.resolution import resolve, sampling_rule
from drake_anc.resolution.sampling import robust_slope
from drake_anc.scenario import load_scenario


H = 5e-4  # 2 kHz
PANDA_SHOULDER_ALIGNED = [0.012, 0.043, 0.014, -1.565, 0.796, 1.989, 0.243]  # continuous run, t = 16 s


def test_the_rule_is_held_at_every_sample_on_the_panda():
    """On the Panda's path the shoulder reaches theta_2 = 0 (joints 1 and 3
    coaxial): lambda_max(M^-1 G) 2.8e3 -> 6.9e3 1/s (measured), h lambda_max 3.5
    at 2 kHz.  The scheduled slope leaves the start pose alone and caps there."""
    resolved = resolve(load_scenario("panda"))
    robot, c = resolved.robot, resolved.controller
    K1, bound = np.asarray(c.K1), np.asarray(c.robust_bound)
    assert K1.shape == bound.shape == (7,)
    report = sampling_rule(robot, c, H)
    schedule = ScheduledRobustSlope(robot, K1, bound, c.robust_epsilon, H, report.h_lambda)
    assert schedule.epsilon(robot.initial_positions) == c.robust_epsilon

    def h_lambda(theta, eps):
        M = robot.mass_matrix(theta)
        return H * np.max(np.linalg.eigvals(np.linalg.solve(M, np.diag(K1 + robust_slope(bound, eps)))).real)
    assert h_lambda(PANDA_SHOULDER_ALIGNED, c.robust_epsilon) == pytest.approx(3.46, abs=0.02)
    eps = schedule.epsilon(PANDA_SHOULDER_ALIGNED)
    assert eps > 2.5 * c.robust_epsilon
    assert h_lambda(PANDA_SHOULDER_ALIGNED, eps) == pytest.approx(report.h_lambda, rel=1e-6)


def test_the_cap_is_a_discrete_state_refreshed_every_10_ms():
    """The torque controller's eps1 starts at the start pose's cap and is
    refreshed from M(theta) by its own update at every 20th 2 kHz sample;
    between refreshes the update leaves it alone."""
    s = load_scenario("panda")
    s.controller.sample_rate_hz = 2000.0
    loop = build_closed_loop(resolve(s))
    terms = loop.subsystem("torque_controller").GetSubsystemByName("terms")
    schedule = terms.slope_schedule
    assert schedule.refresh_every == 20
    context = terms.CreateDefaultContext()
    start = context.get_discrete_state(0).GetAtIndex(0)
    assert start == schedule.initial_epsilon() == resolve(s).controller.robust_epsilon  # stable at the start pose
    x = np.concatenate([PANDA_SHOULDER_ALIGNED, np.zeros(7)])
    terms.GetInputPort("joint_state").FixValue(context, x)
    for k, expected in ((7, start), (40, schedule.epsilon(PANDA_SHOULDER_ALIGNED))):
        context.SetTime(k * H)
        value = terms.EvalUniquePeriodicDiscreteUpdate(context).get_vector(0).GetAtIndex(0)
        assert value == expected
    assert expected > 2.5 * start


def test_the_stiffness_cap_brings_only_the_modes_above_it_down():
    """``capped_stiffness``: at the aligned shoulder the modes of ``M^-1 K1``
    above the cap come down to it, the others keep their eigenvalue and their
    shape (``K_eff v = K1 v``), ``K_eff`` symmetric positive definite; with
    the cap above every mode ``K1`` comes back as it is."""
    robot = resolve(load_scenario("panda_lab_franka")).robot
    K = np.diag(resolve(load_scenario("panda_lab_franka")).controller.K1)
    M = robot.mass_matrix(PANDA_SHOULDER_ALIGNED)
    mu, V = np.linalg.eig(np.linalg.solve(M, K))
    mu, V = mu.real, V.real
    cap = 0.5 * mu.max()
    assert np.sum(mu > cap) >= 1 and np.sum(mu < cap) >= 5
    K_eff, dK, rho = capped_stiffness(M, K, cap)
    assert 0.0 < rho < 1.0 and np.linalg.eigvalsh(K_eff - rho * K).min() >= -1e-9 * np.abs(K).max()
    assert np.linalg.eigvalsh(K_eff - (rho + 1e-3) * K).min() < 0.0  # the largest such rho
    np.testing.assert_allclose(K_eff, K_eff.T, atol=0.0)
    assert np.linalg.eigvalsh(K_eff).min() > 0.0
    np.testing.assert_allclose(dK.reshape(7, 7), K_eff - K, atol=0.0)
    np.testing.assert_allclose(np.sort(np.linalg.eigvals(np.linalg.solve(M, K_eff)).real),
                               np.sort(np.minimum(mu, cap)), rtol=1e-9)
    for i in np.flatnonzero(mu < cap):
        np.testing.assert_allclose(K_eff @ V[:, i], K @ V[:, i], atol=1e-9 * np.abs(K).max())
    same, zeros, one = capped_stiffness(M, K, 1.01 * mu.max())
    assert same is K and not zeros.any() and one == 1.0


def test_the_capped_stiffness_is_the_blocks_state_and_in_its_torque():
    """With a stiffness target the torque controller holds ``[K1_eff - K1;
    rho]`` as a discrete state beside ``eps1``, refreshed with it, and its
    torque is the uncapped one less ``dK e2``, its feedback gain (law 26's
    step's normalisation) the uncapped one less ``(1 - rho) K1``."""
    s = load_scenario("panda")
    s.controller.sample_rate_hz = 2000.0
    resolved = resolve(s)
    robot, c = resolved.robot, resolved.controller
    report = resolved.sampling
    loop = build_closed_loop(resolved)
    plain = loop.subsystem("torque_controller").GetSubsystemByName("terms")
    M = robot.mass_matrix(PANDA_SHOULDER_ALIGNED)
    target = 0.5 * H * np.max(np.linalg.eigvals(np.linalg.solve(M, np.diag(c.K1))).real)  # K1's stiffest, halved
    schedule = ScheduledRobustSlope(robot, c.K1, c.robust_bound, c.robust_epsilon, H,
                                    max(report.smooth_limit, report.h_lambda), stiffness_target=target)
    x = np.concatenate([PANDA_SHOULDER_ALIGNED, 0.1 * np.ones(7)])
    epsilon, stiffness = schedule.caps(PANDA_SHOULDER_ALIGNED)
    dK, rho = stiffness[:49].reshape(7, 7), stiffness[49]
    assert np.abs(dK).max() > 0.0 and 0.0 < rho < 1.0
    terms = type(plain)(robot.chain, network_from_config(c.network, 7), Kp=c.Kp, Kv=c.Kv, K1=c.K1, robust_bound=c.robust_bound,
                        robust_epsilon=c.robust_epsilon, parameter_box=(robot.lower, robot.upper),
                        slope_schedule=schedule, null_space_gain=c.null_space_gain)
    context = terms.CreateDefaultContext()
    assert context.num_discrete_state_groups() == 2
    np.testing.assert_array_equal(context.get_discrete_state(1).get_value(), schedule.initial_stiffness())
    terms.GetInputPort("joint_state").FixValue(context, x)
    context.SetTime(40 * H)
    updated = terms.EvalUniquePeriodicDiscreteUpdate(context)
    assert updated.get_vector(0).GetAtIndex(0) == epsilon
    np.testing.assert_array_equal(updated.get_vector(1).get_value(), stiffness)
    pose = robot.chain.pose(PANDA_SHOULDER_ALIGNED)
    reference = np.zeros(19)
    reference[:3], reference[9:13] = pose[:3] + 0.01, pose[3:]  # pd 1 cm off, qd as measured
    for port, value in (("measured_pose", pose), ("reference", reference), ("phi_hat", robot.initial_estimate)):
        terms.GetInputPort(port).FixValue(context, value)
    context.SetDiscreteState(1, np.append(np.zeros(49), 1.0))
    uncapped = terms.GetOutputPort("terms").Eval(context).copy()
    context.SetDiscreteState(1, stiffness)
    capped = terms.GetOutputPort("terms").Eval(context)
    layout = terms.layout
    e2 = capped[layout["e2"]]
    assert np.abs(e2).max() > 0.0
    np.testing.assert_allclose(capped[layout["tau"]], uncapped[layout["tau"]] - dK @ e2, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(capped[layout["feedback_gain"]],
                               uncapped[layout["feedback_gain"]] - (1.0 - rho) * np.asarray(c.K1), rtol=1e-12)
