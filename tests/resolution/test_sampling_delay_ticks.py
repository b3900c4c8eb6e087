"""The sampling rule with a delay of several ticks
(``drake_anc.resolution.sampling.held_loop_limits(..., command_delay=d)`` and
``weight_loop_limit(..., command_delay=d)`` for any ``d``; docs/sampling.md,
"A delay of several ticks"): the numeric limits against the analytic ones at
``d = 0, 1`` and the closed forms of the drive-free loop, then against the
loops themselves, stepped as difference equations (not from the matrices the
limits come from): just below the limit the loop decays, just above it grows;
the report, the warning and ``minimum_rate`` at a delay of several ticks."""

import math
from dataclasses import replace

import numpy as np
import pytest

from drake_anc.resolution import resolve, sampling_rule
from drake_anc.resolution.sampling import (STEP_MARGIN, DriveLag, drive_lag, held_loop_limits, minimum_rate,
                                           numeric_held_loop_limits, weight_loop_limit, weight_loop_warning,
                                           DELAY_STEP_MARGIN, DELAY_STEP_MARGIN_LEAST, SamplingReport,
                                           delay_step_scale)
from drake_anc.scenario import load_scenario

#: libfranka's 30 Hz low-pass at 1 kHz (a = 0.159 per tick).
FRANKA = drive_lag(30.0, 1e-3, 1e-3)


@pytest.mark.parametrize("a", [None, 1.0, 0.6, 0.4, FRANKA.a, 0.05, 0.02])
@pytest.mark.parametrize("delay", [0, 1])
def test_the_numeric_limits_are_the_analytic_ones_at_no_delay_and_one_tick(a, delay):
    """The same definitions (the spectral radius reaching 1; the dominant
    root ceasing to be real and positive) found numerically give the
    analytic ``a / 4``, 1, the cubic's bound and its double root to 1e-6."""
    lag = None if a is None else DriveLag(a=a)
    np.testing.assert_allclose(numeric_held_loop_limits(lag, delay), held_loop_limits(lag, delay), rtol=0, atol=1e-6)


def test_a_controller_faster_than_the_drive_and_bad_delays():
    """Without a delay the numeric limits shrink by ``steps`` as the
    analytic ones do; with one (any ``d >= 1``) a faster controller is not
    modelled, in both limits; a delay is a whole number of samples >= 0."""
    lag = DriveLag(a=0.1586, steps=2.0)
    np.testing.assert_allclose(numeric_held_loop_limits(lag), held_loop_limits(lag), atol=1e-6)
    for d in (1, 2, 3):
        for f in (held_loop_limits, numeric_held_loop_limits, weight_loop_limit):
            with pytest.raises(ValueError, match="faster than its drive"):
                f(lag, d)
    for bad in (-1, 2.5, "2", None):
        for f in (held_loop_limits, weight_loop_limit):
            with pytest.raises(ValueError, match="whole number of samples >= 0"):
                f(FRANKA, bad)


@pytest.mark.parametrize("d", range(2, 7))
def test_without_a_drive_the_limits_are_the_closed_forms(d):
    """``x+ = x - c x[k-d]``: ``z^d (z - 1) + c``, stable below ``2 sin(pi
    / (2 (2 d + 1)))`` (the roots cross the unit circle where ``z^d (z - 1)``
    has modulus ``c`` and argument pi), real and positive up to the double
    root ``z = d / (d + 1)``, ``c = d^d / (d + 1)^(d + 1)``; and the drive
    with ``a = 1`` (its tick alone) is one more tick of delay."""
    smooth, stable = held_loop_limits(None, d)
    assert stable == pytest.approx(2.0 * math.sin(math.pi / (2 * (2 * d + 1))), abs=1e-9)
    assert smooth == pytest.approx(d ** d / (d + 1) ** (d + 1), abs=1e-9)
    np.testing.assert_allclose(held_loop_limits(DriveLag(a=1.0), d - 1), (smooth, stable), atol=1e-9)


def held_loop(c, d, a=None, steps=5000):
    """One mode of the held loop stepped from ``x = 1`` (the rest at 0):
    behind the drive ``x[k+1] = x[k] - c y[k]``, ``y[k+1] = y[k] + a (x[k-d]
    - y[k])``; without it ``x[k+1] = x[k] - c x[k-d]``."""
    x, y = np.zeros(steps + 1), 0.0
    x[0] = 1.0
    for k in range(steps):
        late = x[k - d] if k >= d else 0.0
        if a is None:
            x[k + 1] = x[k] - c * late
        else:
            x[k + 1], y = x[k] - c * y, y + a * (late - y)
    return x


