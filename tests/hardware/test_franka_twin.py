"""The in-diagram twin of a Franka run (``loop_measurement.franka_tracking``):
the station replays the driver's recorded delays (``CommandReplay``, from
the arm's telemetry by ``recorded_ages``), so that the diagram sees the
protocol's tick and every late or held answer the run had."""

import argparse

import numpy as np
import pytest

from franka_support import InProcess, panda_mocap

from drake_anc.cli.common import BadInput
from drake_anc.cli.lcm_measure import budget_twin, franka_twin
from drake_anc.hardware.loop_measurement import _budget_markdown, budget_check
from drake_anc.outputs.metrics import scored_position
from drake_anc.run import simulate
from drake_anc.scenario import load_scenario
from drake_anc.station.command_replay import recorded_ages


def test_the_twin_with_the_replayed_delays_follows_the_loop_closer_than_without():
    """Both sides in one process, one status in seven lost (the driver then
    holds the last answer: 2 ticks); the twin with those delays replayed
    is within 0.1 mm of the arm (measured 0.051 mm over 2 s) and within half
    of what the twin with the drive's tick alone is off (0.154 mm)."""
    duration = 1.5
    scenario = load_scenario(data=panda_mocap(duration))
    rig = InProcess(scenario, drop=lambda k: k % 7 == 5)
    rig.run(int(duration * 1000))
    tel = rig.side.telemetry.arrays()
    status, updates, applied = tel["status"], tel["updates"], tel["applied"]
    k0 = int(np.flatnonzero(status[:, 0] == applied[0, 0])[0])
    ages, damping = recorded_ages(status[:, 0], updates[:, 4], updates[:, 3] > 0)
    ages = ages[k0:]
    assert np.sum(ages == 2) > 150 and np.sum(ages == 1) > 1000 and ages.max() == 2
    assert damping[k0 + 1:].sum() == 0  # every tick after the first answer applied one
    t_log, p_log = rig.tool_positions()
    twin = franka_twin(scenario, 1000.0, 1)
    off = {}
    for name, replayed in (("replay", ages), ("plain", None)):
        ref = simulate(twin, command_ages=replayed)
        t = t_log - k0 * 1e-3
        keep = (t >= 0.0) & (t <= ref.logs["t"][-1])
        p_ref = scored_position(ref.logs)
        p_twin = np.column_stack([np.interp(t[keep], ref.logs["t"], p_ref[:, i]) for i in range(3)])
        off[name] = np.linalg.norm(p_log[keep] - p_twin, axis=1).max()
    assert off["replay"] < 1e-4 and off["replay"] < 0.5 * off["plain"], off


def test_the_budget_check_replays_the_run_in_the_twin_of_each_budget(tmp_path):
    """``budget_check``: the delays of a run of panda_lab_franka (1.5 s,
    its 2 kg picked up at 0.5 s) with one status in five lost (the driver
    holds the last answer: 2 ticks) replayed in the twin of the controller
    designed for 1 and for 3 ticks; both hold, and the larger budget's
    capped K1 and scaled weight step let the pick-up further off the path
    under the same delays (the trade the report shows; measured 6.9, 13.5
    and 23.0 mm rms after 0.5 s at 1, 2 and 3 ticks)."""
    duration = 1.5
    scenario = load_scenario("panda_lab_franka")
    scenario.duration, scenario.robot.pickup.time = duration, 0.5
    rig = InProcess(scenario, drop=lambda k: k % 5 == 3)
    rig.run(int(duration * 1000))
    tel = rig.side.telemetry.arrays()
    run = tmp_path / "robot.npz"
    np.savez(run, status=tel["status"], updates=tel["updates"], applied=tel["applied"])
    checks = {b: budget_check(run, franka_twin(scenario, 1000.0, b), b, 0.5) for b in (1, 3)}
    for b, c in checks.items():
        assert c["delay_budget"] == b and not c["diverged"] and c["divergence"] is None, c
        assert abs(c["ran_s"] - duration) < 0.01 and 0 < c["rms_tracking_error"] <= c["max_tracking_error"] < 0.05, c
        assert 0 < c["peak_speed_share"] < 0.5 and 1 <= c["peak_speed_joint"] <= 7, c
    assert checks[3]["rms_tracking_error"] > 1.2 * checks[1]["rms_tracking_error"], checks
    empty = tmp_path / "empty.npz"
    np.savez(empty, status=tel["status"][:0], updates=tel["updates"][:0], applied=tel["applied"][:0])
    assert budget_check(empty, franka_twin(scenario, 1000.0, 3), 3, 0.5) is None


def test_the_report_shows_both_budgets_side_by_side():
    held = {"diverged": False, "divergence": None, "ran_s": 60.0, "max_tracking_error": 0.0123,
            "rms_tracking_error": 0.00456, "peak_speed_share": 0.042, "peak_speed_joint": 4}
    lost = {"diverged": True, "divergence": "t = 9.1360 s: |pd - p| = 0.2551 m exceeds max_position_error = 0.25",
            "ran_s": 9.135, "max_tracking_error": 0.266, "rms_tracking_error": 0.0719, "peak_speed_share": 1.07,
            "peak_speed_joint": 1}
    lines = _budget_markdown({"delay_budget": 2, "tracking": {"transient": 5.0, "twin": lost},
                              "budget_check": {"delay_budget": 3, **held}})
    text = "\n".join(lines)
    assert "| 2 (the run's) | diverged: t = 9.1360 s: \\|pd - p\\| = 0.2551 m exceeds" in text
    assert "| 0.266 | 0.0719 | joint 1: 107 % (a velocity reflex) |" in text
    assert "| 3 | held its 60 s | 0.0123 | 0.00456 | joint 4: 4 % |" in text
    assert _budget_markdown({"tracking": {"transient": 5.0, "twin": held}}) == []  # no check: no section


def test_a_default_budget_check_the_scenario_refuses_is_skipped_and_an_asked_one_is_bad_input():
    """panda_lab_franka at 4 ticks softens more of K1's modes than the light
    ones the cap is for (refused): the default check of a 3-tick run (3 + 1)
    is skipped, said why; asked for, it is exit 2 naming the option."""
    scenario = load_scenario("panda_lab_franka")
    scenario.duration = 20.0
    args = argparse.Namespace(rate=1000.0, budget_check=4)
    twin, skipped = budget_twin(scenario, args, asked=False)
    assert twin is None and skipped.startswith("skipped: the default budget (4 ticks) is refused") and "K1" in skipped
    with pytest.raises(BadInput, match=r"--budget-check 4: .*K1"):
        budget_twin(scenario, args, asked=True)
    args.budget_check = 3
    twin, skipped = budget_twin(scenario, args, asked=False)
    assert skipped is None and twin.sampling.command_delay == 3
