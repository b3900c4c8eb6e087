"""The pieces of ``apps/lcm_measure.py`` (``drake_anc.cli.lcm_measure``;
docs/hardware.md, "Measured"): the two sides run as processes
(:func:`run_sides`), their telemetry analysed (:func:`analyse`: latency,
jitter, deadlines, CPU per update), the tracking against the in-diagram
sampled run (:func:`tracking`), ``timing.png`` (:func:`plot`), the machine
(:func:`machine`) and ``report.md`` (:func:`markdown`).  The transport
floor is :mod:`.floor`'s."""

from __future__ import annotations

import copy
import io
import json
import os
import platform
import random
import signal
import subprocess
import sys
import time
import warnings
from dataclasses import replace
from importlib import metadata
from pathlib import Path
from typing import Optional

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from pydrake.math import RigidTransform  # noqa: E402

from ..outputs.files import atomic_write_bytes  # noqa: E402
from ..outputs.metrics import error_stats, position_errors, scored_position, steady_window  # noqa: E402
from ..paths import PACKAGE  # noqa: E402
from ..resolution import resolve  # noqa: E402
from ..run import simulate  # noqa: E402
from ..station.command_replay import recorded_ages  # noqa: E402
from .floor import last_line, percentiles  # noqa: E402


def _load(path):
    with np.load(path) as f:
        return {k: f[k] for k in f.files}


def analyse(robot_npz, controller_npz, period):
    """The timing numbers (module docstring) from the two telemetry files."""
    r, c = _load(robot_npz), _load(controller_npz)
    robot_report = json.loads(str(r["report"]))
    controller_report = json.loads(str(c["report"]))
    status = r["status"]  # (utime, wall)
    first = {}
    for utime, wall in status:
        first.setdefault(int(utime), wall)
    applied = r["applied"]  # (utime, arrival, wall at the update)
    latency = [arrival - first[int(u)] for u, arrival, _ in applied if u > 0 and int(u) in first]
    upd = c["updates"].reshape(-1, 6)  # (utime, t_rx, t_tx, t_done, cpu, ep)
    one_way = [rx - first[int(u)] for u, rx, *_ in upd if u > 0 and int(u) in first]
    to_sent = [tx - first[int(u)] for u, _, tx, *_ in upd if u > 0 and int(u) in first]
    walls = np.array([first[u] for u in sorted(first) if u > 0])
    jitter = np.diff(walls) - period if walls.size > 1 else np.zeros(0)
    updates = r["updates"].reshape(-1, 5)
    out = {
        "rate_hz": 1.0 / period,
        "robot_updates": int(len(updates)),
        "latency_publish_to_arrival": percentiles(latency),
        "latency_publish_to_controller": percentiles(one_way),
        "latency_publish_to_command_sent": percentiles(to_sent),
        "controller_compute": percentiles(upd[:, 2] - upd[:, 1]),
        "controller_cpu_per_update": percentiles(upd[:, 4]),
        "status_interval_jitter": percentiles(np.abs(jitter)),
        "deadline_misses": robot_report["counters"].get("deadline_misses"),  # this package's robot side only
        "brake_events": robot_report["counters"].get("brake_events"),
        "robot_ticks_late_over_period": int(np.sum(updates[:, 2] > period)),
        "robot_tick_lateness": percentiles(updates[:, 2]),
        "controller_overruns": controller_report["counts"]["overruns"],
        "controller_missed_status": controller_report["counts"]["missed_status"],
        "controller_skipped_samples": controller_report["counts"].get("skipped_samples"),  # franka only
        "controller_frozen_updates": controller_report["counts"]["frozen_updates"],
        "robot": robot_report, "controller": controller_report,
    }
    return out, {"latency": np.array(latency), "one_way": np.array(one_way), "to_sent": np.array(to_sent),
                 "jitter": jitter}


def tracking(robot_npz, scenario, transient):
    """``|p - p_diagram|`` and the two ``|pd - p|`` after ``transient`` (over
    the whole run when it ends before, said so by ``whole_run``)."""
    r = _load(robot_npz)
    ref = simulate(resolve(scenario))
    t, p = r["log_t"], r["log_measured_pose"][:, :3]
    m = min(len(t), len(ref.logs["t"]))
    t, p = t[:m], p[:m]
    p_ref, pd = ref.logs["p"][:m], ref.logs["pd"][:m]
    return compare_tracking(t, p, p_ref, pd, transient, ref.diverged)