def growth(x, window=500):
    """The largest ``|x|`` of the last window over that of the window after the first."""
    return np.max(np.abs(x[-window:])) / np.max(np.abs(x[window:2 * window]))


@pytest.mark.parametrize("d", [2, 3])
@pytest.mark.parametrize("a", [FRANKA.a, 0.5, None])
def test_the_stable_limit_separates_a_loop_that_decays_from_one_that_grows(d, a):
    """At 0.98 of the limit the mode has decayed 20-fold after 5000 ticks,
    at 1.02 grown 20-fold (30 Hz: 1 -+ 0.0012 per tick)."""
    lag = None if a is None else DriveLag(a=a)
    stable = held_loop_limits(lag, d)[1]
    assert growth(held_loop(0.98 * stable, d, a)) < 0.05
    assert growth(held_loop(1.02 * stable, d, a)) > 20.0


def sign_changes(x, start):
    return int(np.sum(np.diff(np.sign(x[start:])) != 0))


@pytest.mark.parametrize("d", [2, 3, 5])
def test_the_smooth_limit_separates_a_loop_that_settles_from_one_that_rings(d):
    """Behind the 30 Hz drive: below the smooth limit the mode settles
    without changing sign once its fast roots have died (after 200 ticks),
    above it keeps ringing (its slow pair complex)."""
    smooth = held_loop_limits(FRANKA, d)[0]
    assert sign_changes(held_loop(0.9 * smooth, d, FRANKA.a, 3000), 200) == 0
    assert sign_changes(held_loop(1.1 * smooth, d, FRANKA.a, 3000), 200) >= 4


def weight_loop(g, d, a, steps, scale=1.0):
    """One mode of law (26)'s lag-scaled fixed-rate step behind the drive,
    stepped from ``e = 1``: the command ``u[k] = N[k] - g e[k]``, acting on
    the drive ``d`` ticks late, ``y[k+1] = y[k] + a (u[k-d] - y[k])``,
    ``e[k+1] = e[k] + y[k]``, ``N[k+1] = N[k] - g r e[k]``, ``r`` the step
    ``STEP_MARGIN a / (1 + a)`` (times ``scale``); returns ``e``."""
    r = STEP_MARGIN * a / (1.0 + a) * scale
    e, u = np.zeros(steps + 1), np.zeros(steps + 1)
    e[0], N, y = 1.0, 0.0, 0.0
    for k in range(steps):
        u[k] = N - g * e[k]
        late = u[k - d] if k >= d else 0.0
        e[k + 1], N, y = e[k] + y, N - g * r * e[k], y + a * (late - y)
    return e


@pytest.mark.parametrize("d", [2, 3, 4, 5])
def test_the_weight_loop_limit_separates_a_loop_that_decays_from_one_that_grows(d):
    """Behind the 30 Hz drive at ``d`` ticks (0.166, 0.109, 0.073, 0.045):
    0.98 of it decays, 1.02 grows, over 40000 ticks (at d = 5 the stiffest
    mode moves by 1 -+ 9e-5 per tick there); and the limits fall with ``d``
    from the one tick's 0.272."""
    limit = weight_loop_limit(FRANKA, d)
    assert limit == pytest.approx({2: 0.1661, 3: 0.1094, 4: 0.0725, 5: 0.0454}[d], abs=1e-4)
    assert limit < weight_loop_limit(FRANKA, d - 1)
    assert growth(weight_loop(0.98 * limit, d, FRANKA.a, 40000), 1000) < 0.2
    assert growth(weight_loop(1.02 * limit, d, FRANKA.a, 40000), 1000) > 5.0


def test_past_its_margin_the_delay_leaves_the_step_unstable_on_every_mode():
    """At 8 ticks behind the 30 Hz drive the slow modes' own limit on the
    step falls below ``STEP_MARGIN a / (1 + a)``: the limit is 0 (a mode of
    ``g = 0.002`` grows, at 7 ticks, below their limit of 0.005, decays),
    and the warning says so whatever ``h lambda``."""
    assert weight_loop_limit(FRANKA, 7) == pytest.approx(0.0052, abs=1e-4) and weight_loop_limit(FRANKA, 8) == 0.0
    assert growth(weight_loop(0.002, 8, FRANKA.a, 40000), 1000) > 4.0
    assert growth(weight_loop(0.002, 7, FRANKA.a, 40000), 1000) < 0.8


