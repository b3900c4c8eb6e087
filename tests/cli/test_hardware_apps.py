"""The three hardware apps (apps/robot.py, apps/controller.py,
apps/lcm_measure.py) under the apps' policy (drake_anc.cli.common,
docs/apps.md, docs/hardware.md): every bad argument, URL and output place is
exit 2 with one line and nothing run or written; the robot's divergence is
3 with its telemetry kept, no controller within the handshake timeout is 5,
a refused start 2, a signal 130 after a clean stop; lcm_measure measures
the transport floor, publishes its folder whole, refuses an earlier result
without --force, and on a failed side says which, keeping what was written;
robot and controller as two processes over UDP, the controller killed and
resumed from its checkpoint.

The argument matrix runs the apps' ``main`` in this process (fast, with
whatever would run replaced by a trap); the exit codes of real runs, the
signals and lcm_measure run the apps in subprocesses on private multicast
ports (ttl=0).
"""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from app_support import (REPO, alive, assert_one_line, children, interrupt, problem_lines, run_here, run_subprocess,
                         start_subprocess, tree, wait_for)

from drake_anc.cli.common import EXIT_BAD_INPUT, EXIT_DIVERGED, EXIT_INTERNAL, EXIT_INTERRUPTED, EXIT_NO_PEER, EXIT_OK
from drake_anc.cli.hardware import EXIT_PEER_LOST
from drake_anc.hardware import messages as msg
from drake_anc.hardware.robot_side import BRAKING, RUNNING
from drake_anc.resolution import resolve
from drake_anc.scenario import load_scenario

#: The real-time process tests run on one pytest-xdist worker, one after the other
#: (``--dist loadgroup``): two of them at once overload two cores.
pytestmark = pytest.mark.xdist_group("realtime")


#: A scenario whose arm "diverges" as soon as it moves (the robot's monitor).
TWITCHY = "max_joint_speed: 0.05\nduration: 5.0\n"


def private_url():
    return f"udpm://239.255.76.67:{random.randint(20000, 30000)}?ttl=0"


def run_main(capsys, module, *argv):
    """``drake_anc.cli.<module>.main(argv)`` in this process: ``(code, stdout, stderr)``."""
    return run_here(capsys, module, *argv)


@pytest.fixture
def nothing_runs(monkeypatch):
    """Whatever would start running raises: a bad input must be refused first."""
    from drake_anc.cli import controller, lcm_measure, robot

    def trap(*args, **kwargs):
        raise AssertionError("ran although the input was bad")
    monkeypatch.setattr(robot, "build_robot_side", trap)
    monkeypatch.setattr(controller, "ControllerNode", trap)
    monkeypatch.setattr(lcm_measure, "measure_into", trap)


# ================================================================ bad arguments, in this process

def _places(tmp_path):
    plain = tmp_path / "plainfile"
    plain.write_text("precious\n")
    (tmp_path / "afolder").mkdir()
    (tmp_path / "dangling").symlink_to(tmp_path / "gone")
    return {"PROC": "/proc/drake_anc_x/t.npz", "UNDER_FILE": str(plain / "t.npz"), "FOLDER": str(tmp_path / "afolder"),
            "BROKEN": str(tmp_path / "dangling"), "MISSING": str(tmp_path / "nope.yaml")}


