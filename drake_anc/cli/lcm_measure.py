"""``apps/lcm_measure.py``: both sides over UDP on this machine, timed
against the bare transport's floor measured in the same run
(:mod:`drake_anc.hardware.loop_measurement`, :mod:`drake_anc.hardware.floor`;
docs/hardware.md): its options, the checks before anything runs, the folder
it publishes and its exit codes."""

from __future__ import annotations

import argparse
import copy
import datetime
import functools
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

from .. import scenario as sc
from ..hardware import floor
from ..hardware.controller_side import fixed_rate_scenario
from ..hardware.errors import SetupError
from ..hardware.franka_controller import franka_controller_scenario, with_command_delay
from ..hardware.loop_measurement import (analyse, budget_check, child_env, franka_figures, franka_tracking,
                                         load_average, machine, markdown, plot, private_url, ratios,
                                         run_franka_sides, run_sides, stop_processes, tracking)
from ..hardware.messages import status_size
from ..outputs.files import (HeldInterrupt, OutputFolder, atomic_write_text, check_destination, default_root,
                             default_run_folder, json_safe, provenance)
from ..resolution import resolve
from ..scenario import ScenarioError, dump_scenario, load_scenario
from . import controller as controller_app
from . import robot as robot_app
from .common import (EXIT_DIVERGED, EXIT_INTERNAL, EXIT_INTERRUPTED, EXIT_NO_PEER, EXIT_OK, ArgumentParser, BadInput,
                     Interrupted, nonnegative_seconds, one_line, positive_rate, positive_seconds, report_attempt,
                     run_app)
from .hardware import EXIT_PEER_LOST, apply_rt_priority, nonnegative_int, rt_priority, whole_number

#: The options of the two sides that this app sets itself.
ROBOT_OWNED = ("--scenario", "--lcm-url", "--channel-prefix", "--rate", "--duration", "--telemetry", "--driver")
CONTROLLER_OWNED = ("--scenario", "--lcm-url", "--channel-prefix", "--rate", "--telemetry", "--idle-exit", "--driver")

#: How the two sides are started (their apps' ``main``).
PROGRAMS = {"robot": [sys.executable, "-m", "drake_anc.cli.robot"],
            "controller": [sys.executable, "-m", "drake_anc.cli.controller"]}
#: The answer floor's stand-in controller (``--driver franka``).
STAND_IN = [sys.executable, "-m", "drake_anc.cli.answer_floor"]
#: Seconds of the answer floor under ``--driver franka`` unless told.
DEFAULT_ANSWER_FLOOR = 20.0