def compare_tracking(t, p, p_ref, pd, transient, diverged, **extra):
    """The figures of :func:`tracking` (and :func:`franka_tracking`) from the
    LCM run's ``p``, the in-diagram ``p_ref`` and the reference ``pd`` at the
    times ``t``, after ``transient`` (the whole run if it ends before)."""
    after = t >= transient
    whole = not np.any(after)
    if whole:
        after = np.ones_like(t, dtype=bool)
    dp, ep_lcm, ep_ref = (np.linalg.norm(p - p_ref, axis=1), np.linalg.norm(pd - p, axis=1),
                          np.linalg.norm(pd - p_ref, axis=1))
    some = bool(after.any())
    return {"transient": transient, "whole_run": bool(whole), "compared_samples": int(np.sum(after)), **extra,
            "in_diagram_diverged": bool(diverged),
            "max_p_minus_p_diagram": float(dp[after].max()) if some else None,
            "rms_p_minus_p_diagram": float(np.sqrt(np.mean(dp[after] ** 2))) if some else None,
            "max_tracking_error_lcm": float(ep_lcm[after].max()) if some else None,
            "max_tracking_error_diagram": float(ep_ref[after].max()) if some else None}, \
        (t, dp, ep_lcm, ep_ref)


def plot(path, series, traces, report, floor=None):
    """``timing.png`` (written atomically): the latency histograms with the
    floor's, the status interval's deviation, the tracking."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # an empty panel's complaints are not the user's
        _plot(path, series, traces, report, floor)


def _plot(path, series, traces, report, floor):
    fig, axes = plt.subplots(1, 3, figsize=(15, 4))
    us = 1e6
    series = series or {}
    floor = floor or {}
    everything = [v for v in list(series.values()) + list(floor.values()) if np.asarray(v).size]
    top = max([np.percentile(np.asarray(v) * us, 99.9) for v in everything] + [1.0])
    bins = np.linspace(0, top, 80)
    for values, label in ((series.get("latency"), "publish -> arrival at robot\n(to the tick unless the robot polls)"),
                          (series.get("one_way"), "publish -> controller receive"),
                          (series.get("to_sent"), "publish -> command sent"),
                          (floor.get("sleeping"), "floor: bare LCM one way,\nHandleSubscriptions(20 ms)"),
                          (floor.get("busy_poll"), "floor: bare LCM one way, busy poll")):
        if values is not None and np.asarray(values).size:
            axes[0].hist(np.asarray(values) * us, bins=bins, alpha=0.5, label=label, histtype="stepfilled")
    axes[0].set_xlabel("us")
    axes[0].set_yscale("log")
    axes[0].set_title(f"loop latency at {report.get('rate_hz', 0):g} Hz")
    if axes[0].get_legend_handles_labels()[0]:
        axes[0].legend(fontsize=7)
    if series.get("jitter") is not None and series["jitter"].size:
        axes[1].hist(series["jitter"] * us, bins=80)
        axes[1].set_yscale("log")
    axes[1].set_xlabel("us")
    axes[1].set_title("status interval - period")
    if traces is not None:
        t, dp, ep_lcm, ep_ref = traces
        axes[2].semilogy(t, np.maximum(dp, 1e-12), label="|p - p_diagram|")
        axes[2].semilogy(t, ep_lcm, label="|pd - p| over LCM")
        axes[2].semilogy(t, ep_ref, label="|pd - p| in-diagram", alpha=0.7)
        axes[2].set_xlabel("t (s)")
        axes[2].set_ylabel("m")
        axes[2].legend()
    else:  # no tracking
        axes[2].set_axis_off()
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=100)
    plt.close(fig)
    atomic_write_bytes(path, buffer.getvalue())


# ---------------------------------------------------------------- the processes

def private_url(port=None) -> str:
    """A multicast URL that stays on this machine (ttl=0), on a random port."""
    return f"udpm://239.255.76.67:{port or random.randint(20000, 30000)}?ttl=0"


def child_env(env=None) -> dict:
    """The environment of the processes started: this checkout first on the
    path (an editable install may point at another one)."""
    env = dict(os.environ if env is None else env)
    env["PYTHONPATH"] = os.pathsep.join([str(PACKAGE.parent)] + ([env["PYTHONPATH"]] if env.get("PYTHONPATH")
                                                                  else []))
    return env


def stop_processes(processes, grace=10.0):
    """SIGTERM to every process still running (a clean stop), SIGKILL after ``grace`` s."""
    for p in processes:
        if p.poll() is None:
            try:
                p.send_signal(signal.SIGTERM)
            except OSError:
                pass
    deadline = time.monotonic() + grace
    for p in processes:
        try:
            p.wait(timeout=max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def run_sides(programs, scenario_file, rate, duration, folder: Path, robot_args=(), controller_args=(), env=None,
              children=None, port=None, controller_scenario=None) -> dict:
    """Starts both sides, waits for both, and says how each ended:
    ``{"url", "robot": {"exit_code", "last_line", "stopped"}, "controller": {...}}``.

    ``programs``: ``{"robot": argv, "controller": argv}``, the command lines
    of the two apps before their arguments (``[python, "-m",
    "drake_anc.cli.robot"]``).  A controller that fails while the robot runs
    gets the robot stopped (SIGTERM: it stops cleanly and keeps its
    telemetry); a controller still running well after the robot has finished
    is stopped likewise (``stopped``).  ``children`` (a list) is given every
    process started.  ``controller_scenario``: the controller's ``--scenario``
    arguments when they differ from the robot's (``[]``: its built-in one;
    a baseline checkout reads the scenario as the user gave it)."""
    url = private_url(port)
    prefix = ["--lcm-url", url, "--channel-prefix", f"MEASURE{os.getpid()}"]
    common = ["--scenario", str(scenario_file), *prefix]
    controller_common = common if controller_scenario is None else [*controller_scenario, *prefix]
    robot_npz, controller_npz = folder / "robot.npz", folder / "controller.npz"
    started = [] if children is None else children
    env = child_env(env)

    def start(name, args):
        with open(folder / f"{name}.out", "w") as out, open(folder / f"{name}.log", "w") as err:
            p = subprocess.Popen([*programs[name], *args], stdout=out, stderr=err, env=env, stdin=subprocess.DEVNULL)
        started.append(p)
        return p

    robot = start("robot", common + ["--rate", repr(rate), "--duration", repr(duration), "--telemetry",
                                          str(robot_npz), *robot_args])
    # --rate: a continuous-time controller is sampled at it; the fixed-rate one's sample_rate_hz is it.
    controller = start("controller", controller_common + ["--rate", repr(rate), "--idle-exit", "1", "--telemetry",
                                                          str(controller_npz), *controller_args])
    stopped = {"robot": False, "controller": False}
    robot_done_at = None
    deadline = time.monotonic() + duration * 3 + 240
    try:
        while True:
            r, c = robot.poll(), controller.poll()
            now = time.monotonic()
            if r is not None and c is not None:
                break
            if r is None and c is not None and c != 0 and not stopped["robot"]:
                stopped["robot"] = True  # the controller failed: stop the robot, keep its telemetry
                robot.send_signal(signal.SIGTERM)
            if r is not None and c is None:
                # It stops by itself 1 s after the last status (--idle-exit 1); after a failed robot
                # it may never have had one.
                robot_done_at = robot_done_at or now
                if now - robot_done_at > (20 if r == 0 else 3) and not stopped["controller"]:
                    stopped["controller"] = True
                    controller.send_signal(signal.SIGTERM)
            if now > deadline:
                stopped.update(robot=r is None, controller=c is None)
                stop_processes([robot, controller])
                break
            time.sleep(0.05)
    finally:
        for p in (robot, controller):
            if p.poll() is None:
                stop_processes([p])
    return {"url": url,
            "robot": {"exit_code": robot.returncode, "last_line": last_line(folder / "robot.log"),
                      "stopped": stopped["robot"]},
            "controller": {"exit_code": controller.returncode, "last_line": last_line(folder / "controller.log"),
                           "stopped": stopped["controller"]}}


# ---------------------------------------------------------------- the Franka protocol's three processes

#: The motion capture's command line before its arguments (with the two sides' ``PROGRAMS``).
MOCAP_PROGRAM = [sys.executable, "-m", "drake_anc.cli.mocap"]


def _wait_for_line(path: Path, text: str, process, timeout: float) -> bool:
    """True once ``path`` holds ``text``; False if ``process`` ended first or ``timeout`` s passed."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if path.exists() and text in path.read_text(errors="replace"):
            return True
        if process.poll() is not None:
            return False
        time.sleep(0.05)
    return False