BAD = [
    # (module, argv, words the line names)
    ("robot", ["--rate", "-5"], ["--rate", "positive"]),
    ("robot", ["--rate", "nan"], ["--rate"]),
    ("robot", ["--rate", "inf"], ["--rate"]),
    ("robot", ["--rate", "fast"], ["--rate"]),
    ("robot", ["--timeout", "0"], ["--timeout"]),
    ("robot", ["--duration", "-1"], ["--duration"]),
    ("robot", ["--brake-time-constant", "0"], ["--brake-time-constant"]),
    ("robot", ["--handshake-timeout", "-1"], ["--handshake-timeout"]),
    ("robot", ["--handshake-timeout", "nan"], ["--handshake-timeout"]),
    ("robot", ["--poll", "-0.001"], ["--poll"]),
    ("robot", ["--spin", "inf"], ["--spin"]),
    ("robot", ["--report-period", "0"], ["--report-period"]),
    ("robot", ["--rt-priority", "100"], ["--rt-priority"]),
    ("robot", ["--rt-priority", "-1"], ["--rt-priority"]),
    ("robot", ["--channel-prefix", "A B"], ["--channel-prefix"]),
    ("robot", ["--channel-prefix", "X" * 60], ["--channel-prefix", "63"]),
    ("robot", ["--bogus"], ["--bogus"]),
    ("robot", ["--lcm-url", "bogus://x"], ["--lcm-url", "unknown LCM provider 'bogus'"]),
    ("robot", ["--lcm-url", "localhost"], ["--lcm-url", "unknown LCM provider"]),
    ("robot", ["--lcm-url", "udpm://notanip:7667"], ["--lcm-url", "Bad multicast IP address"]),
    ("robot", ["--lcm-url", "udpm://239.255.76.67:7667?ttl=0&bogus=1"], ["unknown provider argument bogus"]),
    ("robot", ["--lcm-url", "udpm://239.255.76.67:7667?ttl=x"], ["--lcm-url", "ttl"]),
    ("robot", ["--lcm-url", "memq://"], ["--lcm-url", "memq:// reaches only this process"]),
    ("robot", ["--telemetry", "PROC"], ["--telemetry", "/proc"]),
    ("robot", ["--telemetry", "UNDER_FILE"], ["--telemetry", "is a file"]),
    ("robot", ["--telemetry", "FOLDER"], ["--telemetry", "is a folder"]),
    ("robot", ["--telemetry", "BROKEN"], ["--telemetry", "broken symbolic link"]),
    ("robot", ["--scenario", "MISSING"], ["does not exist"]),
    ("robot", ["--meshcat", "--meshcat-port", "70000"], ["--meshcat-port", "1 to 65535"]),
    ("robot", ["--torque-limit-factor", "-1"], ["--torque-limit-factor", "non-negative"]),
    ("robot", ["--torque-limit-factor", "nan"], ["--torque-limit-factor"]),
    ("robot", ["--controller-lost-after", "0"], ["--controller-lost-after", "positive"]),
    ("robot", ["--meshcat", "--meshcat-host", "999.1.1.1"], ["--meshcat-host", "999.1.1.1"]),
    ("controller", ["--rate", "-5"], ["--rate", "positive"]),
    ("controller", ["--rate", "0"], ["--rate"]),
    ("controller", ["--checkpoint", "PROC"], ["--checkpoint", "/proc"]),
    ("controller", ["--checkpoint", "UNDER_FILE"], ["--checkpoint", "is a file"]),
    ("controller", ["--checkpoint", "FOLDER"], ["--checkpoint", "is a folder"]),
    ("controller", ["--checkpoint-every", "-1"], ["--checkpoint-every"]),
    ("controller", ["--joint-tolerance", "-0.1"], ["--joint-tolerance", "non-negative"]),
    ("controller", ["--pose-tolerance", "nan"], ["--pose-tolerance"]),
    ("controller", ["--orientation-tolerance", "inf"], ["--orientation-tolerance"]),
    ("controller", ["--resume-tolerance", "-1"], ["--resume-tolerance"]),
    ("controller", ["--idle-exit", "0"], ["--idle-exit"]),
    ("controller", ["--start-timeout", "-1"], ["--start-timeout"]),
    ("controller", ["--rt-priority", "1000"], ["--rt-priority"]),
    ("controller", ["--lcm-url", "bogus://x"], ["--lcm-url", "unknown LCM provider"]),
    ("controller", ["--lcm-url", "udpm://1.2.3.4:7667"], ["--lcm-url", "IP_ADD_MEMBERSHIP"]),
    ("controller", ["--telemetry", "PROC"], ["--telemetry", "/proc"]),
    ("controller", ["--telemetry", "FOLDER", "--checkpoint", "FOLDER"], ["is a folder"]),
    ("controller", ["--scenario", "MISSING"], ["does not exist"]),
    ("lcm_measure", ["--rate", "0"], ["--rate"]),
    ("lcm_measure", ["--duration", "nan"], ["--duration"]),
    ("lcm_measure", ["--transient", "-1"], ["--transient"]),
    ("lcm_measure", ["--floor-seconds", "-1"], ["--floor-seconds"]),
    ("lcm_measure", ["--floor-busy-seconds", "x"], ["--floor-busy-seconds"]),
    ("lcm_measure", ["--answer-floor-seconds", "-1"], ["--answer-floor-seconds"]),
    ("lcm_measure", ["--answer-floor-seconds", "5"], ["--answer-floor-seconds", "--driver franka"]),
    ("lcm_measure", ["--budget-check", "-1"], ["--budget-check"]),
    ("lcm_measure", ["--driver", "franka", "--scenario", "panda_lab_streamed"], ["!Streamed", "four terminals"]),
    ("lcm_measure", ["--budget-check", "two"], ["--budget-check"]),
    ("lcm_measure", ["--budget-check", "3"], ["--budget-check", "--driver franka"]),
    ("lcm_measure", ["--driver", "franka", "--scenario", "panda_lab_franka", "--duration", "20", "--budget-check", "2",
                     "--controller-arg=--delay-budget=2"], ["--budget-check 2", "the run's own --delay-budget"]),
    ("lcm_measure", ["--driver", "franka", "--scenario", "panda_lab_franka", "--duration", "20", "--budget-check", "3",
                     "--no-tracking"],
     ["--budget-check 3", "--no-tracking"]),
    ("lcm_measure", ["--baseline-checkout", "FOLDER"], ["--baseline-checkout", "not a checkout of this project"]),
    ("lcm_measure", ["--baseline-checkout", "MISSING"], ["--baseline-checkout", "not a checkout of this project"]),
    ("lcm_measure", ["--rt-priority", "100"], ["--rt-priority"]),
    ("lcm_measure", ["--out", "PROC"], ["--out", "/proc"]),
    ("lcm_measure", ["--out", "UNDER_FILE"], ["--out", "is a file"]),
    ("lcm_measure", ["--out", "BROKEN"], ["--out"]),
    ("lcm_measure", ["--robot-arg", "--rate -5"], ["--robot-arg", "set by lcm_measure"]),
    ("lcm_measure", ["--robot-arg", "--timeout -5"], ["--robot-arg", "--timeout"]),
    ("lcm_measure", ["--robot-arg=--telemetry=x.npz"], ["--robot-arg", "set by lcm_measure"]),
    ("lcm_measure", ["--controller-arg=--rate=500"], ["--controller-arg", "set by lcm_measure"]),
    ("lcm_measure", ["--controller-arg=--joint-tolerance=-1"], ["--controller-arg", "--joint-tolerance"]),
    ("lcm_measure", ["--controller-arg=--nope"], ["--controller-arg", "--nope"]),
    ("lcm_measure", ["--scenario", "MISSING"], ["does not exist"]),
    ("lcm_measure", ["--duration", "0.001"], ["--duration", "log_period"]),
]


@pytest.mark.parametrize("module, argv, words", BAD, ids=[f"{m.split('_')[0]}:{' '.join(a)}"[:70] for m, a, _ in BAD])
def test_a_bad_argument_is_exit_2_with_one_line_and_nothing_run_or_written(capsys, tmp_path, monkeypatch,
                                                                          nothing_runs, module, argv, words):
    places = _places(tmp_path)
    monkeypatch.chdir(tmp_path)
    before = tree(tmp_path)
    code, _, err = run_main(capsys, module, *[places.get(a, a) for a in argv])
    assert code == EXIT_BAD_INPUT, err
    assert_one_line(err, *words)
    assert tree(tmp_path) == before
    assert (tmp_path / "plainfile").read_text() == "precious\n"