def parser() -> ArgumentParser:
    p = ArgumentParser(prog="lcm_measure.py", description="Both sides over UDP on this machine, timed, against "
                       "the bare transport's floor measured in the same run (docs/hardware.md).  Exit codes: 0 "
                       "done, 1 internal error or a side failed (a side that lost the other included), 2 bad input "
                       "(nothing ran or written), 3 the robot's arm diverged, 5 the sides never connected (on 1, 3 "
                       "and 5 the folder is published with what the sides wrote), 130 interrupted (nothing "
                       "written).")
    p.add_argument("--scenario", default=None, help="default: the built-in Section V")
    p.add_argument("--driver", choices=("drake_anc", "franka"), default="drake_anc",
                   help="the protocol: this package's robot side (default), or drake-franka-driver's (three "
                   "processes: the controller, the motion capture, the arm; 1 kHz; a scenario with robot.sensor)")
    p.add_argument("--rate", type=positive_rate, default=1000.0, help="loop rate (Hz; default 1000)")
    p.add_argument("--duration", type=positive_seconds, default=10.0, help="simulated seconds of the loop")
    p.add_argument("--transient", type=nonnegative_seconds, default=5.0,
                   help="s; tracking compared after it (over the whole run if it ends before)")
    p.add_argument("--no-tracking", action="store_true", help="skip the in-diagram run")
    p.add_argument("--floor-seconds", type=nonnegative_seconds, default=10.0, metavar="S",
                   help="seconds of the transport floor with the controller's sleeping wait (default 10; 0: no "
                   "floor)")
    p.add_argument("--floor-busy-seconds", type=nonnegative_seconds, default=None, metavar="S",
                   help="seconds of the floor's busy-poll variant (default: half of --floor-seconds; 0: skip)")
    p.add_argument("--answer-floor-seconds", type=nonnegative_seconds, default=None, metavar="S",
                   help=f"--driver franka: seconds of the arm and the motion capture with a stand-in controller "
                   f"that only holds the joints, before the loop: the share of ticks this machine answers in time "
                   f"whatever the controller costs (default {DEFAULT_ANSWER_FLOOR:g}; 0: skip)")
    p.add_argument("--budget-check", type=nonnegative_int, default=None, metavar="TICKS",
                   help="--driver franka: after the loop, its recorded delays replayed in the twin of the controller "
                   "designed for TICKS ticks of delay as well: would it have held, and how it tracks (default: the "
                   "run's --delay-budget + 1, skipped with --no-tracking; 0: skip; an explicit one with --no-tracking "
                   "is refused)")
    p.add_argument("--baseline-checkout", type=Path, default=None, metavar="DIR",
                   help="another checkout of this project (e.g. git worktree add DIR <commit>): the same loop runs "
                   "first with its controller, and the report gives the CPU per update of both and their ratio")
    p.add_argument("--out", type=Path, default=None,
                   help="the result folder (default runs/lcm_measure-<rate>hz-<date>-<time>)")
    p.add_argument("--force", action="store_true", help="replace an earlier result, an empty folder or a file at "
                   "--out (atomically; a folder that holds no result is never replaced)")
    p.add_argument("--robot-arg", action="append", default=[], metavar="ARG",
                   help="extra robot.py arguments (repeat; --robot-arg='--poll 0.0001' or --robot-arg=--poll=0.0001)")
    p.add_argument("--controller-arg", action="append", default=[], metavar="ARG",
                   help="extra controller.py arguments (repeat)")
    p.add_argument("--rt-priority", type=rt_priority, default=0,
                   help="SCHED_FIFO priority of the four processes (0: none)")
    return p


def side_args(texts, side, owned):
    """The extra arguments of a side, checked with its own parser (exit 2
    here, before anything runs, rather than a failed side later)."""
    args = [a for text in texts for a in text.split()]
    option = f"--{side}-arg"
    for a in args:
        if a.split("=", 1)[0] in owned:
            raise BadInput(f"{option} {a}: set by lcm_measure itself")
    p = (robot_app if side == "robot" else controller_app).parser()

    def error(message):
        raise BadInput(f"{option}: {message}")

    p.error = error
    p.parse_args(args)
    return args


def check_rt_priority(priority: int) -> None:
    """The sides can run under SCHED_FIFO at ``priority`` (tried on this
    process, then undone), or :class:`BadInput`."""
    if priority <= 0:
        return
    policy, param = os.sched_getscheduler(0), os.sched_getparam(0)
    apply_rt_priority(priority)
    os.sched_setscheduler(0, policy, param)


def main(argv=None) -> int:
    """``apps/lcm_measure.py`` under the apps' policy (:func:`.common.run_app`)."""
    return run_app(_main, argv)