def run_franka_sides(programs, scenario_file, duration, folder: Path, robot_args=(), controller_args=(), env=None,
                     children=None, port=None, ready_timeout=180.0, controller_scenario=None) -> dict:
    """The three processes of drake-franka-driver's bench (docs/hardware.md,
    "Three terminals"): the controller (``--driver franka``) first, until it
    says it is ready (its diagram built and warmed up), then the motion
    capture, then the arm (``--driver franka``: it never waits for a
    controller); the motion capture is stopped (SIGINT) once both sides
    ended.  Returns as :func:`run_sides`, with ``"mocap"`` too.

    Args:
        programs: ``{"robot": argv, "controller": argv}`` (:func:`run_sides`).
        scenario_file: the scenario all three read (with a ``robot.sensor``).
        duration: the arm's simulated seconds.
        folder: where each process's output and telemetry go.
        robot_args, controller_args: extra arguments of each side.
        env: the processes' environment (:func:`child_env` of it).
        children: a list given every process started.
        port: the LCM port (default: a random one).
        ready_timeout: s to wait for the controller's "ready" line.
        controller_scenario: as for :func:`run_sides`.
    """
    url = private_url(port)
    prefix = ["--lcm-url", url, "--channel-prefix", f"MEASURE{os.getpid()}"]
    common = ["--scenario", str(scenario_file), *prefix]
    controller_common = common if controller_scenario is None else [*controller_scenario, *prefix]
    started = [] if children is None else children
    env = child_env(env)

    def start(name, argv):
        with open(folder / f"{name}.out", "w") as out, open(folder / f"{name}.log", "w") as err:
            p = subprocess.Popen(argv, stdout=out, stderr=err, env=env, stdin=subprocess.DEVNULL)
        started.append(p)
        return p

    controller = mocap = robot = None
    try:
        controller = start("controller", [*programs["controller"], *controller_common, "--driver", "franka",
                                          "--idle-exit", "1", "--telemetry", str(folder / "controller.npz"),
                                          *controller_args])
        ready = _wait_for_line(folder / "controller.out", "controller: ready", controller, ready_timeout)
        mocap = start("mocap", [*MOCAP_PROGRAM, *common]) if ready else None
        robot = (start("robot", [*programs["robot"], *common, "--driver", "franka", "--duration", repr(duration),
                                 "--telemetry", str(folder / "robot.npz"), *robot_args]) if ready else None)
        stopped = _wait_franka(robot, controller, duration)
        if mocap is not None and mocap.poll() is None:
            mocap.send_signal(signal.SIGINT)  # it stops cleanly, printing its report
            try:
                mocap.wait(timeout=10)
            except subprocess.TimeoutExpired:
                pass
    finally:  # whatever failed, nothing this call started outlives it
        stop_processes([p for p in (controller, mocap, robot) if p is not None])
    out = {"url": url, "controller_ready": ready}
    for name, p in (("robot", robot), ("controller", controller), ("mocap", mocap)):
        out[name] = {"exit_code": None if p is None else p.returncode, "last_line": last_line(folder / f"{name}.log"),
                     "stopped": stopped.get(name, False)}
    return out