def test_the_rate_a_delay_of_several_ticks_needs():
    """``minimum_rate`` puts the loop on the limit at its delay, and more
    delay needs more rate (the Panda's K1 alone behind the 30 Hz drive)."""
    rates = [minimum_rate(118.74, 30.0, drive=True, command_delay=d) for d in (1, 2, 3)]
    assert rates[0] == pytest.approx(212.8, abs=0.1) and rates[0] < rates[1] < rates[2]
    h = 1.0 / rates[2]
    assert h * 118.74 == pytest.approx(held_loop_limits(drive_lag(30.0, h, h), 3)[1], rel=1e-9)


def test_the_report_and_the_warning_at_several_ticks():
    """panda_lab at 1 kHz (``h lambda_max`` 0.24, K1 alone): at 3 ticks
    stable below 0.273, its message says the ticks, and the network's step
    (stable below 0.109 there unscaled) is scaled instead of warned of; at 5
    ticks (the held loop's limit 0.189, no step stable) it is warned of; at
    1 tick (0.272) not."""
    r = resolve(load_scenario("panda_lab"), warn=False)
    report = sampling_rule(r.robot, r.controller, 1e-3, r.actuators, command_delay=3)
    assert report.h_lambda == pytest.approx(0.24, abs=0.005) and report.robust_slope == 0.0
    assert report.stable_limit == pytest.approx(0.2731, abs=1e-4) and report.stable and report.chatters
    assert "with 3 ticks of delay and the drive's low-pass" in report.message()
    assert "above 0.273 it is unstable" in report.message()
    assert weight_loop_limit(FRANKA, 3) == pytest.approx(0.109, abs=1e-3) and weight_loop_warning(report) is None
    line = weight_loop_warning(replace(report, command_delay=5))
    assert line is not None and "reaches 0.0454" in line and "5 ticks of delay" in line
    assert weight_loop_warning(replace(report, command_delay=1)) is None
    assert "unstable on every mode" in weight_loop_warning(replace(report, command_delay=8))
    assert not replace(report, command_delay=4).stable  # 0.223


def report_at(h_lambda, d, lag=FRANKA):
    return SamplingReport(period=1e-3, robust_slope=0.0, max_eigenvalue=h_lambda / 1e-3, h_lambda=h_lambda,
                          effective_epsilon=math.inf, lag=lag, command_delay=d)


def test_a_delay_budget_scales_the_weight_step_until_the_stiffest_mode_is_stable():
    """panda_lab's stiffest mode (h lambda 0.24) at a budget of 2 ticks: the
    weight step scaled by about 0.36 brings its loop's limit to 0.24 / 0.8
    (simulated: the mode decays at that step and grows at the unscaled one);
    no scale at one tick or without a drive; at 3 ticks, where the held
    loop's own limit (0.273) leaves no step that margin, the largest step
    stable up to 0.24 / 0.95 (about 0.17); none (1) where no step is stable
    (4 ticks: the held loop's limit 0.223 < 0.24, refused by the rule)."""
    scale = delay_step_scale(report_at(0.24, 2))
    assert 0.3 < scale < 0.4
    assert weight_loop_limit(FRANKA, 2, scale) >= 0.24 / DELAY_STEP_MARGIN
    assert weight_loop_limit(FRANKA, 2, scale + 0.01) < 0.24 / DELAY_STEP_MARGIN  # the largest such step
    assert growth(weight_loop(0.24, 2, FRANKA.a, 40000, scale), 1000) < 0.2
    assert growth(weight_loop(0.24, 2, FRANKA.a, 40000), 1000) > 5.0
    assert delay_step_scale(report_at(0.24, 1)) == 1.0 and delay_step_scale(report_at(0.24, 3, lag=None)) == 1.0
    assert delay_step_scale(report_at(0.1, 2)) == 1.0  # soft enough already
    three = delay_step_scale(report_at(0.24, 3))
    assert 0.1 < three < 0.25 and weight_loop_limit(FRANKA, 3, three) >= 0.24 / DELAY_STEP_MARGIN_LEAST
    assert weight_loop_limit(FRANKA, 3, three + 0.01) < 0.24 / DELAY_STEP_MARGIN_LEAST
    assert growth(weight_loop(0.24, 3, FRANKA.a, 40000, three), 1000) < 0.5
    assert delay_step_scale(report_at(0.24, 4)) == 1.0
    assert weight_loop_warning(report_at(0.24, 2)) is None  # the scaled step is stable: nothing to warn of