def _main(argv) -> int:
    """The app itself (``main`` runs it under the apps' policy)."""
    args = parser().parse_args(argv)
    started = datetime.datetime.now()
    # Every check before anything runs (nothing written on exit 2).
    robot_args = side_args(args.robot_arg, "robot", ROBOT_OWNED)
    controller_args = side_args(args.controller_arg, "controller", CONTROLLER_OWNED)
    budget = args.delay_budget = delay_budget(controller_args)
    asked_check = args.budget_check is not None
    args.budget_check = checked_budget_check(args, budget)
    check_rt_priority(args.rt_priority)
    s = load_scenario(args.scenario)
    if isinstance(s.trajectory, sc.Streamed):
        raise BadInput(f"--scenario {args.scenario}: a !Streamed trajectory takes its targets from <prefix>_TARGET, "
                       f"which lcm_measure does not publish (the arm would hold its start while the in-diagram run "
                       f"follows the section's list); run it in four terminals (docs/hardware.md)")
    # The fixed-rate controller at the requested rate, as the controller side
    # runs it (the rate-aware robust term where the plain one would be unstable);
    # under --driver franka the controller side adapts the scenario itself.
    if args.driver != "franka" and isinstance(s.controller, sc.AdaptiveNn):
        s.controller.sample_rate_hz = 0.0  # whatever rate the file says: the loop's
        try:
            s, _ = fixed_rate_scenario(s, 1.0 / args.rate)
        except ScenarioError as e:
            raise ScenarioError(f"--rate: {e}") from None
    s.duration = args.duration
    try:
        robot = resolve(s).robot
    except ScenarioError as e:
        raise ScenarioError(f"--duration/--rate: {e}") from None
    twin = franka_twin(s, args.rate, budget) if args.driver == "franka" else None
    args.budget_twin, args.budget_check_skipped = budget_twin(s, args, asked_check)
    if args.driver != "franka" and args.answer_floor_seconds:
        raise BadInput("--answer-floor-seconds is an option of --driver franka (this package's robot side waits for "
                       "its controller: no tick goes unanswered)")
    if args.answer_floor_seconds is None:
        args.answer_floor_seconds = DEFAULT_ANSWER_FLOOR if args.driver == "franka" else 0.0
    if args.baseline_checkout is not None:
        args.baseline_checkout = baseline_checkout(args.baseline_checkout)
    if args.out is None:
        args.out = default_run_folder(default_root(), f"lcm_measure-{args.rate:g}hz", started)
    out = check_destination(args.out, args.force)
    existed = out.exists() or out.is_symlink()
    busy = args.floor_seconds / 2 if args.floor_busy_seconds is None else args.floor_busy_seconds
    if args.floor_seconds == 0:
        busy = 0.0
    rt = ["--rt-priority", str(args.rt_priority)] if args.rt_priority else []
    command = " ".join(["lcm_measure.py", *map(str, argv)])
    children = []
    try:
        with OutputFolder(out, force=args.force) as folder:
            code, failed = measure_into(folder.path, args, s, robot, robot_args + rt, controller_args + rt, busy,
                                        started, command, children, twin)
            try:
                folder.publish()
            except HeldInterrupt:
                raise Interrupted(f"interrupted after the result was complete: {folder.out}") from None
    except KeyboardInterrupt:
        stop_processes(children)
        kept = f"; {out} is as it was" if existed else ""
        raise Interrupted(f"interrupted: nothing written{kept}") from None
    if failed:
        prefix = "DIVERGED: " if code == EXIT_DIVERGED else "error: "
        print(f"{prefix}{one_line(failed)}; what the sides wrote is in {out}", file=sys.stderr)
        return code
    print((out / "report.md").read_text())
    print(f"wrote {out}")
    return EXIT_OK


def delay_budget(controller_args) -> int:
    """The ``--delay-budget`` among the controller's extra arguments (1: the
    protocol's tick); a bad one is :class:`BadInput`."""
    for i, arg in enumerate(controller_args):
        text = (arg.split("=", 1)[1] if arg.startswith("--delay-budget=") else
                controller_args[i + 1] if arg == "--delay-budget" and i + 1 < len(controller_args) else None)
        if text is not None:
            try:
                return whole_number(text, 1, "a whole number of ticks")
            except argparse.ArgumentTypeError as e:
                raise BadInput(f"--controller-arg --delay-budget: {e}") from None
    return 1