def _wait_franka(robot, controller, duration) -> dict:
    """Waits for the arm and the controller; the controller is stopped if it
    outlives the arm by 20 s, everything after ``3 duration + 240`` s."""
    stopped = {}
    if robot is None:  # the controller never said it was ready
        stopped["controller"] = controller.poll() is None
        stop_processes([controller])
        return stopped
    deadline, robot_done_at = time.monotonic() + duration * 3 + 240, None
    try:
        while robot.poll() is None or controller.poll() is None:
            now = time.monotonic()
            if robot.poll() is not None:
                robot_done_at = robot_done_at or now
                if now - robot_done_at > 20 and "controller" not in stopped:
                    stopped["controller"] = True
                    controller.send_signal(signal.SIGTERM)
            if now > deadline:
                stopped.update(robot=robot.poll() is None, controller=controller.poll() is None)
                break
            time.sleep(0.05)
    finally:
        stop_processes([robot, controller])
    return stopped


def franka_figures(robot_npz) -> dict:
    """The driver's own figures of the run (``robot.npz``): how its control
    loop ended, the share of the ticks whose command answered the previous
    tick's status, over the whole run and (``success_rate``, the driver's
    ``control_command_success_rate``) over its last 100, the commands
    expired, the ticks in gravity compensation and damping."""
    report = json.loads(str(_load(robot_npz)["report"]))
    c = report["counters"]
    ticks = c["command_ticks"] + c["damping_ticks"]
    return {"ticks": ticks, "answered_ticks": c["answered_ticks"],
            "answered_share": c["answered_ticks"] / ticks if ticks else None,
            "answered_share_of_command_ticks": c["answered_ticks"] / c["command_ticks"] if c["command_ticks"] else None,
            "success_rate": report.get("success_rate"), "expired": c["expired"], "damping_ticks": c["damping_ticks"],
            "control_ended": report.get("control_ended"), "time": report.get("time"),
            "diverged": report.get("diverged")}


