"""The kinematic pass over the scenario's path (``resolution.joint_path``)
and the sampling rule's number along it, against the closed loop's own
joint log."""

import numpy as np
import pytest

from drake_anc.resolution import resolve
from drake_anc.resolution.joint_path import joint_path, path_stiffness
from drake_anc.resolution.sampling import _h_lambda
from drake_anc.run import simulate
from drake_anc.scenario import load_scenario


@pytest.fixture(scope="module")
def lab():
    """panda_lab_franka for 6 s (its pick-up left out: the pass is kinematic)."""
    s = load_scenario("panda_lab_franka")
    s.duration = 6.0
    s.robot.pickup = None
    return resolve(s, warn=False)


def test_the_pass_follows_the_path_on_the_true_kinematics(lab):
    """Every 10 ms the pass's tool position is on the path within 0.1 mm and
    its orientation within 0.01 rad (it starts on it and closes its own error
    at 10 1/s); the null-space term moves the joints the path does not fix."""
    times, q = joint_path(lab.robot, lab.path, 6.0, lab.controller.null_space_gain)
    assert times.size == 601 and q.shape == (601, 7)
    chain = lab.robot.true_chain()
    worst_p = worst_o = 0.0
    for t, theta in zip(times, q):
        pose = chain.pose(theta)
        pd, _, _ = lab.path.position(t)
        qd, _, _ = lab.path.orientation(t)
        worst_p = max(worst_p, np.linalg.norm(pose[:3] - pd))
        worst_o = max(worst_o, 2.0 * np.arccos(min(1.0, abs(float(np.dot(pose[3:], qd) / np.linalg.norm(qd))))))
    assert worst_p < 1e-4 and worst_o < 1e-2
    free = joint_path(lab.robot, lab.path, 6.0, 0.0)[1]
    assert np.abs(free[-1] - q[-1]).max() > 1e-3  # the secondary objective moved the null space


def test_the_pass_tracks_the_closed_loops_joints_and_its_stiffness(lab):
    """The in-diagram run's joints every 10 ms stay within 0.03 rad of the
    pass's, and ``h lambda_max(M^-1 K1)`` along both within 0.01: 0.240 at
    the start, about 0.40 at 6 s (the shoulder turning towards theta_2 = 0)."""
    run = simulate(lab)
    t, x = run.logs["t"], run.logs["plant_state"]
    times, q = joint_path(lab.robot, lab.path, 6.0, lab.controller.null_space_gain)
    log_q = np.array([[np.interp(s, t, x[:, j]) for j in range(7)] for s in times])
    assert np.abs(log_q - q).max() < 0.03
    K1 = np.asarray(lab.controller.K1)
    zero = np.zeros(7)
    h = lab.station_period
    along = np.array([_h_lambda(M, K1, zero, h) for M in lab.robot.mass_matrices(q[::10])])
    logged = np.array([_h_lambda(M, K1, zero, h) for M in lab.robot.mass_matrices(log_q[::10])])
    assert np.abs(along - logged).max() < 0.01
    assert along[0] == pytest.approx(0.240, abs=1e-3) and along[-1] == pytest.approx(0.40, abs=0.02)
    stiff = path_stiffness(lab.robot, lab.path, 6.0, K1, zero, np.inf, h, lab.controller.null_space_gain)
    assert stiff.h_lambda == pytest.approx(along.max(), abs=5e-3) and stiff.time > 5.0
    np.testing.assert_allclose(stiff.q, q[int(round(stiff.time / 0.01))], atol=0.0)