def checked_budget_check(args, budget: int) -> int:
    """``--budget-check``, resolved: the run's budget + 1 by default under
    ``--driver franka`` (0 under the other protocol, and with
    ``--no-tracking``); a value given elsewhere, or the run's own budget,
    is :class:`BadInput`."""
    if args.driver != "franka":
        if args.budget_check:
            raise BadInput("--budget-check is an option of --driver franka (this package's robot side waits for its "
                           "controller: there are no late answers to replay)")
        return 0
    if args.budget_check is None:
        return 0 if args.no_tracking else budget + 1
    if args.budget_check and args.no_tracking:
        raise BadInput(f"--budget-check {args.budget_check}: the check replays the run in the twin after the loop, "
                       f"which --no-tracking skips; drop one")
    if args.budget_check == budget:
        raise BadInput(f"--budget-check {budget}: the run's own --delay-budget (its twin is the tracking's); give "
                       f"another, or 0 to skip")
    return args.budget_check


def budget_twin(scenario, args, asked: bool):
    """``(twin, why_skipped)``: the twin of ``--budget-check``'s budget
    (:func:`franka_twin`); a budget the scenario refuses is :class:`BadInput`
    when asked for, and the check skipped (said why) when it is the default."""
    if not args.budget_check:
        return None, None
    try:
        return franka_twin(scenario, args.rate, args.budget_check), None
    except BadInput as e:
        if asked:
            raise BadInput(f"--budget-check {args.budget_check}: {e}") from None
        return None, f"skipped: the default budget ({args.budget_check} ticks) is refused: {one_line(e)}"


def franka_twin(scenario, rate, budget: int = 1):
    """``--driver franka``: the resolved scenario the in-diagram run simulates,
    the controller as it runs on the Franka
    (:func:`~drake_anc.hardware.franka_controller.franka_controller_scenario`,
    its sampling rule at the controller's delay budget:
    :func:`~drake_anc.hardware.franka_controller.with_command_delay`);
    refused (BadInput) at another rate than 1 kHz or without a ``robot.sensor``."""
    if abs(rate - 1000.0) > 1e-9:
        raise BadInput(f"--rate: drake-franka-driver runs at 1000 Hz, got {rate:g}")
    try:
        twin, _ = franka_controller_scenario(scenario, budget)
        return with_command_delay(resolve(twin, warn=False), budget)
    except SetupError as e:
        raise BadInput(f"--scenario: {e}") from None