def franka_tracking(robot_npz, resolved, transient, replay: bool = True):
    """``|p - p_diagram|`` as :func:`tracking`, the arm's run against the
    in-diagram run of ``resolved``, the scenario as the controller runs it
    on the Franka (``franka_controller_scenario`` and its sampling rule at
    the delay budget: the sensor, drives, limits and gains), the arm's log
    shifted to the controller's time (its origin: the tick of the first
    status answered).  ``replay``: the twin's station replays the driver's
    recorded delays (:func:`~drake_anc.station.command_replay.recorded_ages`:
    at each tick the command of the sample the driver's applied command
    answered; the protocol's tick and every late or held answer), their
    distribution in ``replayed``; otherwise it has the drive's tick alone."""
    r = _load(robot_npz)
    if not len(r["applied"]):
        return None, None
    k0, ages, damping = _recorded_delays(r)
    t0 = k0 * 1e-3  # status i is tick i, at drake-franka-driver's 1 kHz
    extra = {"origin_s": t0}
    if replay:
        extra["replayed"] = replayed_figures(ages, damping)
    ref = simulate(_pickup_on_the_arms_clock(resolved, t0), command_ages=ages if replay else None)
    extra["twin"] = twin_figures(ref, transient)
    t_ref = ref.logs["t"]
    t = r["log_t"] - t0
    keep = (t >= 0.0) & (t <= t_ref[-1])
    t = t[keep]
    # The arm's true p_WE in the sensor's frame S, where the reference and the in-diagram score are.
    X_SW = resolved.sensor.X_WS.inverse() if resolved.sensor is not None else RigidTransform()
    p = (X_SW.rotation().matrix() @ r["log_tool_pose"][keep, :3].T).T + X_SW.translation()

    def at(x):  # the in-diagram signal at the arm's (shifted) log times
        return np.column_stack([np.interp(t, t_ref, x[:, i]) for i in range(3)])
    p_ref, pd = at(scored_position(ref.logs)), at(ref.logs["pd"])
    return compare_tracking(t, p, p_ref, pd, transient, ref.diverged, **extra)


def _recorded_delays(r):
    """``(k0, ages, damping)`` of a Franka run's telemetry ``r``: the tick of
    the first status answered and, from it on, the recorded delays
    (:func:`~drake_anc.station.command_replay.recorded_ages`)."""
    status, applied, updates = r["status"], r["applied"], r["updates"]
    first = np.flatnonzero(status[:, 0] == applied[0, 0])
    k0 = int(first[0]) if len(first) else 0
    ages, damping = recorded_ages(status[:, 0], updates[:, 4], updates[:, 3] > 0)
    return k0, ages[k0:], damping[k0:]


def twin_figures(ref, transient) -> dict:
    """The twin's own run: whether it diverged (and how), its ``|pd - p|``
    (m, the scored position against the reference) after ``transient`` (over
    the whole run when it ends before), and its fastest joint against the
    model's velocity limit (``peak_speed_share``, on the log's samples: a
    velocity reflex of the driver at 1 or more, a peak between samples
    unseen)."""
    t = ref.logs["t"]
    _, after, _ = steady_window(t, transient)
    errors = error_stats(np.linalg.norm(position_errors(ref.logs), axis=1)[after])
    robot = ref.resolved.robot
    limits = robot.make_plant().GetVelocityUpperLimits()
    v = np.abs(ref.logs["plant_state"][:, robot.n:])
    share = v / np.where(np.isfinite(limits) & (limits > 0), limits, np.inf)
    joint = int(np.argmax(share.max(axis=0))) if len(t) else 0
    return {"diverged": bool(ref.diverged), "divergence": ref.divergence.message if ref.diverged else None,
            "ran_s": float(t[-1]) if len(t) else 0.0,
            "max_tracking_error": errors["peak"], "rms_tracking_error": errors["rms"],
            "peak_speed_share": float(share.max()) if len(t) else None, "peak_speed_joint": joint + 1}


def budget_check(robot_npz, resolved, budget: int, transient) -> Optional[dict]:
    """The run's recorded delays replayed in the twin ``resolved``, the
    controller designed for another delay budget (``budget`` ticks): would
    it have held, and how it tracks (:func:`twin_figures`); None when the
    arm applied no command."""
    r = _load(robot_npz)
    if not len(r["applied"]):
        return None
    k0, ages, _ = _recorded_delays(r)
    ref = simulate(_pickup_on_the_arms_clock(resolved, k0 * 1e-3), command_ages=ages)
    return {"delay_budget": int(budget), **twin_figures(ref, transient)}