def test_the_same_file_for_telemetry_and_checkpoint_is_refused(capsys, tmp_path, nothing_runs):
    same = tmp_path / "x.npz"
    code, _, err = run_main(capsys, "controller", "--telemetry", same, "--checkpoint", same)
    assert code == EXIT_BAD_INPUT
    assert_one_line(err, "--telemetry and --checkpoint are the same file")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("module", ["robot", "controller", "lcm_measure"])
def test_a_refused_rt_priority_is_exit_2_before_anything_runs(capsys, tmp_path, monkeypatch, nothing_runs, module):
    def refuse(*args):
        raise PermissionError(1, "Operation not permitted")
    monkeypatch.setattr(os, "sched_setscheduler", refuse)
    argv = ["--rt-priority", "10"] + (["--out", tmp_path / "out"] if module == "lcm_measure" else [])
    code, _, err = run_main(capsys, module, *argv)
    assert code == EXIT_BAD_INPUT
    assert_one_line(err, "--rt-priority 10", "refuses SCHED_FIFO", "Operation not permitted")
    assert list(tmp_path.iterdir()) == []


def test_a_controller_rate_other_than_the_fixed_rate_is_refused(capsys, tmp_path, nothing_runs):
    path = tmp_path / "s.yaml"
    path.write_text("controller: !AdaptiveNn {sample_rate_hz: 1000, rate_aware_robust_term: true}\n")
    code, _, err = run_main(capsys, "controller", "--scenario", path, "--rate", "500")
    assert code == EXIT_BAD_INPUT
    assert_one_line(err, "--rate 500", "differs", "1000")


def test_a_checkpoint_that_is_not_one_is_refused_at_start(capsys, tmp_path):
    bad = tmp_path / "ck.npz"
    bad.write_bytes(b"torn")
    code, _, err = run_main(capsys, "controller", "--checkpoint", bad, "--lcm-url", private_url())
    assert code == EXIT_BAD_INPUT
    assert_one_line(err, str(bad), "not a readable checkpoint")
    assert bad.read_bytes() == b"torn"


def _earlier_result(tmp_path):
    out = tmp_path / "earlier"
    out.mkdir()
    (out / "report.json").write_text("{}\n")
    (out / "scenario.yaml").write_text("duration: 1\n")
    return out


def test_measure_refuses_an_earlier_result_without_force(capsys, tmp_path, nothing_runs):
    out = _earlier_result(tmp_path)
    before = tree(tmp_path)
    code, _, err = run_main(capsys, "lcm_measure", "--out", out, "--duration", "1")
    assert code == EXIT_BAD_INPUT
    assert_one_line(err, "--out", "already exists", "--force")
    assert tree(tmp_path) == before
    # Nor, with --force, a folder of the user's own that holds no result.
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("mine\n")
    before = tree(tmp_path)
    code, _, err = run_main(capsys, "lcm_measure", "--out", mine, "--force")
    assert code == EXIT_BAD_INPUT
    assert_one_line(err, "holds no earlier result")
    assert tree(tmp_path) == before


INTERNAL = {"robot": "build_robot_side", "controller": "ControllerNode", "lcm_measure": "measure_into"}


@pytest.mark.parametrize("debug", [False, True], ids=["plain", "--debug"])
@pytest.mark.parametrize("module", list(INTERNAL))
def test_an_internal_error_is_one_line_unless_debug_is_asked(capsys, tmp_path, monkeypatch, module, debug):
    import importlib

    def broken(*args, **kwargs):
        raise ZeroDivisionError("a bug")
    monkeypatch.setattr(importlib.import_module(f"drake_anc.cli.{module}"), INTERNAL[module], broken)
    argv = ["--lcm-url", private_url()] if module != "lcm_measure" else ["--out", tmp_path / "out"]
    code, _, err = run_main(capsys, module, *argv, *(["--debug"] if debug else []))
    assert code == EXIT_INTERNAL
    if debug:
        assert "Traceback" in err and "ZeroDivisionError: a bug" in err
    else:
        assert_one_line(err, "internal error, ZeroDivisionError: a bug", "--debug")
    assert list(tmp_path.iterdir()) == []


# ================================================================ the real apps, in subprocesses

SUBPROCESS_BAD = [
    ("robot", ["--rate", "-5"], ["--rate"]),
    ("robot", ["--lcm-url", "bogus://x"], ["--lcm-url", "unknown LCM provider 'bogus'"]),
    ("controller", ["--rate", "-5"], ["--rate"]),
    ("controller", ["--checkpoint", "/proc/x/y"], ["--checkpoint", "/proc"]),
    ("lcm_measure", ["--floor-seconds", "nan"], ["--floor-seconds"]),
]


@pytest.mark.parametrize("app, argv, words", SUBPROCESS_BAD, ids=[f"{a}:{' '.join(v)}" for a, v, _ in SUBPROCESS_BAD])
def test_the_apps_refuse_bad_input_in_one_line_without_a_traceback(tmp_path, app, argv, words):
    proc = run_subprocess(app, *argv, timeout=120)
    assert proc.returncode == EXIT_BAD_INPUT, proc.stderr
    assert_one_line(proc.stderr, *words)
    assert proc.stdout == ""


def test_the_robot_without_a_controller_exits_5_and_writes_nothing(tmp_path):
    telemetry = tmp_path / "robot.npz"
    proc = run_subprocess("robot", "--lcm-url", private_url(), "--handshake-timeout", "0.5", "--telemetry", telemetry,
                          timeout=120)
    assert proc.returncode == EXIT_NO_PEER, proc.stderr
    assert_one_line(proc.stderr, "no valid command answered", "0.5 s", "nothing arrived on PANDA_COMMAND",
                    "is the controller running", "nothing written")
    assert list(tmp_path.iterdir()) == []