def measure_into(folder: Path, args, scenario, robot, robot_args, controller_args, busy, started, command,
                 children, twin=None) -> tuple:
    """The floor, the loop and the report into ``folder``; returns
    ``(exit code, the failing side's line or None)``.  ``twin``: under
    ``--driver franka``, the scenario of the in-diagram run."""
    atomic_write_text(folder / "scenario.yaml", dump_scenario(scenario))
    report = {"command": command, "started": f"{started:%Y-%m-%d %H:%M:%S}", "scenario": scenario.name,
              "rate_hz": args.rate, "duration_s": args.duration, "machine": machine(),
              "load_average_start": load_average(), "versions": provenance()}
    problems = []
    if args.floor_seconds > 0:
        try:
            report["floor"] = floor.measure_floor(private_url(), args.rate, status_size(robot.n), args.floor_seconds,
                                                  busy, folder, env=child_env(), rt_priority=args.rt_priority,
                                                  children=children)
        except floor.FloorFailed as e:
            report["floor"] = None
            report["floor_skipped"] = f"failed: {one_line(e)}"
            problems.append(f"floor: {one_line(e)}")
    else:
        report["floor_skipped"] = "skipped (--floor-seconds 0)"
    report["driver"] = args.driver
    if args.baseline_checkout is not None:
        report["baseline"] = baseline_loop(folder / "baseline", args, robot_args, controller_args, children, twin)
        if report["baseline"].get("failed"):
            problems.append(f"baseline: {report['baseline']['failed']}")
    if twin is not None and args.answer_floor_seconds > 0:
        report["answer_floor"] = answer_floor(folder / "answer_floor", scenario, args.answer_floor_seconds,
                                              robot_args, children)
        if report["answer_floor"].get("failed"):
            problems.append(f"answer floor: {report['answer_floor']['failed']}")
    if twin is None:
        sides = run_sides(PROGRAMS, folder / "scenario.yaml", args.rate, args.duration, folder, robot_args,
                          controller_args, children=children)
    else:
        sides = run_franka_sides(PROGRAMS, folder / "scenario.yaml", args.duration, folder, robot_args,
                                 controller_args, children=children)
    report["sides"] = sides
    report["load_average_end"] = load_average()  # of the loop, before the in-diagram run loads the machine
    code, failed = side_failure(sides) if twin is None else franka_side_failure(sides)
    if failed is None and report.get("floor_skipped", "").startswith("failed"):
        code, failed = EXIT_INTERNAL, f"the transport floor {report['floor_skipped']}"
    if failed is None and (report.get("answer_floor") or {}).get("failed"):
        code, failed = EXIT_INTERNAL, f"the answer floor failed: {report['answer_floor']['failed']}"
    report["failed"] = failed
    series = traces = None
    robot_npz, controller_npz = folder / "robot.npz", folder / "controller.npz"

    attempt = functools.partial(report_attempt, problems)  # a figure must not cost the telemetry

    if robot_npz.exists() and controller_npz.exists():
        result = attempt("timing", lambda: analyse(robot_npz, controller_npz, 1.0 / args.rate))
        if result is not None:
            report["timing"], series = result
    else:
        missing = [p.name for p in (robot_npz, controller_npz) if not p.exists()]
        report["timing"] = None
        problems.append(f"timing: no {' or '.join(missing)} (a side failed before writing it)")
    if twin is not None and robot_npz.exists():
        report["franka"] = attempt("franka", lambda: franka_figures(robot_npz))
    if args.no_tracking:
        report["tracking_skipped"] = "skipped (--no-tracking)"
    elif robot_npz.exists():
        compare = (functools.partial(tracking, robot_npz, scenario) if twin is None
                   else functools.partial(franka_tracking, robot_npz, twin))
        result = attempt("tracking", lambda: compare(args.transient))
        if result is not None and result[0] is None:
            report["tracking_skipped"] = "not compared: the arm applied no command"
        elif result is not None:
            report["tracking"], traces = result
    else:
        report["tracking_skipped"] = "not compared: no robot telemetry"
    if twin is not None:
        add_budget_check(report, args, args.delay_budget, robot_npz, attempt)
    report["ratio_to_floor_p99"] = ratios(report)
    attempt("timing.png", lambda: plot(folder / "timing.png", series, traces, report, floor.floor_series(folder)))
    report["reporting_errors"] = problems
    atomic_write_text(folder / "report.md", markdown(json_safe(report)))
    atomic_write_text(folder / "report.json", json.dumps(json_safe(report), indent=1) + "\n")
    return code, failed


def add_budget_check(report, args, budget: int, robot_npz, attempt) -> None:
    """``--driver franka``: the run's delay budget, and the budget check
    (:func:`~drake_anc.hardware.loop_measurement.budget_check`) when the
    tracking ran, into ``report`` (or why it was skipped)."""
    report["delay_budget"] = budget
    if args.budget_check_skipped:
        report["budget_check_skipped"] = args.budget_check_skipped
    if args.budget_twin is not None and report.get("tracking"):
        report["budget_check"] = attempt("budget check", lambda: budget_check(
            robot_npz, args.budget_twin, args.budget_check, args.transient))
    elif args.budget_twin is not None:
        report["budget_check_skipped"] = f"not run: no tracking to replay ({report.get('tracking_skipped') or 'failed'})"