def replayed_figures(ages, damping) -> dict:
    """The replayed delays' distribution: the share of ticks at 1, 2 and 3 or
    more ticks, the largest, and the ticks the driver damped (replayed as a
    hold)."""
    ages = np.asarray(ages)
    n = max(1, ages.size)
    return {"ticks": int(ages.size), "age_1": float(np.sum(ages == 1) / n), "age_2": float(np.sum(ages == 2) / n),
            "age_3_or_more": float(np.sum(ages >= 3) / n), "max_age": int(ages.max()) if ages.size else None,
            "damping_ticks": int(np.sum(damping))}


def _pickup_on_the_arms_clock(resolved, t0: float):
    """``resolved`` with ``robot.pickup`` at the arm's pick-up time on the
    controller's clock (``pickup.time - t0``): the arm picks it up at its own
    ``pickup.time``, ``t0`` after the controller's origin."""
    pickup = resolved.scenario.robot.pickup
    if pickup is None or t0 <= 0.0:
        return resolved
    scenario = copy.deepcopy(resolved.scenario)
    scenario.robot.pickup.time = max(0.0, pickup.time - t0)
    return replace(resolved, scenario=scenario)


# ---------------------------------------------------------------- the machine

def machine() -> dict:
    """What the figures depend on: CPUs, load, versions."""
    model = None
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        drake = metadata.version("drake")
    except metadata.PackageNotFoundError:
        drake = None
    try:
        usable = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        usable = None
    return {"cpu_count": os.cpu_count(), "cpus_usable": usable, "cpu_model": model, "python": platform.python_version(),
            "drake": drake, "platform": platform.platform()}


def load_average():
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:
        return None


# ---------------------------------------------------------------- the report

def _us(stats, key):
    v = (stats or {}).get(key)
    return "" if v is None else f"{v * 1e6:.0f}"


def ratios(report) -> dict:
    """The loop's p99 over the floor's p99, per floor variant."""
    out = {}
    floor = report.get("floor") or {}
    timing = report.get("timing") or {}
    for variant in ("sleeping", "busy_poll"):
        base = ((floor.get(variant) or {}).get("one_way") or {}).get("p99")
        if not base:
            continue
        for name in ("latency_publish_to_controller", "latency_publish_to_command_sent"):
            p99 = (timing.get(name) or {}).get("p99")
            if p99 is not None:
                out.setdefault(name, {})[variant] = p99 / base
    return out