def test_the_robot_whose_arm_diverges_exits_3_and_keeps_its_telemetry(tmp_path):
    scenario = tmp_path / "twitchy.yaml"
    scenario.write_text(TWITCHY)
    telemetry = tmp_path / "deep" / "robot.npz"  # its folder is made
    proc = run_subprocess("robot", "--scenario", scenario, "--lcm-url", private_url(), "--no-wait",
                          "--no-brake-gravity", "--telemetry", telemetry, timeout=120)
    assert proc.returncode == EXIT_DIVERGED, proc.stderr
    assert_one_line(proc.stderr, "DIVERGED at t = ", "max_joint_speed", str(telemetry), prefix="DIVERGED")
    with np.load(telemetry) as data:
        report = json.loads(str(data["report"]))
        assert data["log_t"].size > 0 and data["updates"].shape[1] == 5
    assert report["mode"] == "diverged" and "diverged" in report["diverged"]
    assert json.loads(proc.stdout) == report
    assert sorted(p.name for p in telemetry.parent.iterdir()) == ["robot.npz"]  # no temporary left


def _wait_for_status(url, channel, proc, timeout=120):
    """Returns once a message on ``channel`` arrives (the robot is up)."""
    from pydrake.lcm import DrakeLcm
    lcm = DrakeLcm(url)
    got = []
    lcm.Subscribe(channel, lambda data: got.append(1))
    wait_for(lambda: lcm.HandleSubscriptions(50) >= 0 and bool(got), proc, timeout=timeout,
             what=f"a message on {channel}")


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_the_robot_stopped_by_a_signal_writes_its_telemetry_and_exits_130(tmp_path, sig):
    telemetry = tmp_path / "robot.npz"
    url = private_url()
    proc = start_subprocess("robot", "--lcm-url", url, "--no-wait", "--duration", "60", "--report-period", "0.2",
                            "--telemetry", telemetry, logs=tmp_path / "logs")
    try:
        _wait_for_status(url, "PANDA_STATUS", proc)
        time.sleep(0.5)
    finally:
        code = interrupt(proc, sig, timeout=30)
    err = (tmp_path / "logs" / "stderr").read_text()
    assert code == EXIT_INTERRUPTED, err
    line = assert_one_line(err, f"interrupted ({sig.name}) at t = ", "stopped cleanly", str(telemetry),
                           prefix="interrupted")
    with np.load(telemetry) as data:
        report = json.loads(str(data["report"]))
    assert 0 < report["time"] < 60 and f"{report['time']:.3f}" in line


def test_the_robot_stopped_while_waiting_for_the_controller_exits_130_and_writes_nothing(tmp_path):
    url = private_url()
    proc = start_subprocess("robot", "--lcm-url", url, "--telemetry", tmp_path / "robot.npz", logs=tmp_path / "logs")
    try:
        _wait_for_status(url, "PANDA_STATUS", proc)  # the first status, republished while it waits
    finally:
        code = interrupt(proc, signal.SIGTERM, timeout=30)
    err = (tmp_path / "logs" / "stderr").read_text()
    assert code == EXIT_INTERRUPTED, err
    assert_one_line(err, "interrupted (SIGTERM) before the clock started", "nothing written", prefix="interrupted")
    assert not (tmp_path / "robot.npz").exists()


def test_the_controller_without_a_robot_exits_5(tmp_path):
    proc = run_subprocess("controller", "--lcm-url", private_url(), "--start-timeout", "0.5", "--telemetry",
                          tmp_path / "c.npz", timeout=180)
    assert proc.returncode == EXIT_NO_PEER, proc.stderr
    assert_one_line(proc.stderr, "no status on PANDA_STATUS within --start-timeout 0.5 s",
                    "nothing arrived on PANDA_STATUS or PANDA_MEASURED_POSE", "is the robot running")
    first, second = proc.stdout.splitlines()[:2]
    assert first.startswith("controller: the paper's controller runs at the loop's 1000 Hz") and "rate-aware" in first
    assert second.startswith("controller: ready")


def test_the_controller_refusing_a_status_of_another_arm_exits_2(tmp_path):
    from pydrake.lcm import DrakeLcm

    from drake_anc.hardware import messages as msg
    url = private_url()
    checkpoint = tmp_path / "ck.npz"
    proc = start_subprocess("controller", "--lcm-url", url, "--checkpoint", checkpoint, "--telemetry",
                            tmp_path / "c.npz", logs=tmp_path / "logs")
    lcm = DrakeLcm(url)
    try:  # a three-joint arm's status and pose, until the controller has seen one
        deadline = time.monotonic() + 120
        while proc.poll() is None and time.monotonic() < deadline:
            lcm.Publish("PANDA_STATUS", msg.encode_status(0, np.zeros(3), np.zeros(3)))
            lcm.Publish("PANDA_MEASURED_POSE", msg.encode_pose(0, [0, 0, 0, 1, 0, 0, 0]))
            time.sleep(0.05)
    finally:
        code = interrupt(proc, signal.SIGKILL, timeout=10)
    err = (tmp_path / "logs" / "stderr").read_text()
    assert code == EXIT_BAD_INPUT, err
    assert_one_line(err, "refused to start", "3 joints", "nothing written")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["logs"]


def test_the_controller_stopped_by_a_signal_exits_130(tmp_path):
    proc = start_subprocess("controller", "--lcm-url", private_url(), "--telemetry", tmp_path / "c.npz",
                            logs=tmp_path / "logs")
    try:
        wait_for(lambda: "ready" in (tmp_path / "logs" / "stdout").read_text(), proc, timeout=120,
                 what="the controller to be ready")
    finally:
        code = interrupt(proc, signal.SIGTERM, timeout=30)
    err = (tmp_path / "logs" / "stderr").read_text()
    assert code == EXIT_INTERRUPTED, err
    assert_one_line(err, "interrupted (SIGTERM) after 0 updates", "stopped cleanly", "telemetry written",
                    prefix="interrupted")
    with np.load(tmp_path / "c.npz") as data:
        assert data["updates"].shape == (0, 6)