def baseline_checkout(path: Path) -> Path:
    """``--baseline-checkout``: a folder holding another checkout of this
    project (its ``drake_anc/cli/controller.py``), resolved; else :class:`BadInput`."""
    path = path.expanduser().resolve()
    if not (path / "drake_anc" / "cli" / "controller.py").is_file():
        raise BadInput(f"--baseline-checkout {path}: not a checkout of this project (no drake_anc/cli/controller.py "
                       f"in it)")
    return path


def baseline_program(checkout: Path) -> list:
    """The controller app of another checkout, imported from it first."""
    code = (f"import sys; sys.path.insert(0, {str(checkout)!r}); from drake_anc.cli.controller import main; "
            f"sys.exit(main())")
    return [sys.executable, "-c", code]


def baseline_loop(folder: Path, args, robot_args, controller_args, children, twin) -> dict:
    """The loop with the controller of ``args.baseline_checkout`` (this
    checkout's arm), into ``folder``: its timing (:func:`analyse`) and, under
    ``--driver franka``, the driver's answered share; ``failed`` (one line)
    when it did not end as a run should.  The baseline reads the scenario as
    the user gave it (``--scenario``, or its own built-in one), with the
    same ``--rate``."""
    folder.mkdir()
    programs = {"robot": PROGRAMS["robot"], "controller": baseline_program(args.baseline_checkout)}
    mine = folder.parent / "scenario.yaml"
    theirs = ["--scenario", args.scenario] if args.scenario else []
    if twin is None:
        sides = run_sides(programs, mine, args.rate, args.duration, folder, robot_args, controller_args,
                          children=children, controller_scenario=theirs)
        code, failed = side_failure(sides)
    else:
        sides = run_franka_sides(programs, mine, args.duration, folder, robot_args, controller_args,
                                 children=children, controller_scenario=theirs)
        code, failed = franka_side_failure(sides)
    out = {"checkout": str(args.baseline_checkout), "git_commit": git_commit(args.baseline_checkout),
           "driver": args.driver}
    robot_npz, controller_npz = folder / "robot.npz", folder / "controller.npz"
    if robot_npz.exists() and controller_npz.exists():
        out["timing"] = analyse(robot_npz, controller_npz, 1.0 / args.rate)[0]
        out["timing"].pop("robot", None)
        out["timing"].pop("controller", None)
        if twin is not None:
            out["answered_share"] = franka_figures(robot_npz)["answered_share"]
    if failed is not None:
        out["failed"] = one_line(failed)
    return out


