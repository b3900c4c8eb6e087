"""The fixed-rate controller (zero-order hold), its sampling rule, and torque limits."""

import logging

import numpy as np
import pytest

from drake_anc.diagram import build_closed_loop
from drake_anc.kinematic_loop import _E2, _Z1
from drake_anc.rbf import network_from_config
from drake_anc.run import simulate
from drake_anc.sampled_controller import SampledAdaptiveNnController, sampling_report
from drake_anc.scenario import load_scenario
from drake_anc.torque_controller import robust_term
from drake_anc.weight_adaptation import weight_rate


def test_one_sample_is_the_continuous_law_held_for_one_period():
    s = load_scenario(data="network: {initial_weight: 0.01}\n")
    net = network_from_config(s.network)
    h = 5e-4
    system = SampledAdaptiveNnController(s, net, h)
    context = system.CreateDefaultContext()
    rng = np.random.default_rng(0)
    x = np.concatenate([np.full(6, np.pi / 4) + rng.normal(scale=0.01, size=6), rng.normal(scale=0.1, size=6)])
    p, q = np.array([0.017, -0.196, 0.326]), np.array([0.1, 0.7, 0.1, 0.7]) / np.linalg.norm([0.1, 0.7, 0.1, 0.7])
    ref = dict(pd=np.array([0.02, -0.25, 0.40]), pd_dot=np.zeros(3), pd_ddot=np.zeros(3),
               qd=np.array([-0.5, 0.5, 0.5, 0.5]), wd=np.zeros(3), wd_dot=np.zeros(3))
    system.GetInputPort("plant_state").FixValue(context, x)
    system.GetInputPort("pose").FixValue(context, np.concatenate([p, q]))
    system.GetInputPort("reference").FixValue(context, np.concatenate(list(ref.values())))
    updated = system.EvalUniquePeriodicDiscreteUpdate(context)
    tau, phi_next, W_next = (updated.get_vector(i).get_value() for i in range(3))
    # The same quantities from the continuous-time pieces:
    out = system._loop.compute(x, p, q, np.full(4, 0.1), *ref.values())
    S = net.basis(out[_Z1])
    W = np.full((64, 6), 0.01)
    e2 = out[_E2]
    np.testing.assert_allclose(tau, S @ W - 20.0 * e2 - robust_term(e2, 20.0, 0.5), atol=1e-12)
    np.testing.assert_allclose(phi_next, np.full(4, 0.1) + h * 2.0 * out[system._loop.regression_slice], atol=1e-15)
    np.testing.assert_allclose(W_next.reshape(64, 6), W + h * weight_rate(W, S, e2, 500.0, 500.0), atol=1e-15)


def test_sampling_rule_numbers():
    s = load_scenario()
    fast, slow = sampling_report(s, 1 / 2000), sampling_report(s, 1 / 1000)
    assert fast.robust_slope == pytest.approx(2 * 0.2785 * 20 ** 2 / 0.5)
    # lambda_max(M^-1 (K1 + slope)) with M of the simulated plant at the start pose:
    from pydrake.multibody.plant import MultibodyPlant

    from drake_anc import puma560
    plant = MultibodyPlant(0.0)
    puma560.add_puma560(plant)
    plant.Finalize()
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, np.full(6, np.pi / 4))
    M = plant.CalcMassMatrix(context)
    lam = np.max(np.linalg.eigvals(np.linalg.solve(M, np.diag(20.0 + np.full(6, fast.robust_slope)))).real)
    assert fast.max_eigenvalue == pytest.approx(lam, rel=1e-6)
    assert fast.h_lambda == pytest.approx(lam / 2000) and slow.h_lambda == pytest.approx(lam / 1000)
    assert 1.0 < fast.h_lambda < 2.0 and fast.stable  # 2 kHz: stable (oscillatory)
    assert slow.h_lambda > 2.0 and not slow.stable  # 1 kHz: unstable
    aware = sampling_report(s, 1 / 1000, rate_aware=True)
    assert aware.h_lambda == pytest.approx(1.0, rel=1e-6)
    assert aware.effective_epsilon > s.controller.robust_epsilon


def test_unstable_rate_is_refused_with_the_numbers():
    with pytest.raises(ValueError, match=r"1000 Hz.*= 2\.7"):
        build_closed_loop(load_scenario(data="controller: {sample_rate_hz: 1000}\n"))