# ================================================================ a side whose other side dies

def _last_line_after_warnings(stderr):
    """The robot's one line, after its braking warnings (the only others)."""
    lines = problem_lines(stderr)
    assert "Traceback" not in stderr, stderr
    assert lines and all(line.startswith("warning: robot: t = ") for line in lines[:-1]), stderr
    return lines[-1]


def _wait_and_kill(victim, survivor, checkpoint, timeout=120):
    """Once the controller has written a checkpoint (the loop runs), SIGKILL ``victim``."""
    try:
        wait_for(checkpoint.exists, survivor, timeout=timeout, what="the controller's first checkpoint")
        time.sleep(0.3)
    finally:
        interrupt(victim, signal.SIGKILL, timeout=10)


def test_a_robot_that_never_had_a_controller_exits_6(capsys, tmp_path):
    """``--no-wait`` and nobody answering: 0.6 s braked, in this process."""
    telemetry = tmp_path / "robot.npz"
    code, out, err = run_main(capsys, "robot", "--lcm-url", private_url(), "--no-wait", "--duration", "0.6",
                              "--telemetry", telemetry)
    assert code == EXIT_PEER_LOST, err
    assert_one_line(err, "no controller answered in the 0.600 s of the run: the arm braked throughout",
                    f"telemetry written to {telemetry}")
    assert json.loads(out)["controller_lost"] in err and telemetry.exists()


@pytest.mark.slow
def test_a_robot_whose_controller_dies_exits_6_and_keeps_its_telemetry(tmp_path):
    """About 5 s.  It used to exit 0, its arm braked for most of the run."""
    url, ck, telemetry = private_url(), tmp_path / "ck.npz", tmp_path / "robot.npz"
    robot = start_subprocess("robot", "--lcm-url", url, "--duration", "2", "--telemetry", telemetry,
                             logs=tmp_path / "robot")
    controller = start_subprocess("controller", "--lcm-url", url, "--checkpoint", ck, "--checkpoint-every", "100",
                                  logs=tmp_path / "controller")
    try:
        _wait_and_kill(controller, robot, ck)
        code = robot.wait(timeout=120)
    finally:
        interrupt(robot, signal.SIGKILL, timeout=10)
    err = (tmp_path / "robot" / "stderr").read_text()
    assert code == EXIT_PEER_LOST, err
    line = _last_line_after_warnings(err)
    assert line.startswith("error: the controller stopped answering at t = ") and str(telemetry) in line, line
    with np.load(telemetry) as data:
        report = json.loads(str(data["report"]))
    assert report["mode"] == "braking" and report["controller_lost"] in line
    stopped = float(line.split("at t = ")[1].split(" s")[0])
    assert 0.1 <= stopped < 1.5 and report["counters"]["applied"] >= 100


@pytest.mark.slow
def test_a_controller_whose_robot_dies_exits_6_and_keeps_its_checkpoint(tmp_path):
    """About 5 s.  It used to exit 0, with no warning, after --idle-exit."""
    url, ck, telemetry = private_url(), tmp_path / "ck.npz", tmp_path / "c.npz"
    robot = start_subprocess("robot", "--lcm-url", url, "--duration", "60", logs=tmp_path / "robot")
    controller = start_subprocess("controller", "--lcm-url", url, "--checkpoint", ck, "--checkpoint-every", "100",
                                  "--idle-exit", "0.5", "--telemetry", telemetry, logs=tmp_path / "controller")
    try:
        _wait_and_kill(robot, controller, ck)
        killed = time.monotonic()
        code = controller.wait(timeout=60)
        waited = time.monotonic() - killed
    finally:
        interrupt(controller, signal.SIGKILL, timeout=10)
    err = (tmp_path / "controller" / "stderr").read_text()
    assert code == EXIT_PEER_LOST, err
    assert_one_line(err, "the robot went silent: no status for 0.5 s after the one of t = ", "did not end its run",
                    f"checkpoint written to {ck}", f"telemetry written to {telemetry}")
    assert 0.5 <= waited < 30  # the idle exit after the last status (and the process's own exit)
    with np.load(telemetry) as data:
        report = json.loads(str(data["report"]))
        assert data["updates"].shape[0] == report["counts"]["updates"] >= 100
    assert report["robot_ended"] is None and "did not end its run" in report["robot_lost"]


@pytest.mark.slow
def test_a_robot_at_half_the_controllers_rate_stops_the_controller_and_the_robot_says_it_lost_it(tmp_path):
    """About 5 s.  Both sides used to exit 0, half the statuses counted as
    missed and the loop held at the robot's rate."""
    url = private_url()
    robot = start_subprocess("robot", "--lcm-url", url, "--rate", "500", "--duration", "1.5", logs=tmp_path / "robot")
    controller = start_subprocess("controller", "--lcm-url", url, logs=tmp_path / "controller")
    try:
        codes = {"controller": controller.wait(timeout=120), "robot": robot.wait(timeout=120)}
    finally:
        for p in (robot, controller):
            interrupt(p, signal.SIGKILL, timeout=10)
    err = {name: (tmp_path / name / "stderr").read_text() for name in codes}
    assert codes == {"controller": EXIT_BAD_INPUT, "robot": EXIT_PEER_LOST}, err
    assert_one_line(err["controller"], "the controller stopped: the statuses come every 2 periods",
                    "the robot runs at 500 Hz, the controller at 1000 Hz", "same --rate")
    line = _last_line_after_warnings(err["robot"])
    assert line.startswith("error: the controller stopped answering at t = "), line
    # The controller answers five statuses before it refuses; the robot
    # counts an answer only if it comes in time, so on a loaded machine its
    # last valid one can be any of those (2 ms and 24 ms both seen on a 2-core
    # CI runner).  A controller that held on would answer to the run's end.
    stopped = float(line.split("at t = ")[1].split(" s")[0])
    silent = float(line.split("for the last ")[1].split(" s")[0])
    assert 0.0 <= stopped <= 0.5, line
    assert silent >= 1.0, line