def git_commit(path: Path):
    """The commit checked out at ``path`` (None without git or a repository)."""
    try:
        done = subprocess.run(["git", "-C", str(path), "rev-parse", "HEAD"], capture_output=True, text=True,
                              timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return (done.stdout.strip() or None) if done.returncode == 0 else None


def answer_floor(folder: Path, scenario, seconds: float, robot_args, children) -> dict:
    """The arm of ``scenario`` (with ``robot_args``) and the motion capture
    for ``seconds``, their controller the answer floor's stand-in
    (``STAND_IN``), into ``folder``: the driver's figures
    (:func:`franka_figures`) and the stand-in's CPU per answer, or ``failed``
    (one line) when the arm's run did not end as it should.  The arm picks
    nothing up (``robot.pickup`` left out: the hold is soft, and on a loaded
    machine its answers come ticks late; measured, a reflex of joint 1 0.7 s
    after a 2 kg pick-up): the timing is what is measured."""
    folder.mkdir()
    quiet = copy.deepcopy(scenario)
    quiet.robot.pickup = None
    quiet.duration = max(float(seconds), 1.0)
    atomic_write_text(folder / "scenario.yaml", dump_scenario(quiet))
    sides = run_franka_sides({"robot": PROGRAMS["robot"], "controller": STAND_IN}, folder / "scenario.yaml", seconds,
                             folder, robot_args, (), children=children)
    out = {"seconds": seconds}
    code, failed = franka_side_failure(sides)
    robot_npz, stand_in_npz = folder / "robot.npz", folder / "controller.npz"
    if robot_npz.exists():
        out.update(franka_figures(robot_npz))
    if stand_in_npz.exists():
        cpu = np.load(stand_in_npz)["updates"][:, 3] * 1e6
        out["cpu_per_answer_us"] = float(np.median(cpu)) if cpu.size else None
    if failed is not None:
        out["failed"] = one_line(failed)
    elif "answered_share" not in out:
        out["failed"] = "the arm wrote no telemetry"
    return out


def side_failure(sides) -> tuple:
    """``(exit code of this app, one line)`` for how the sides ended, or ``(0, None)``."""
    robot, controller = sides["robot"], sides["controller"]
    r, c = robot["exit_code"], controller["exit_code"]
    lines = {name: without_error_prefix(side["last_line"]) for name, side in sides.items() if isinstance(side, dict)}
    if r == EXIT_DIVERGED:
        detail = lines["robot"].split("; telemetry", 1)[0]
        detail = detail[len("DIVERGED at "):] if detail.startswith("DIVERGED at ") else detail
        return EXIT_DIVERGED, f"the robot side's simulated arm diverged at {detail}"
    if c == EXIT_PEER_LOST and r not in (0, None, EXIT_PEER_LOST):  # the robot failed first; the controller saw it
        return EXIT_INTERNAL, (f"the robot side failed (exit {r}): {lines['robot']}; the controller side lost it "
                               f"(exit {c})")
    if c not in (0, None) and not controller["stopped"]:
        also = f"; the robot side was stopped (exit {r})" if robot["stopped"] else ""
        return EXIT_INTERNAL, f"the controller side failed (exit {c}): {lines['controller']}{also}"
    if r == EXIT_NO_PEER:
        return EXIT_NO_PEER, f"the sides never connected: the robot side (exit {r}): {lines['robot']}"
    if r != 0:
        return EXIT_INTERNAL, f"the robot side failed (exit {r}): {lines['robot']}"
    if controller["stopped"]:  # the robot finished; the controller did not stop by itself
        return EXIT_INTERNAL, (f"the controller side did not stop after the robot finished (stopped, exit {c}): "
                               f"{lines['controller']}")
    return EXIT_OK, None


def franka_side_failure(sides) -> tuple:
    """:func:`side_failure` under drake-franka-driver's protocol: the
    controller never hears that the arm's run ended (the driver sends no last
    status), so its silence exit (6) after an arm that ran to its end (0) is
    the normal end; the arm's control loop ending (7: a reflex, a refused
    command) is the run's failure."""
    robot, controller = sides["robot"], sides["controller"]
    if not sides.get("controller_ready"):
        return EXIT_INTERNAL, (f"the controller side never said it was ready (exit {controller['exit_code']}): "
                               f"{without_error_prefix(controller['last_line'])}")
    r, c = robot["exit_code"], controller["exit_code"]
    m = (sides.get("mocap") or {}).get("exit_code")
    if m not in (None, EXIT_OK, EXIT_INTERRUPTED):  # it ends only when this app stops it
        return EXIT_INTERNAL, (f"the motion capture failed (exit {m}): "
                               f"{without_error_prefix(sides['mocap']['last_line'])}")
    if r == 0 and c == EXIT_PEER_LOST and not controller["stopped"]:
        return EXIT_OK, None
    if r == EXIT_DIVERGED:
        return EXIT_DIVERGED, f"the robot side's simulated arm diverged: {without_error_prefix(robot['last_line'])}"
    if r != 0:
        return EXIT_INTERNAL, f"the robot side ended (exit {r}): {without_error_prefix(robot['last_line'])}"
    return EXIT_INTERNAL, (f"the controller side failed (exit {c}{', stopped' if controller['stopped'] else ''}): "
                           f"{without_error_prefix(controller['last_line'])}")


def without_error_prefix(line: str) -> str:
    """A side's last line without its ``error: `` (this app's line has its own)."""
    return line[len("error: "):] if line.startswith("error: ") else line


if __name__ == "__main__":
    sys.exit(main())
