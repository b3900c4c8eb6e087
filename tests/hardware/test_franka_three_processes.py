"""``apps/robot.py --driver franka``, ``apps/mocap.py`` (the motion capture,
its clock 1000 ppm fast and a day off) and ``apps/controller.py --driver
franka`` as three processes on a private UDP URL."""

import json
import os
import random
import signal
import subprocess
import sys
import time

import pytest

from app_support import REPO, app_command
from franka_support import StdoutLines, check_robot_outcome, panda_mocap

from drake_anc.cli.common import EXIT_INTERRUPTED, EXIT_OK, EXIT_PEER_LOST

#: The real-time process tests run on one pytest-xdist worker, one after the other
#: (``--dist loadgroup``): two of them at once overload two cores.
pytestmark = pytest.mark.xdist_group("realtime")


@pytest.mark.slow
def test_robot_motion_capture_and_controller_as_three_processes(tmp_path):
    """The controller takes its poses from the motion capture's process
    (stamped on its own skewed clock, aligned onto the arm's), answers
    (no reflex, no refusal, nothing clipped), and ends with the robot's
    silence (exit 6); the motion capture runs until stopped (SIGTERM: 130).
    Counts with wide margins: on this shared machine the simulated arm runs
    several times slower than real time (docs/hardware.md, "The controller on
    the Franka driver"), so that the motion capture's clock, real time, runs
    fast against the arm's by as much (measured: a "skew" of +2.1e6 ppm, the
    arm at a third of real time), which the alignment fits."""
    path = tmp_path / "scenario.yaml"
    path.write_text(panda_mocap(2.0))
    url = f"udpm://239.255.76.67:{random.randint(20000, 30000)}?ttl=0"
    common = ["--scenario", path, "--lcm-url", url, "--channel-prefix", f"H10M{os.getpid()}"]
    logs = {name: open(tmp_path / f"{name}.log", "w+") for name in ("robot", "mocap", "controller")}
    procs = {}

    def start(name, *argv):
        procs[name] = subprocess.Popen(app_command(name, *argv, *common), cwd=REPO, stdout=subprocess.PIPE,
                                       stderr=logs[name], text=True, stdin=subprocess.DEVNULL)
    try:
        start("controller", "--driver", "franka", "--idle-exit", "2")
        controller_lines = StdoutLines(procs["controller"])
        start("mocap", "--clock-skew", "1000", "--clock-offset", "86400")
        controller_lines.wait_for("controller: ready")  # its diagram built and warmed up: it listens
        time.sleep(1.0)  # the motion capture's imports
        start("robot", "--driver", "franka", "--duration", "2")
        robot_out, _ = procs["robot"].communicate(timeout=150)
        procs["controller"].wait(timeout=30)
        controller_out = controller_lines.text()
        procs["mocap"].send_signal(signal.SIGTERM)
        mocap_out, _ = procs["mocap"].communicate(timeout=30)
        for f in logs.values():
            f.seek(0)
        err = {name: f.read() for name, f in logs.items()}
    finally:
        for proc in procs.values():
            if proc.poll() is None:
                proc.kill()
                proc.wait(timeout=30)
        for f in logs.values():
            f.close()
    assert procs["controller"].returncode == EXIT_PEER_LOST, err["controller"]
    assert procs["mocap"].returncode in (EXIT_INTERRUPTED, EXIT_OK), err["mocap"]
    assert "control is over" in err["controller"]
    r = json.loads(robot_out)
    c = json.loads(controller_out.strip().splitlines()[-1])
    m = json.loads(mocap_out.strip().splitlines()[-1])
    n, counts = c["counts"], r["counters"]
    print(f"\nrobot: {counts}, success rate {r['success_rate']:.2f}, lateness max {r.get('tick_lateness_max')}\n"
          f"controller: {n}, alignment {c['alignment']}\nmocap: {m.get('counters')}\n"
          + "".join(line + "\n" for line in err["controller"].splitlines() if "motion" in line), file=sys.stderr)
    check_robot_outcome(procs["robot"].returncode, r, err["robot"] + err["controller"], 2000)
    assert c["driver"] == "franka" and c["refused"] is None and c["failed"] is None
    assert n["clipped_commands"] == 0 and n["bad_pose"] == 0
    if r["control_ended"] is None:  # (an early state reflex: a few updates, check_robot_outcome)
        assert n["updates"] > 50 and n["poses"] > 20
    else:
        assert n["updates"] >= 1 and n["poses"] >= 1
    assert n["resumes"] <= n["rests"] <= n["resumes"] + 1 and n["rest_updates"] < 0.5 * n["updates"]
    assert m["counters"]["published"] > (50 if r["control_ended"] is None else 0)


