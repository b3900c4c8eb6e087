"""The answer floor's stand-in controller (``drake_anc.hardware.answer_floor``,
``python -m drake_anc.cli.answer_floor``): in one process with the simulated
Franka every status is answered and applied the tick after it, the arm held
where it began, through the pick-up too; the app's bad input."""

import subprocess
import sys

import numpy as np
import pytest
from pydrake.lcm import DrakeLcm

from app_support import REPO
from franka_support import panda_mocap

from drake_anc.cli.common import EXIT_BAD_INPUT
from drake_anc.hardware import franka_driver as fd
from drake_anc.hardware.answer_floor import HoldingStandIn
from drake_anc.scenario import load_scenario


def test_in_process_each_status_is_answered_the_arm_held_through_a_pick_up():
    """Every status answered once, in order, each answer applied at the
    tick after its status (the driver's ``answered_ticks``); the joints held
    where they began, and through a 2 kg pick-up at 0.2 s no reflex (the
    hold's ``kp = kd / 0.1 s``, gravity left to the driver)."""
    text = panda_mocap(1.0).replace("  actuators: {}\n", "  actuators: {}\n  pickup: {mass: 2.0, position: [0.0, 0.0, "
                                                         "0.05], time: 0.2}\n")
    assert "pickup" in text
    scenario = load_scenario(data=text)
    lcm = DrakeLcm("memq://")
    side = fd.build_franka_side(scenario, lcm, fd.FrankaDriverConfig(), realtime=False)
    now = [50.0]
    stand_in = HoldingStandIn(scenario, lcm, clock=lambda: now[0])
    side.initialize()
    q0 = np.array(scenario.robot.initial_positions)
    for k in range(600):
        now[0] = 50.0 + k * fd.PERIOD
        assert side.step() == 1
    c = side.counters()
    assert side.ended() is None and side.diverged is None
    rows = stand_in.array()
    assert len(rows) == 599 and stand_in.undecodable == 0  # the last tick's status is handled at a tick after it
    assert np.all(np.diff(rows[:, 0]) > 0)  # one answer per status, in order
    assert c["expired"] == 0 and c["answered_ticks"] >= 598  # the first tick has no status before it
    logs = side.logs()
    q, v, before = logs["plant_state"][:, :7], logs["plant_state"][:, 7:], logs["t"] < 0.2
    assert np.abs(q[before] - q0).max() < 1e-3  # held where it began
    # The hold is soft (kp = kd / 0.1 s, kd the driver's scaled to h lambda = 0.2): the 2 kg make the
    # shoulder and elbow sag by 0.17 rad at most (measured), slowly, far from the velocity limits.
    assert np.abs(q - q0).max() < 0.3 and np.abs(v).max() < 1.0
    report = stand_in.report()
    assert report["answers"] == 599 and report["cpu_per_answer_us"]["p50"] > 0


@pytest.mark.parametrize("argv, words", [
    (["--driver", "drake_anc"], ["--driver", "franka"]),
    (["--idle-exit", "0"], ["--idle-exit"]),
    (["--scenario", "no_such_scenario"], ["no_such_scenario"]),
])
def test_the_app_refuses_bad_input_with_one_line(argv, words, tmp_path):
    proc = subprocess.run([sys.executable, "-m", "drake_anc.cli.answer_floor", *argv, "--lcm-url", "memq://"],
                          cwd=REPO, capture_output=True, text=True, timeout=120, stdin=subprocess.DEVNULL)
    assert proc.returncode == EXIT_BAD_INPUT, proc.stderr
    lines = [line for line in proc.stderr.splitlines() if not line.startswith("warning")]
    assert len(lines) == 1 and all(w in lines[0] for w in words), proc.stderr
