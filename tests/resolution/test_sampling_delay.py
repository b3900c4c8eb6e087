"""The sampling rule with a protocol's tick of delay
(``drake_anc.resolution.sampling.held_loop_limits(..., command_delay=1)``,
drake-franka-driver's: the answer to status k acts from tick k+1): its
limits against a direct eigenvalue computation of the sampled loop, alone
and behind the drive's low-pass; the rates it needs on the shipped arms
(``minimum_rate``, docs/sampling.md's table); the report's flag."""

import math

import numpy as np
import pytest

from drake_anc.resolution import resolve, sampling_rule
from drake_anc.resolution.sampling import DriveLag, drive_lag, held_loop_limits, minimum_rate
from drake_anc.scenario import load_scenario


def delayed_loop(c, a=None):
    """One sample of one eigen-mode, ``c = h lambda``, the command of
    sample k acting from sample k+1: without a drive the state ``[x; u]``,
    ``x+ = x - c u``, ``u+ = x``; behind the drive (``a``) ``[x; y; u]``,
    ``x+ = x - c y``, ``y+ = y + a (u - y)``, ``u+ = x`` (stacked over ``c``)."""
    c = np.asarray(c, dtype=float)
    if a is None:
        A = np.zeros(c.shape + (2, 2))
        A[..., 0, 0], A[..., 0, 1], A[..., 1, 0] = 1.0, -c, 1.0
        return A
    A = np.zeros(c.shape + (3, 3))
    A[..., 0, 0], A[..., 0, 1] = 1.0, -c
    A[..., 1, 1], A[..., 1, 2] = 1.0 - a, a
    A[..., 2, 0] = 1.0
    return A


def boundaries(A_of, grid):
    """The grid points where the spectral radius is below 1, and where the
    two slowest eigenvalues are real (the largest two moduli)."""
    z = np.linalg.eigvals(A_of(grid))
    radius = np.max(np.abs(z), axis=1)
    order = np.argsort(-np.abs(z), axis=1)
    slow = np.take_along_axis(z, order[:, :2], axis=1)
    return radius < 1.0, np.max(np.abs(slow.imag), axis=1) < 1e-6


def test_one_tick_of_delay_moves_the_scalar_bound_from_2_to_1():
    """``x+ = x - c x_prev``: stable exactly below c = 1 (the modulus
    sqrt(c) beyond 1/4), real up to 1/4; without the delay, 2 and 1."""
    smooth, stable = held_loop_limits(None, command_delay=1)
    assert (smooth, stable) == (0.25, 1.0) and held_loop_limits(None) == (1.0, 2.0)
    grid = np.concatenate([np.linspace(1e-4, 1.5, 3001), [0.25 * (1 - 1e-9), 0.25 * (1 + 1e-6), 1 - 1e-6, 1 + 1e-6]])
    inside, real = boundaries(delayed_loop, grid)
    np.testing.assert_array_equal(inside, grid < stable)
    np.testing.assert_array_equal(real, grid <= smooth)
    z = np.linalg.eigvals(delayed_loop(grid[grid > 0.25]))
    np.testing.assert_allclose(np.max(np.abs(z), axis=1), np.sqrt(grid[grid > 0.25]), rtol=1e-12)


@pytest.mark.parametrize("a", [0.02, 0.0827, 0.1586, 0.4, 0.75, 1.0])
def test_behind_the_drive_the_bound_is_the_cubics(a):
    """``z (z - 1)(z - 1 + a) + a c``: the stable bound
    ``(sqrt(4 + a^2) - (2 - a)) / (2 a)`` and the double root of the slow
    pair, against the eigenvalues of the 3x3 loop on a grid."""
    smooth, stable = held_loop_limits(DriveLag(a=a), command_delay=1)
    assert stable == pytest.approx((math.sqrt(4 + a * a) - (2 - a)) / (2 * a), rel=1e-15)
    assert 0.5 < stable <= (math.sqrt(5) - 1) / 2 + 1e-15 and 0 < smooth < a / 4
    grid = np.concatenate([np.linspace(1e-5, 1.0, 20001), [smooth * (1 - 1e-7), smooth * (1 + 1e-5),
                                                           stable * (1 - 1e-7), stable * (1 + 1e-7)]])
    inside, real = boundaries(lambda c: delayed_loop(c, a), grid)
    np.testing.assert_array_equal(inside, grid < stable)
    np.testing.assert_array_equal(real, grid <= smooth)


