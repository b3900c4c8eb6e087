"""The apps on drake-franka-driver's protocol: ``apps/controller.py
--driver franka``'s refusals, and ``apps/robot.py --driver franka`` with
``apps/controller.py --driver franka`` as two processes over UDP, a
stand-in motion capture in this process."""

import json
import os
import random
import subprocess
import sys
import threading
import time

import pytest
from pydrake.lcm import DrakeLcm

from app_support import REPO, app_command, assert_one_line, run_here
from franka_support import StandInMocap, StdoutLines, check_robot_outcome, panda_mocap

from drake_anc.cli.common import EXIT_BAD_INPUT, EXIT_PEER_LOST
from drake_anc.scenario import load_scenario

#: The real-time process tests run on one pytest-xdist worker, one after the other
#: (``--dist loadgroup``): two of them at once overload two cores.
pytestmark = pytest.mark.xdist_group("realtime")

SKEW_PPM = 1000.0


@pytest.fixture(scope="module")
def scenario():
    return load_scenario(data=panda_mocap(2.0))


def test_the_app_refuses_what_the_franka_protocol_cannot_run(capsys, tmp_path):
    url = f"udpm://239.255.76.67:{random.randint(20000, 30000)}?ttl=0"
    six = tmp_path / "puma_mocap.yaml"
    six.write_text("robot: {sensor: {rate_hz: 120.0}}\n")
    panda = tmp_path / "panda_mocap.yaml"
    panda.write_text(panda_mocap(2.0))
    cases = [(["--pose-timeout", "0.1"], ["--pose-timeout is an option of --driver franka"]),
             (["--driver", "franka", "--rate", "2000", "--scenario", panda], ["1000 Hz", "--rate 2000"]),
             (["--driver", "franka", "--lcm-url", url], ["no robot.sensor"]),  # Section V has none
             (["--driver", "franka", "--lcm-url", url, "--scenario", six], ["drives 7 joints", "has 6"])]
    for argv, words in cases:
        code, out, err = run_here(capsys, "controller", *argv)
        assert code == EXIT_BAD_INPUT, (argv, err)
        assert_one_line(err, *words)


@pytest.mark.slow
def test_two_processes_over_udp_with_a_stand_in_motion_capture(tmp_path, scenario):
    """``apps/robot.py --driver franka`` (the Panda, 2 s in real time) and
    ``apps/controller.py --driver franka`` as processes on a private UDP
    URL, a stand-in motion capture (1000 ppm fast) in this process: the
    controller answers (no refusal, nothing clipped, never a command the
    driver refuses or one beyond a joint's limit) and ends with the robot's
    silence (exit 6, after its --idle-exit: 2 s here, not the default 0.5,
    since the simulated arm's process stalls on this machine).  The robot's
    exit is one of :data:`~franka_support.ROBOT_EXITS`: on this shared machine
    (load 6 to 10 on 2 cores) the simulated arm ran 2 to 3 s in 9 to 24 s of
    wall time, every tick late and caught up in bursts faster than real time,
    so most statuses were missed (measured: 69 to 2197 updates, 6 to 105
    commands expired, 0 to 1972 ticks answering the previous status) and the
    loop, its answers many of the arm's ticks late, ended twice in a velocity
    reflex and once lost its controller at the end, in about 15 runs."""
    path = tmp_path / "scenario.yaml"
    path.write_text(panda_mocap(2.0))
    url = f"udpm://239.255.76.67:{random.randint(20000, 30000)}?ttl=0"
    prefix = f"H10F{os.getpid()}"
    common = ["--scenario", path, "--lcm-url", url, "--channel-prefix", prefix]
    lcm = DrakeLcm(url)
    mocap = StandInMocap(scenario.robot.sensor, lcm, channel=f"{prefix}_MOCAP_POSE", skew_ppm=SKEW_PPM)
    mocap.subscribe(f"{prefix}_GROUND_TRUTH_POSE")
    stop = threading.Event()

    def pump():
        while not stop.is_set():
            lcm.HandleSubscriptions(10)
    thread = threading.Thread(target=pump, daemon=True)
    thread.start()
    logs = {name: open(tmp_path / f"{name}.log", "w+") for name in ("robot", "controller")}
    controller = subprocess.Popen(app_command("controller", "--driver", "franka", "--idle-exit", "2", *common),
                                  cwd=REPO, stdout=subprocess.PIPE, stderr=logs["controller"], text=True,
                                  stdin=subprocess.DEVNULL)
    robot = None
    controller_lines = StdoutLines(controller)
    try:
        controller_lines.wait_for("controller: ready")  # its diagram built and warmed up: it listens
        deadline = time.monotonic() + 120
        robot = subprocess.Popen(app_command("robot", "--driver", "franka", "--duration", "2", *common),
                                 cwd=REPO, stdout=subprocess.PIPE, stderr=logs["robot"], text=True,
                                 stdin=subprocess.DEVNULL)
        robot_out, _ = robot.communicate(timeout=max(1.0, deadline - time.monotonic()))
        ended = time.monotonic()
        controller.wait(timeout=30)
        controller_out = controller_lines.text()
        silent_for = time.monotonic() - ended
        for f in logs.values():
            f.seek(0)
        robot_err, controller_err = (logs[n].read() for n in ("robot", "controller"))
    finally:
        stop.set()
        for proc in (robot, controller):
            if proc is not None and proc.poll() is None:
                proc.kill()
                proc.wait(timeout=30)
        thread.join(timeout=5)
        for f in logs.values():
            f.close()
    assert controller.returncode == EXIT_PEER_LOST, controller_err
    assert "control is over" in controller_err and silent_for < 20
    r = json.loads(robot_out)
    c = json.loads(controller_out.strip().splitlines()[-1])
    counts = r["counters"]
    print(f"\nrobot: {counts}, success rate {r['success_rate']:.2f}, tracking {r['tracking']}, late "
          f"{r.get('ticks_late_over_period')}, lateness max {r.get('tick_lateness_max')}\n"
          f"controller: {c['counts']}, cpu {c.get('cpu')}, alignment {c['alignment']}\n"
          + "".join(line + "\n" for line in controller_err.splitlines() if "motion" in line), file=sys.stderr)
    check_robot_outcome(robot.returncode, r, robot_err + controller_err, 2000)
    assert c["driver"] == "franka" and c["refused"] is None and c["failed"] is None
    n = c["counts"]
    assert n["clipped_commands"] == 0
    if r["control_ended"] is None:  # (an early state reflex: a few updates, check_robot_outcome)
        assert n["updates"] > 50 and n["poses"] > 20
    else:
        assert n["updates"] >= 1 and n["poses"] >= 1
    if r["control_ended"] is None:
        assert n["updates"] + n["missed_status"] + n["status_before_pose"] >= 1800  # (some lost before the first)
    assert n["resumes"] <= n["rests"] <= n["resumes"] + 1  # a stalled motion capture rests the arm, and only that
    assert n["rest_updates"] < 0.5 * n["updates"]
    # (answering the previous status: 0 to 1972 ticks, measured under load; an early
    # state reflex leaves few: 19 commands by 0.7 s on CI)
    assert counts["received"] > (20 if r["control_ended"] is None else 0)