def wrist_torque_ripple(result):
    """Std of the wrist torques over the last second: chatter shows here."""
    t, tau = result.logs["t"], result.logs["tau"]
    return tau[t > t[-1] - 1.0, 3:].std(axis=0).max()


@pytest.fixture(scope="module")
def sampled_runs():
    def run(extra):
        return simulate(load_scenario(data="duration: 2.5\ncontroller: {" + extra + "}\n"))
    return {
        "1 kHz, unstable": run("sample_rate_hz: 1000, allow_unstable_sampling: true"),
        "1 kHz, rate-aware": run("sample_rate_hz: 1000, rate_aware_robust_term: true"),
        "2 kHz": run("sample_rate_hz: 2000"),
    }


def test_1khz_chatters_and_the_rate_aware_term_removes_it(sampled_runs):
    chatter = wrist_torque_ripple(sampled_runs["1 kHz, unstable"])
    smooth = wrist_torque_ripple(sampled_runs["1 kHz, rate-aware"])
    at_2khz = wrist_torque_ripple(sampled_runs["2 kHz"])
    assert chatter > 5.0  # N m of ripple on the wrist
    assert smooth < 0.2 and at_2khz < 0.2
    for name, result in sampled_runs.items():
        assert not result.diverged, name


def test_an_oscillatory_rate_builds_with_a_warning(caplog):
    with caplog.at_level(logging.WARNING, logger="drake_anc"):
        build_closed_loop(load_scenario(data="controller: {sample_rate_hz: 2000}\n"))
    assert any("2000 Hz" in r.getMessage() and "oscillates" in r.getMessage() for r in caplog.records)


def test_one_sample_keeps_the_adaptive_states_in_their_sets():
    """phi_hat on its upper bound with an outward rate, and W_hat beyond the
    ball Lw <= Wm: the sampled step clips one and scales the other back."""
    s = load_scenario()
    net = network_from_config(s.network)
    system = SampledAdaptiveNnController(s, net, 5e-4)
    context = system.CreateDefaultContext()
    upper = np.asarray(s.kinematics.upper)
    W = np.full(64 * 6, 1.0) * np.sqrt(2.0 * 500.0 * 500.0 / (64 * 6))  # Lw = 2 Wm
    system.set_adaptive_state(context, upper, W)
    x = np.concatenate([np.full(6, np.pi / 4), np.zeros(6)])
    pose = np.array([0.017, -0.196, 0.326, 0.1, 0.7, 0.1, 0.7])
    pose[3:] /= np.linalg.norm(pose[3:])
    system.GetInputPort("plant_state").FixValue(context, x)
    system.GetInputPort("pose").FixValue(context, pose)
    system.GetInputPort("reference").FixValue(context, np.concatenate(
        [[0.02, -0.25, 0.40], np.zeros(6), [-0.5, 0.5, 0.5, 0.5], np.zeros(6)]))
    updated = system.EvalUniquePeriodicDiscreteUpdate(context)
    phi_next, W_next = updated.get_vector(1).get_value(), updated.get_vector(2).get_value()
    assert np.all(phi_next <= upper) and np.all(phi_next >= np.asarray(s.kinematics.lower))
    assert W_next @ W_next / 500.0 == pytest.approx(500.0, rel=1e-12)  # on the ball, not beyond


def test_sampled_runs_track_like_the_continuous_one(sampled_runs):
    for name in ("1 kHz, rate-aware", "2 kHz"):
        logs = sampled_runs[name].logs
        ep = np.linalg.norm(logs["pd"] - logs["p"], axis=1)
        assert ep[logs["t"] > 2.0].max() < 0.01, name


def test_torque_limits_saturate_the_applied_torque():
    result = simulate(load_scenario(data="duration: 0.3\nplant: {torque_limits: true}\n"))
    limit = np.array([97.6, 186.4, 89.4, 24.2, 20.1, 21.3])
    applied = np.abs(result.logs["tau_applied"]).max(axis=0)
    commanded = np.abs(result.logs["tau"]).max(axis=0)
    assert np.all(applied <= limit + 1e-9)
    assert np.any(commanded > limit)  # the paper's start asks for more than the motors give
    np.testing.assert_allclose(applied[commanded > limit], limit[commanded > limit])