@pytest.mark.slow
def test_lcm_measure_runs_the_three_processes_under_the_franka_protocol(tmp_path):
    """``apps/lcm_measure.py --driver franka``: the controller started first
    and waited for, then the motion capture and the arm; the report has the
    driver's figures (its ticks, the answered share, how its loop ended) and
    the timing of every update, and the answer floor (the same arm with a
    stand-in that only holds the joints).  On this shared machine the loop may end in
    a reflex (exit 1, the folder published, the reflex said): the
    measurement, not the loop, is what is checked here."""
    scenario = tmp_path / "scenario.yaml"
    scenario.write_text(panda_mocap(2.0))
    out = tmp_path / "measured"
    proc = subprocess.run(app_command("lcm_measure", "--driver", "franka", "--scenario", scenario, "--duration", "2",
                                      "--floor-seconds", "0", "--answer-floor-seconds", "2", "--transient", "0.5",
                                      "--out", out),
                          cwd=REPO, capture_output=True, text=True, timeout=400, stdin=subprocess.DEVNULL)
    report = json.loads((out / "report.json").read_text())
    franka, floor_run = report["franka"], report["answer_floor"]
    assert report["driver"] == "franka" and report["sides"]["controller_ready"]
    if proc.returncode == EXIT_OK:
        assert report["failed"] is None and franka["control_ended"] is None and franka["ticks"] == 2000
        assert report["tracking"]["compared_samples"] > 100
    elif franka["control_ended"]:  # a reflex of the arm's state: said, the folder kept
        assert proc.returncode == 1 and franka["control_ended"]["reflex"], proc.stderr
        assert "the control loop ended" in report["failed"]
    else:  # the answer floor's arm, in catch-up bursts on a loaded machine as the loop's may be: said
        assert proc.returncode == 1 and "failed" in floor_run, proc.stderr
        assert "the answer floor failed" in report["failed"]
    if report.get("tracking"):  # the budget check: the same delays in the twin of the next budget
        check = report["budget_check"]
        assert report["delay_budget"] == 1 and check["delay_budget"] == 2 and check["ran_s"] > 0, check
        assert "## The same delays, another delay budget" in (out / "report.md").read_text()
    assert 0 < franka["answered_ticks"] <= franka["ticks"] and franka["expired"] >= 0
    assert floor_run["seconds"] == 2 and 0 < floor_run["answered_ticks"] <= floor_run["ticks"] <= 2000
    assert floor_run["cpu_per_answer_us"] > 0
    if "failed" not in floor_run:  # the stand-in only holds the joints: its arm runs its 2 s
        assert floor_run["ticks"] == 2000
    assert report["timing"]["controller_cpu_per_update"]["count"] > 0
    md = (out / "report.md").read_text()
    assert "## The Franka driver" in md and "ticks applying the answer to the previous tick's status" in md
    assert "**answer floor**" in md and (out / "answer_floor" / "robot.npz").exists()
    assert {"controller.log", "mocap.log", "robot.log", "robot.npz", "controller.npz"} <= {p.name for p in out.iterdir()}


@pytest.mark.parametrize("argv, words", [
    (("--rate", "500"), ("--rate", "1000 Hz", "500")),
    (("--scenario", "panda"), ("--scenario", "robot.sensor")),
])
def test_lcm_measure_under_the_franka_protocol_refuses_bad_input_before_anything_runs(tmp_path, argv, words):
    out = tmp_path / "measured"
    scenario = tmp_path / "scenario.yaml"
    scenario.write_text(panda_mocap(2.0))
    args = ["--driver", "franka", "--scenario", scenario, "--duration", "2", "--out", out, *argv]
    proc = subprocess.run(app_command("lcm_measure", *args), cwd=REPO, capture_output=True, text=True, timeout=120,
                          stdin=subprocess.DEVNULL)
    assert proc.returncode == 2, proc.stderr
    lines = [line for line in proc.stderr.splitlines() if not line.startswith("warning")]
    assert len(lines) == 1 and all(w in lines[0] for w in words), proc.stderr
    assert not out.exists() and list(tmp_path.iterdir()) == [scenario]