def test_lcm_measure_says_which_side_failed_first():
    def sides(r, c, robot_line="", controller_line="", stopped=False):
        return {"robot": {"exit_code": r, "last_line": robot_line, "stopped": stopped},
                "controller": {"exit_code": c, "last_line": controller_line, "stopped": False}}

    from drake_anc.cli.lcm_measure import side_failure
    code, line = side_failure(sides(EXIT_INTERNAL, EXIT_PEER_LOST, "error: internal error, KeyError: 'x'",
                                    "error: the robot went silent: ..."))
    assert code == EXIT_INTERNAL and line.startswith("the robot side failed (exit 1): internal error, KeyError")
    assert "the controller side lost it (exit 6)" in line
    code, line = side_failure(sides(EXIT_PEER_LOST, EXIT_OK, "error: the controller stopped answering at t = 1 s"))
    assert (code, line) == (EXIT_INTERNAL,
                            "the robot side failed (exit 6): the controller stopped answering at t = 1 s")
    code, line = side_failure(sides(EXIT_INTERRUPTED, EXIT_BAD_INPUT, "", "error: the controller stopped: x",
                                    stopped=True))
    assert code == EXIT_INTERNAL and line == ("the controller side failed (exit 2): the controller stopped: x; the "
                                              "robot side was stopped (exit 130)")


# ================================================================ lcm_measure

def _no_leftovers(parent, name):
    return [p.name for p in parent.iterdir() if p.name.startswith(f".{name}.incomplete")]