def markdown(report) -> str:
    """``report.md``: the figures as tables."""
    t = report.get("timing") or {}
    floor = report.get("floor") or {}
    ratio = report.get("ratio_to_floor_p99") or {}
    lines = [f"# LCM loop at {report['rate_hz']:g} Hz", "",
             f"{report['started']}; {report['duration_s']:g} s of scenario `{report['scenario']}`; "
             f"`{report['command']}`", ""]
    if report.get("failed"):
        lines += [f"**Failed**: {report['failed']}", ""]
    lines += ["## Latency (us)", "", "| figure | count | p50 | p99 | max | note |", "|---|---|---|---|---|---|"]

    def row(name, stats, note=""):
        stats = stats or {}
        lines.append(f"| {name} | {stats.get('count', 0)} | {_us(stats, 'p50')} | {_us(stats, 'p99')} | "
                     f"{_us(stats, 'max')} | {note} |")

    row("loop: status publish -> command arrival at the robot", t.get("latency_publish_to_arrival"),
        "resolution: the robot's polling (to the tick without --poll)")
    r = ratio.get("latency_publish_to_controller", {})
    row("loop: status publish -> controller receive (one way)", t.get("latency_publish_to_controller"),
        _ratio_note(r))
    r = ratio.get("latency_publish_to_command_sent", {})
    row("loop: status publish -> command sent", t.get("latency_publish_to_command_sent"), _ratio_note(r))
    row("controller compute (receive -> send)", t.get("controller_compute"))
    row("controller CPU per update", t.get("controller_cpu_per_update"))
    row("status interval jitter, abs(interval - period)", t.get("status_interval_jitter"))
    row("robot tick lateness", t.get("robot_tick_lateness"))
    for variant, what in (("sleeping", f"HandleSubscriptions({floor.get('wait_ms', 20)} ms)"),
                          ("busy_poll", "HandleSubscriptions(0), busy poll")):
        f = floor.get(variant)
        if f:
            row(f"**floor**: bare LCM one way, {what}", f["one_way"],
                f"{f['lost']} of {f['sent']} lost ({100 * f['loss']:.2f} %)")
    if not floor:
        lines.append(f"| **floor** | | | | | {report.get('floor_skipped') or 'not measured'} |")
    if ratio:
        lines += ["", "Ratios: the loop's p99 over the floor's p99 (1 = what bare LCM costs here)."]
    lines += ["", "## Deadlines", "", "| figure | value |", "|---|---|"]
    for name, key in (("rate (Hz)", "rate_hz"), ("robot updates", "robot_updates"),
                      ("missed deadlines (answer not in by the tick)", "deadline_misses"),
                      ("brake events", "brake_events"),
                      ("robot ticks late by over a period", "robot_ticks_late_over_period"),
                      ("controller overruns (receive -> done over a period)", "controller_overruns"),
                      ("statuses the controller missed", "controller_missed_status"),
                      ("of those, skipped (beyond the ones bridged after an answer)", "controller_skipped_samples")):
        value = report.get("rate_hz") if key == "rate_hz" else t.get(key)
        if key == "controller_skipped_samples" and value is None:
            continue
        lines.append(f"| {name} | {'' if value is None else value} |")
    if report.get("franka"):
        lines += _franka_markdown(report["franka"], report.get("answer_floor"))
    if report.get("baseline"):
        lines += _baseline_markdown(report["baseline"], t)
    lines += _tracking_markdown(report)
    lines += _budget_markdown(report)
    m = report.get("machine") or {}
    lines += ["", "## Machine", "", "| | |", "|---|---|",
              f"| CPUs | {m.get('cpu_count')} ({m.get('cpus_usable')} usable) |",
              f"| CPU model | {m.get('cpu_model')} |",
              f"| load average (1, 5, 15 min) at the start | {report.get('load_average_start')} |",
              f"| load average at the end of the loop | {report.get('load_average_end')} |",
              f"| Python | {m.get('python')} |", f"| Drake | {m.get('drake')} |",
              f"| platform | {m.get('platform')} |",
              f"| git commit | {(report.get('versions') or {}).get('git_commit')} |"]
    if report.get("reporting_errors"):
        lines += ["", "Reporting errors: " + "; ".join(report["reporting_errors"])]
    return "\n".join(lines) + "\n"


def _tracking_markdown(report) -> list:
    """The tracking against the in-diagram run (and the delays it replayed) as a table."""
    tr = report.get("tracking")
    lines = ["", "## Tracking against the in-diagram run", ""]
    if tr:
        window = ("the whole run (it ends before the transient)" if tr.get("whole_run")
                  else f"t >= {tr['transient']:g} s")
        lines += [f"Same scenario, same rate; over {window}:", "", "| figure | m |", "|---|---|"]
        for name, key in (("max abs(p - p_diagram)", "max_p_minus_p_diagram"),
                          ("max abs(pd - p) over LCM", "max_tracking_error_lcm"),
                          ("max abs(pd - p) in-diagram", "max_tracking_error_diagram")):
            v = tr.get(key)
            lines.append(f"| {name} | {'' if v is None else f'{v:.3g}'} |")
        rp = tr.get("replayed")
        if rp:
            lines += ["", f"The in-diagram run replays the driver's recorded delays ({rp['ticks']} ticks): the "
                      f"command of the previous tick's status at {100 * rp['age_1']:.1f} %, of the one before at "
                      f"{100 * rp['age_2']:.1f} %, older at {100 * rp['age_3_or_more']:.1f} % (up to "
                      f"{rp['max_age']} ticks); {rp['damping_ticks']} ticks the driver damped, replayed as a hold."]
    else:
        lines.append(report.get("tracking_skipped") or "not compared")
    return lines