def test_the_drive_and_the_delay_at_libfrankas_30_hz():
    """The Franka at 1 kHz behind its 30 Hz filter: stable below 0.520 (not
    h4's 1), smooth below 0.0366 (not 0.0397); the two ticks alone (no
    filter), the golden ratio's 0.618 and 4/27.  A controller faster than
    its drive with the delay is not modelled, nor a delay that is not a
    whole number of samples."""
    lag = drive_lag(30.0, 1e-3, 1e-3)
    smooth, stable = held_loop_limits(lag, command_delay=1)
    assert stable == pytest.approx(0.5198, abs=1e-4) and smooth == pytest.approx(0.03657, abs=1e-5)
    assert held_loop_limits(lag) == (pytest.approx(0.03965, abs=1e-5), 1.0)
    assert held_loop_limits(DriveLag(a=1.0), command_delay=1) == (pytest.approx(4 / 27), pytest.approx(0.618034))
    with pytest.raises(ValueError, match="faster than its drive"):
        held_loop_limits(DriveLag(a=0.1, steps=2.0), command_delay=1)
    for bad in (-1, 1.5, "1"):  # any whole number of samples >= 0 is modelled (test_sampling_delay_ticks.py)
        with pytest.raises(ValueError, match="whole number of samples >= 0"):
            held_loop_limits(None, command_delay=bad)


def test_the_rates_the_shipped_arms_need():
    """docs/sampling.md's table: the rate at which ``h lambda_max`` meets
    each limit, the drive (if any) at the loop's rate.  Each rate puts the
    loop on its limit; no rate makes a loop behind a 30 Hz low-pass smooth
    (``lambda < pi f / 2`` would be needed)."""
    for lam in (2717.3, 118.74):
        assert minimum_rate(lam) == pytest.approx(lam / 2, rel=1e-9)
        assert minimum_rate(lam, smooth=True) == pytest.approx(lam, rel=1e-9)
        assert minimum_rate(lam, command_delay=1) == pytest.approx(lam, rel=1e-9)
        assert minimum_rate(lam, command_delay=1, smooth=True) == pytest.approx(4 * lam, rel=1e-9)
        assert minimum_rate(lam, 30.0, drive=True) == pytest.approx(lam, rel=1e-9)
        assert minimum_rate(lam, 30.0, drive=True, smooth=True) == math.inf
        assert minimum_rate(lam, 30.0, drive=True, command_delay=1, smooth=True) == math.inf
        f = minimum_rate(lam, 30.0, drive=True, command_delay=1)
        h = 1.0 / f
        assert h * lam == pytest.approx(held_loop_limits(drive_lag(30.0, h, h), 1)[1], rel=1e-9)
    assert minimum_rate(2781.7, 30.0, drive=True, command_delay=1) == pytest.approx(5518, abs=1)  # the Panda, plain
    assert minimum_rate(118.74, 30.0, drive=True, command_delay=1) == pytest.approx(212.8, abs=0.1)  # K1 alone
    assert minimum_rate(46.0, 30.0, drive=True, smooth=True) < math.inf  # below pi 30 / 2 = 47.1 1/s a rate does


def test_the_report_says_the_delay_and_caps_at_its_limits():
    """The Panda's scenario at 1 kHz behind its drives: with the delay its
    report's limits are the cubic's, its message says so, the rate-aware cap
    targets the lower smooth limit (K1 alone is above it either way: slope
    0), and the plain gains are unstable (2.78 >= 0.520)."""
    s = load_scenario(data="robot: {actuators: {}}\ncontroller: {sample_rate_hz: 1000, rate_aware_robust_term: true}\n",
                      defaults=load_scenario("panda"))
    r = resolve(s, warn=False)
    delayed = sampling_rule(r.robot, r.controller, 1e-3, r.actuators, command_delay=1)
    assert delayed.command_delay == 1 and r.sampling.command_delay == 0
    assert delayed.stable_limit == pytest.approx(0.5198, abs=1e-4) and delayed.smooth_limit < r.sampling.smooth_limit
    assert delayed.robust_slope == 0.0 and delayed.h_lambda == pytest.approx(0.1187, abs=1e-4) and delayed.stable
    assert "with the protocol's tick of delay and the drive's low-pass" in delayed.message()
    assert "0.0366 to 0.52 it oscillates, above 0.52 it is unstable" in delayed.message()
    plain = load_scenario(data="robot: {actuators: {}}\n", defaults=load_scenario("panda"))
    rp = resolve(plain, warn=False)
    report = sampling_rule(rp.robot, rp.controller, 1e-3, rp.actuators, command_delay=1)
    assert report.h_lambda == pytest.approx(2.78, abs=0.01) and not report.stable
    no_drive = sampling_rule(rp.robot, rp.controller, 1e-3, None, command_delay=1)
    assert no_drive.stable_limit == 1.0 and "with the protocol's tick of delay in the loop" in no_drive.message()