@pytest.mark.slow
def test_measure_writes_its_report_with_the_floor_and_refuses_to_overwrite_it(tmp_path):
    """About 15 s: a 1 s floor (and 0.5 s of its busy-poll variant), 1 s of loop at 500 Hz, the in-diagram run."""
    out = tmp_path / "measured"
    proc = run_subprocess("lcm_measure", "--rate", "500", "--duration", "1", "--floor-seconds", "1", "--transient",
                          "0.5", "--out", out, timeout=300)
    assert proc.returncode == EXIT_OK, proc.stderr
    assert problem_lines(proc.stderr) == [], proc.stderr
    names = {p.name for p in out.iterdir()}
    assert {"report.json", "report.md", "timing.png", "robot.npz", "controller.npz", "floor.npz",
            "scenario.yaml"} <= names
    assert (out / "timing.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    report = json.loads((out / "report.json").read_text())
    assert report["failed"] is None and report["reporting_errors"] == []
    floor = report["floor"]
    for variant in ("sleeping", "busy_poll"):
        f = floor[variant]
        assert f["received"] > 0 and f["loss"] == pytest.approx(f["lost"] / f["sent"])  # loss: load-dependent
        assert 0 < f["one_way"]["p50"] <= f["one_way"]["p99"] <= f["one_way"]["max"] < 1.0
    assert floor["sleeping"]["sent"] == 500 and floor["busy_poll"]["sent"] == 250
    from drake_anc.hardware.messages import status_size
    assert floor["bytes"] == status_size(6)
    timing = report["timing"]
    assert timing["robot_updates"] == 500 and timing["latency_publish_to_controller"]["count"] > 0
    for name in ("latency_publish_to_controller", "latency_publish_to_command_sent"):
        for variant in ("sleeping", "busy_poll"):
            expected = timing[name]["p99"] / floor[variant]["one_way"]["p99"]
            assert report["ratio_to_floor_p99"][name][variant] == pytest.approx(expected)
    assert report["tracking"]["max_p_minus_p_diagram"] is not None
    machine = report["machine"]
    assert machine["cpu_count"] == os.cpu_count() and machine["drake"] and machine["python"]
    assert len(report["load_average_start"]) == 3 and len(report["load_average_end"]) == 3
    md = (out / "report.md").read_text()
    for words in ("| **floor**: bare LCM one way, HandleSubscriptions(20 ms) |", "busy poll", "x the floor's",
                  "missed deadlines", "brake events", "controller CPU per update", "controller overruns",
                  "status interval jitter", "Tracking against the in-diagram run", "load average", "Drake"):
        assert words in md, words
    assert _no_leftovers(tmp_path, "measured") == []
    # The same --out again, without --force: refused, nothing changed.
    before = tree(tmp_path)
    proc = run_subprocess("lcm_measure", "--rate", "500", "--duration", "1", "--out", out, timeout=120)
    assert proc.returncode == EXIT_BAD_INPUT
    assert_one_line(proc.stderr, "--out", "already exists", "--force")
    assert tree(tmp_path) == before


@pytest.mark.slow
def test_measure_against_a_baseline_checkout_runs_its_controller_first_and_gives_the_ratio(tmp_path):
    """About 15 s: the baseline is a copy of this checkout's package (so
    that its controller, imported from the copy first, is seen to run from
    it: a marker module there); 1 s of loop at 500 Hz each."""
    import shutil
    base = tmp_path / "base"
    shutil.copytree(REPO / "drake_anc", base / "drake_anc", ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copytree(REPO / "models", base / "models")
    (base / "drake_anc" / "cli" / "controller.py").write_text(
        (REPO / "drake_anc" / "cli" / "controller.py").read_text()
        + "\nprint('controller: from the baseline', __file__, file=sys.stderr)\n")
    out = tmp_path / "measured"
    proc = run_subprocess("lcm_measure", "--rate", "500", "--duration", "1", "--floor-seconds", "0",
                          "--no-tracking", "--baseline-checkout", base, "--out", out, timeout=300)
    assert proc.returncode == EXIT_OK, proc.stderr
    report = json.loads((out / "report.json").read_text())
    b = report["baseline"]
    assert b["checkout"] == str(base.resolve()) and "failed" not in b, b
    assert b["timing"]["robot_updates"] == 500 and b["timing"]["controller_cpu_per_update"]["count"] > 400
    assert str(base / "drake_anc" / "cli" / "controller.py") in (out / "baseline" / "controller.log").read_text()
    assert "from the baseline" not in (out / "controller.log").read_text()  # the loop's own is this checkout's
    md = (out / "report.md").read_text()
    assert "## Against the baseline checkout" in md and "| controller CPU per update |" in md
    cpu = [line for line in md.splitlines() if line.startswith("| controller CPU per update |") and "/" in line][-1]
    mine, theirs = report["timing"]["controller_cpu_per_update"]["p50"], b["timing"]["controller_cpu_per_update"]["p50"]
    assert cpu.endswith(f"| {mine / theirs:.2f} |")


@pytest.mark.slow
def test_measure_with_a_diverging_arm_exits_3_and_publishes_the_telemetry(tmp_path):
    """About 10 s."""
    scenario = tmp_path / "twitchy.yaml"
    scenario.write_text(TWITCHY)
    out = tmp_path / "measured"
    proc = run_subprocess("lcm_measure", "--scenario", scenario, "--rate", "500", "--duration", "1",
                          "--floor-seconds", "0", "--no-tracking", "--out", out, timeout=300)
    assert proc.returncode == EXIT_DIVERGED, proc.stderr
    assert_one_line(proc.stderr, "the robot side's simulated arm diverged at t = ", str(out), prefix="DIVERGED")
    assert ".incomplete" not in proc.stderr
    report = json.loads((out / "report.json").read_text())
    assert "diverged" in report["failed"] and report["sides"]["robot"]["exit_code"] == EXIT_DIVERGED
    assert "floor" not in report and "--floor-seconds 0" in report["floor_skipped"]
    with np.load(out / "robot.npz") as data:
        assert json.loads(str(data["report"]))["mode"] == "diverged"
    assert (out / "report.md").read_text().count("**Failed**") == 1
    assert _no_leftovers(tmp_path, "measured") == []


@pytest.mark.slow
def test_measure_with_a_failing_controller_says_so_and_keeps_what_was_written(tmp_path):
    """About 10 s: the controller refuses its checkpoint; the robot, waiting for it, is stopped."""
    bad = tmp_path / "ck.npz"
    bad.write_bytes(b"torn")
    out = tmp_path / "measured"
    proc = run_subprocess("lcm_measure", "--rate", "500", "--duration", "1", "--floor-seconds", "0",
                          "--controller-arg", f"--checkpoint {bad}", "--out", out, timeout=300)
    assert proc.returncode == EXIT_INTERNAL, proc.stderr
    assert_one_line(proc.stderr, "the controller side failed (exit 2)", "not a readable checkpoint",
                    "the robot side was stopped (exit 130)", str(out))
    report = json.loads((out / "report.json").read_text())
    assert report["sides"]["controller"]["exit_code"] == EXIT_BAD_INPUT
    assert report["timing"] is None and any("timing" in e for e in report["reporting_errors"])
    assert {"robot.log", "controller.log", "report.md", "scenario.yaml"} <= {p.name for p in out.iterdir()}
    assert bad.read_bytes() == b"torn"


@pytest.mark.slow
def test_measure_interrupted_writes_nothing_and_leaves_no_process(tmp_path):
    """About 10 s."""
    out = tmp_path / "measured"
    proc = start_subprocess("lcm_measure", "--rate", "500", "--duration", "60", "--floor-seconds", "0", "--out", out,
                            logs=tmp_path / "logs")
    try:
        wait_for(lambda: any(p.name.startswith(".measured.incomplete") and (p / "robot.log").exists()
                             for p in tmp_path.iterdir()), proc, timeout=60, what="the sides to start")
        time.sleep(3)
        sides = children(proc.pid)
        assert len(sides) == 2
    finally:
        code = interrupt(proc, signal.SIGTERM, timeout=60)
    err = (tmp_path / "logs" / "stderr").read_text()
    assert code == EXIT_INTERRUPTED, err
    assert_one_line(err, "interrupted: nothing written", prefix="interrupted")
    assert not out.exists() and _no_leftovers(tmp_path, "measured") == []
    assert not any(alive(pid) for pid in sides)


# ================================================================ documented

def test_every_option_and_exit_code_of_the_hardware_apps_is_documented():
    """docs/hardware.md names every option of the hardware apps (the answer floor's stand-in too) and their exit codes."""
    from drake_anc.cli import answer_floor, controller, lcm_measure, robot
    text = (REPO / "docs" / "hardware.md").read_text()
    for name, module in (("robot", robot), ("controller", controller), ("lcm_measure", lcm_measure),
                         ("answer_floor", answer_floor)):
        for action in module.parser()._actions:
            for flag in action.option_strings:
                if flag.startswith("--") and flag != "--help":
                    assert f"`{flag}" in text, (name, flag)
    for code in (EXIT_OK, EXIT_INTERNAL, EXIT_BAD_INPUT, EXIT_DIVERGED, EXIT_NO_PEER, EXIT_PEER_LOST, EXIT_INTERRUPTED):
        assert f"\n| {code} |" in text, code
    apps = (REPO / "docs" / "apps.md").read_text()
    assert f"\n| {EXIT_NO_PEER} |" in apps and f"\n| {EXIT_PEER_LOST} |" in apps


# ================================================================ two processes over UDP

RATE_1KHZ = "controller: !AdaptiveNn {sample_rate_hz: 1000, rate_aware_robust_term: true}\n"


def _start(app, args, log):
    code = f"import sys; from drake_anc.cli.{app} import main; sys.exit(main({args!r}))"
    return subprocess.Popen([sys.executable, "-c", code], stdout=log, stderr=subprocess.STDOUT,
                            env=dict(os.environ))


def test_two_processes_over_udp_kill_brake_and_resume(tmp_path):
    """Robot and controller as processes on udpm:// (ttl=0, a random port):
    the loop runs, SIGKILL of the controller makes the robot brake within the
    timeout plus one period, a restarted controller resumes from its
    checkpoint.  About 15 s of wall time.  Real time on a shared machine:
    stalls longer than the timeout brake the arm too (counted, and checked
    the same way); the assertions hold through them."""
    path = tmp_path / "scenario.yaml"
    path.write_text("duration: 8.0\nlog_period: 0.001\n" + RATE_1KHZ)
    url = f"udpm://239.255.76.67:{random.randint(20000, 30000)}?ttl=0"
    common = ["--scenario", str(path), "--lcm-url", url, "--channel-prefix", f"TEST{os.getpid()}"]
    ck = tmp_path / "ck.npz"
    logs = {name: open(tmp_path / f"{name}.log", "w+") for name in ("robot", "c1", "c2")}
    robot = _start("robot", common + ["--telemetry", str(tmp_path / "robot.npz"), "-v"], logs["robot"])
    c1 = _start("controller", common + ["--checkpoint", str(ck), "--checkpoint-every", "100"], logs["c1"])
    c2 = None
    try:
        deadline = time.monotonic() + 60
        while not ck.exists() and time.monotonic() < deadline:
            time.sleep(0.05)
        assert ck.exists(), (tmp_path / "c1.log").read_text()
        time.sleep(1.0)
        c1.kill()
        c1.wait()
        time.sleep(0.3)
        c2 = _start("controller", common + ["--checkpoint", str(ck), "--checkpoint-every", "100",
                                                 "--idle-exit", "1"], logs["c2"])
        assert robot.wait(timeout=60) == 0, (tmp_path / "robot.log").read_text()
        assert c2.wait(timeout=30) == 0, (tmp_path / "c2.log").read_text()
    finally:
        for p in (robot, c1, c2):
            if p is not None and p.poll() is None:
                p.kill()
                p.wait()
        for f in logs.values():
            f.close()
    c2_log = (tmp_path / "c2.log").read_text()
    assert "resuming" in c2_log
    with np.load(tmp_path / "robot.npz") as npz:
        data = {k: npz[k] for k in npz.files}
    report = json.loads(str(data["report"]))
    c = report["counters"]
    assert c["brake_events"] >= 1
    garbage = [r for r in msg.REJECT_REASONS if r != "over_limit"]
    assert all(c[r] == 0 for r in garbage), {r: c[r] for r in msg.REJECT_REASONS if c[r]}
    # A command beyond 20 times the effort limits is refused (the last valid
    # one held, then the brake): in 17 of 18 runs at load 1.5 to 5 none (the
    # largest applied 8.8 times, in a brake's recovery), in one at load 5,
    # with over 300 brakes, 2.
    assert c["over_limit"] <= 0.01 * c["received"]
    updates = data["updates"]
    period_us, timeout_us = 1e3, report["timeout"] * 1e6
    # Every brake (the kill's; on a loaded machine, also stalls longer than
    # the timeout) starts within the timeout plus one period of the last command.
    mode = updates[:, 3]
    starts = np.flatnonzero((mode[1:] == BRAKING) & (mode[:-1] != BRAKING)) + 1
    assert len(starts) == c["brake_events"]
    for first in starts:
        # (+ 1 us: a stamp is the truncated microsecond, 4110999 for 4.111 s)
        assert timeout_us < updates[first, 0] - updates[first - 1, 4] <= timeout_us + period_us + 1
    ends = [first + np.argmax(mode[first:] != BRAKING) for first in starts]
    assert max(updates[e, 0] - updates[b, 0] for b, e in zip(starts, ends)) > 1e6  # the kill: over a second
    running = updates[:, 3] == RUNNING
    assert np.all(updates[running, 0] - updates[running, 4] <= timeout_us)
    assert np.all(np.isfinite(data["log_applied_torque"]))
    # Tracking after the restart: no transient of the first one's size.
    t, p = data["log_t"], data["log_measured_pose"][:, :3]
    s = load_scenario(path)
    from drake_anc.controller.trajectory import trajectory_from_config
    resolved = resolve(s)
    traj = trajectory_from_config(resolved.scenario.trajectory, start_pose=resolved.X_WE_start)
    context = traj.CreateDefaultContext()
    ep = []
    for ti, pi in zip(t, p):
        context.SetTime(ti)
        ep.append(np.linalg.norm(traj.GetOutputPort("reference").Eval(context)[:3] - pi))
    ep = np.array(ep)
    # The kill's braking is the longest episode; the restart ends it.
    longest = max(zip(starts, ends), key=lambda be: updates[be[1], 0] - updates[be[0], 0])
    resumed_at = updates[longest[1], 0] * 1e-6
    after = updates[longest[1]:]
    # The restarted controller drives the arm: 0.97 of the steps after the
    # restart with the load average at 1.5; stalls past the 5 ms timeout
    # brake the arm too, and with it at 4.4 and 6.2 (other jobs on the two
    # cores) two runs gave 0.79 and 0.57 (0 with no controller).
    assert np.mean(after[:, 3] == RUNNING) > 0.5
    first_transient = ep[t < 1.0].max()
    assert first_transient > 0.05
    # A controller that started afresh would repeat the transient (a ratio
    # about 1); a resumed one stays well below it.  Stalls past the timeout
    # brake the arm on a loaded machine and add their own error: 0.26 with
    # six other jobs sharing the two cores (load average about 4), so half.
    assert ep[t > resumed_at].max() < 0.5 * first_transient


def test_freeze_heap_leaves_the_objects_made_so_far_out_of_the_collectors_reach():
    """The real-time apps' last step before their loop (``cli.hardware.freeze_heap``)."""
    import gc

    from drake_anc.cli.hardware import freeze_heap
    before, full = gc.get_freeze_count(), gc.get_stats()[2]["collections"]
    try:
        freeze_heap()
        assert gc.get_freeze_count() > max(before, 1000)
        assert gc.get_stats()[2]["collections"] == full + 1  # a full collection first: no garbage frozen
    finally:
        gc.unfreeze()