def _budget_markdown(report) -> list:
    """The run's delays in the twin at its own delay budget and at
    ``--budget-check``'s: whether each held, and how it tracked."""
    check = report.get("budget_check")
    own = (report.get("tracking") or {}).get("twin")
    if not check or not own:
        skipped = report.get("budget_check_skipped")
        return ["", "## The same delays, another delay budget", "", skipped] if skipped else []
    lines = ["", "## The same delays, another delay budget", "",
             "The driver's recorded delays replayed in the twin of the controller designed for each budget "
             f"(`|pd - p|` after {report['tracking']['transient']:g} s, over the whole run where it ends before; "
             "the fastest joint on the log's samples, 100 % or more a velocity reflex of the driver):", "",
             "| delay budget (ticks) | the twin | max abs(pd - p) (m) | rms (m) | fastest joint, share of its limit |",
             "|---|---|---|---|---|"]
    for name, f in ((f"{report.get('delay_budget', '')} (the run's)", own), (str(check["delay_budget"]), check)):
        held = f"diverged: {_cell(f['divergence'])}" if f["diverged"] else f"held its {f['ran_s']:g} s"
        speed = ("" if f.get("peak_speed_share") is None else
                 f"joint {f['peak_speed_joint']}: {100 * f['peak_speed_share']:.0f} %"
                 + (" (a velocity reflex)" if f["peak_speed_share"] >= 1.0 else ""))
        lines.append(f"| {name} | {held} | {_m(f['max_tracking_error'])} | {_m(f['rms_tracking_error'])} | "
                     f"{speed} |")
    return lines


def _m(v) -> str:
    return "" if v is None else f"{v:.3g}"


def _cell(text) -> str:
    """``text`` as one markdown table cell (its pipes escaped)."""
    return str(text).replace("|", "\\|")


def _franka_markdown(f, floor_run=None) -> list:
    """The driver's figures (:func:`franka_figures`) as a table, with the
    answer floor's share (``lcm_measure.answer_floor``) when measured."""
    ended = f.get("control_ended")
    how = ("ran to its end" if not ended else
           f"ended at t = {f.get('time')} s: {ended.get('message') or ended.get('reason')}")

    def share(v):
        return "" if v is None else f"{100 * v:.1f} %"
    rows = [("the driver's control loop", how),
            ("ticks", f["ticks"]),
            ("ticks applying the answer to the previous tick's status", f"{f['answered_ticks']} "
             f"({share(f['answered_share'])} of all ticks, {share(f['answered_share_of_command_ticks'])} of those "
             f"with a command)"),
            ("control_command_success_rate (last 100 ticks)", f.get("success_rate")),
            ("ticks in gravity compensation and damping", f["damping_ticks"]),
            ("commands expired", f["expired"])]
    if floor_run:
        what = (f"failed: {floor_run['failed']}" if floor_run.get("failed") else
                f"{share(floor_run.get('answered_share'))} of {floor_run.get('ticks')} ticks (its CPU per answer "
                f"{floor_run.get('cpu_per_answer_us') or 0:.0f} us)")
        rows.append((f"**answer floor**: the same arm and motion capture for {floor_run['seconds']:g} s, the "
                     f"controller a stand-in that only holds the joints", what))
    return ["", "## The Franka driver", "", "| figure | value |", "|---|---|"] + [f"| {a} | {b} |" for a, b in rows]


def _baseline_markdown(b, timing) -> list:
    """The baseline checkout's loop against this one's (``lcm_measure --baseline-checkout``)."""
    lines = ["", "## Against the baseline checkout", "",
             f"The same loop first with the controller of `{b['checkout']}` (git commit {b.get('git_commit')}); "
             f"the arm{' and the motion capture' if b.get('driver') == 'franka' else ''} of this checkout both times."]
    if b.get("failed"):
        return lines + ["", f"The baseline's loop failed: {b['failed']}"]
    bt = b.get("timing") or {}
    lines += ["", "| figure (us, p50 / p99) | baseline | this checkout | ratio of the medians |", "|---|---|---|---|"]
    for name, key in (("controller CPU per update", "controller_cpu_per_update"),
                      ("controller compute (receive -> send)", "controller_compute"),
                      ("status publish -> command sent", "latency_publish_to_command_sent")):
        a, c = bt.get(key) or {}, (timing or {}).get(key) or {}
        if not a or not c:
            continue
        ratio = c["p50"] / a["p50"] if a.get("p50") else None
        lines.append(f"| {name} | {a['p50'] * 1e6:.0f} / {a['p99'] * 1e6:.0f} | {c['p50'] * 1e6:.0f} / "
                     f"{c['p99'] * 1e6:.0f} | {'' if ratio is None else f'{ratio:.2f}'} |")
    if b.get("answered_share") is not None:
        lines.append(f"| ticks answering the previous status (franka) | {100 * b['answered_share']:.1f} % | | |")
    return lines


def _ratio_note(r):
    parts = [f"p99 = {v:.2f} x the floor's ({'busy poll' if k == 'busy_poll' else 'sleeping wait'})"
             for k, v in r.items()]
    return "; ".join(parts)
