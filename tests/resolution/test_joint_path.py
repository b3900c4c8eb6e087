"""The sampling rule's number along the path's configurations
(``resolution.joint_path``), against the closed loop's own joint log."""

import numpy as np
import pytest

from drake_anc.resolution import resolve
from drake_anc.resolution.gains import path_configurations
from drake_anc.resolution.joint_path import design_path, path_stiffness
from drake_anc.resolution.sampling import _h_lambda
from drake_anc.run import simulate
from drake_anc.scenario import load_scenario


@pytest.fixture(scope="module")
def lab():
    """panda_lab_franka for 6 s (its pick-up left out: the configurations are kinematic)."""
    s = load_scenario("panda_lab_franka")
    s.duration = 6.0
    s.robot.pickup = None
    return resolve(s, warn=False)


def test_the_stiffness_along_the_path_is_the_closed_loops(lab):
    """The design path's configurations every 10 ms stay within 0.03 rad of
    the in-diagram run's joints, and ``h lambda_max(M^-1 K1)`` along both
    within 0.01: 0.240 at the start, about 0.40 at 6 s (the shoulder turning
    towards theta_2 = 0); ``path_stiffness`` is the largest, late in the run."""
    c = lab.controller
    run = simulate(lab)
    t, x = run.logs["t"], run.logs["plant_state"]
    samples = path_configurations(lab.robot, lab.path, 6.0, Kp=c.Kp, Kv=c.Kv, null_space_gain=c.null_space_gain,
                                  max_condition_number=c.max_condition_number, step=0.01, samples=601)
    q = samples.positions
    log_q = np.array([[np.interp(s, t, x[:, j]) for j in range(7)] for s in samples.times])
    assert np.abs(log_q - q).max() < 0.03
    K1 = np.asarray(c.K1)
    zero = np.zeros(7)
    h = lab.station_period
    along = np.array([_h_lambda(M, K1, zero, h) for M in lab.robot.mass_matrices(q[::10])])
    logged = np.array([_h_lambda(M, K1, zero, h) for M in lab.robot.mass_matrices(log_q[::10])])
    assert np.abs(along - logged).max() < 0.01
    assert along[0] == pytest.approx(0.240, abs=1e-3) and along[-1] == pytest.approx(0.40, abs=0.02)
    assert np.array_equal(design_path(lab.robot, lab.path, 6.0, c).positions, q)
    stiff = path_stiffness(lab.robot, samples, K1, zero, np.inf, h)
    assert stiff.h_lambda == pytest.approx(along.max(), abs=5e-3) and stiff.time > 5.0
    np.testing.assert_allclose(stiff.q, q[int(round(stiff.time / 0.01))], atol=0.0)


def test_a_robust_slope_adds_to_the_stiffness_along_the_path(lab):
    """With a bound and ``eps1`` the number along the path is that of ``K1 +
    2 ku dM1^2 / eps1``: larger than ``K1``'s alone, and ``K1``'s again for
    an infinite ``eps1``."""
    c = lab.controller
    h = lab.station_period
    path = design_path(lab.robot, lab.path, 2.0, c)
    alone = path_stiffness(lab.robot, path, c.K1, np.zeros(7), np.inf, h)
    assert path_stiffness(lab.robot, path, c.K1, np.ones(7), np.inf, h).h_lambda == alone.h_lambda
    assert path_stiffness(lab.robot, path, c.K1, np.ones(7), 0.5, h).h_lambda > 1.05 * alone.h_lambda
