"""Summary metrics on synthetic logs whose answers are known."""

import numpy as np
import pytest

from drake_anc.metrics import bound_35_report, jacobian_report, reference_report
from drake_anc.scenario import load_scenario


def test_jacobian_report_times_the_damped_stretch():
    t = np.arange(0.0, 10.0, 0.005)
    cond = np.where((t >= 2.0) & (t < 3.5), 5e4, 30.0)
    cond[np.searchsorted(t, 3.0)] = 2e6
    r = jacobian_report({"t": t, "jacobian_condition": cond[:, None]}, 1000.0)
    assert r["max_condition_number"] == 2e6 and r["time_of_max_s"] == pytest.approx(3.0)
    assert r["damped_time_s"] == pytest.approx(1.5, abs=0.006)
    assert r["first_damped_s"] == pytest.approx(2.0)
    quiet = jacobian_report({"t": t, "jacobian_condition": np.full((t.size, 1), 30.0)}, 1000.0)
    assert quiet["damped_time_s"] == 0.0 and quiet["first_damped_s"] is None


def test_bound_35_against_the_largest_error_after_the_transient():
    s = load_scenario()  # Kp 2, Kv 5, K1 20, eps1 0.5: bound sqrt(0.5 / 2) = 0.5
    t = np.linspace(0.0, 10.0, 1001)
    e1 = np.zeros((t.size, 6))
    e2 = np.zeros((t.size, 6))
    e1[t < 5.0, 0] = 1.0  # the transient does not count
    e1[t > 7.0, 0], e2[t > 7.0, 0] = 0.003, 0.004  # |e| = 0.005 after 5 s
    r = bound_35_report({"t": t, "e1": e1, "e2": e2}, s)
    assert r["bound"] == pytest.approx(0.5)
    assert r["max_error_norm"] == pytest.approx(0.005)
    assert r["bound_over_measured"] == pytest.approx(100.0)


def test_reference_peak_speed_of_a_known_path():
    t = np.linspace(0.0, 20.0, 4001)
    pd = np.stack([0.1 * np.sin(0.5 * t), 0.1 * np.cos(0.5 * t), np.zeros_like(t)], axis=1)  # 5 cm/s
    assert reference_report({"t": t, "pd": pd})["peak_speed_m_s"] == pytest.approx(0.05, rel=1e-4)
