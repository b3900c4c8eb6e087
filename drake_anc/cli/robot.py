"""``apps/robot.py``: the simulated arm of a scenario as a Panda driver on
LCM (:mod:`drake_anc.hardware.robot_side`, or with ``--driver franka``
drake-franka-driver's torque mode, :mod:`drake_anc.hardware.franka_driver`;
docs/hardware.md): its options, the checks before anything runs, and its
exit codes."""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import math
import sys

from ..hardware.errors import NoAnswer, SetupError
from ..hardware.franka_driver import FrankaChannels, FrankaDriverConfig, PcJitter, build_franka_side
from ..hardware.messages import Channels
from ..hardware.robot_side import RobotSideConfig, build_robot_side, default_rate, save_telemetry
from ..outputs.files import check_file_destination, json_safe
from ..outputs.meshcat import MeshcatError, open_meshcat
from ..scenario import load_scenario
from .common import (EXIT_DIVERGED, EXIT_NO_PEER, EXIT_OK, ArgumentParser, BadInput, Interrupted,
                     nonnegative_number, nonnegative_seconds, one_line, positive_rate, positive_seconds, run_app)
from .hardware import (EXIT_PEER_LOST, MAX_CHANNEL, DropMessages, StopSignals, apply_rt_priority, channel_prefix,
                       freeze_heap, open_lcm, rt_priority, verbose_logging)

#: ``--driver franka``: the control loop ended (a command the driver refuses, a
#: non-finite torque, or a reflex of the arm); the driver ran its automatic error
#: recovery and published nothing more; the report and telemetry are written.
EXIT_CONTROL_ENDED = 7

#: The options of one driver only (dest: the driver it belongs to).
DRIVER_ONLY = {"rate": "drake_anc", "timeout": "drake_anc", "brake_time_constant": "drake_anc",
               "no_brake_gravity": "drake_anc", "gravity_compensation": "drake_anc", "latch_brake": "drake_anc",
               "torque_limit_factor": "drake_anc", "no_wait": "drake_anc", "handshake_timeout": "drake_anc",
               "poll": "drake_anc", "expire_sec": "franka", "remove_gravity_compensation": "franka",
               "low_pass_freq": "franka", "joint_torque_limit": "franka", "jitter_us": "franka",
               "late_tick_probability": "franka", "jitter_seed": "franka", "ground_truth": "drake_anc"}


def parser() -> ArgumentParser:
    p = ArgumentParser(prog="robot.py", description="The simulated arm of a scenario as a Panda driver on "
                       "LCM (drake_anc.hardware.robot_side; docs/hardware.md).  Exit codes: 0 done, 1 internal "
                       "error, 2 bad input (nothing ran), 3 the simulated arm diverged (telemetry kept), 5 no "
                       "controller answered within --handshake-timeout, 6 the controller stopped answering (no "
                       "valid command for --controller-lost-after at the end; report and telemetry written), 130 "
                       "interrupted (report and telemetry written), 7 (--driver franka) the control loop ended: "
                       "a command of the wrong mode or size, a non-finite torque, or a reflex (report and "
                       "telemetry written).")
    p.add_argument("--scenario", default=None, help="scenario file or shipped name; default: the "
                   "built-in Section V")
    p.add_argument("--driver", choices=("drake_anc", "franka"), default="drake_anc",
                   help="the protocol: drake_anc (default: sim-time stamps, the pose channel, the guard and its "
                   "brake) or franka (drake-franka-driver's torque mode at 1 kHz: wall-clock stamps, no pose, "
                   "gravity compensation and damping without a command, the loop ended by a bad command or a "
                   "reflex; needs a 7-joint arm)")
    p.add_argument("--lcm-url", default="udpm://239.255.76.67:7667?ttl=0",
                   help="LCM URL; ttl=0 keeps the traffic on this machine")
    p.add_argument("--channel-prefix", type=channel_prefix, default="PANDA")
    p.add_argument("--rate", type=positive_rate, default=None, help="driver rate (Hz); default the controller's "
                   "sample_rate_hz, else 1000")
    p.add_argument("--timeout", type=positive_seconds, default=None, help="command timeout (s); default 5 periods")
    p.add_argument("--duration", type=positive_seconds, default=None,
                   help="simulated seconds; default the scenario's")
    p.add_argument("--brake-time-constant", type=positive_seconds, default=0.02, metavar="S")
    p.add_argument("--no-brake-gravity", action="store_true", help="brake with -D v alone")
    p.add_argument("--gravity-compensation", action="store_true",
                   help="add the robot's own g(q) to every command (Franka convention)")
    p.add_argument("--latch-brake", action="store_true", help="stay braked after a timeout")
    p.add_argument("--torque-limit-factor", type=nonnegative_number, default=20.0, metavar="X",
                   help="refuse commands beyond X times the model file's effort limits (default 20; 0: no limit)")
    p.add_argument("--controller-lost-after", type=positive_seconds, default=0.5, metavar="S",
                   help="a run that ends with no valid command for S s lost its controller (exit 6; default 0.5)")
    p.add_argument("--ground-truth", action="store_true", help="also publish the true tool pose on "
                   "<prefix>_GROUND_TRUTH_POSE every period, for a motion capture (apps/mocap.py)")
    p.add_argument("--no-wait", action="store_true", help="start the clock without waiting for the controller")
    p.add_argument("--handshake-timeout", type=nonnegative_seconds, default=60.0, metavar="S",
                   help="give up (exit 5) when no controller answers the first status within S wall seconds "
                   "(default 60; 0: wait for ever)")
    p.add_argument("--poll", type=nonnegative_seconds, default=0.0, help="pacer polling interval (s) while "
                   "waiting for the command (finer arrival stamps, more CPU); 0: none, sleep to the tick")
    p.add_argument("--spin", type=nonnegative_seconds, default=5e-5, help="pacer spin before each tick (s)")
    p.add_argument("--telemetry", default=None, metavar="FILE",
                   help="write stamps, counters and logs to this .npz (atomically; replaced if it exists)")
    p.add_argument("--report-period", type=positive_seconds, default=1.0, metavar="S",
                   help="simulated seconds between summary lines (-v) and stop checks")
    p.add_argument("--rt-priority", type=rt_priority, default=0, help="run under SCHED_FIFO at this priority "
                   "(needs CAP_SYS_NICE; the kernel's RT throttling still leaves 5%% to others); 0: normal "
                   "scheduling")
    p.add_argument("--meshcat", action="store_true",
                   help="show the arm live in Meshcat at a printed localhost URL, with the scenario's path")
    p.add_argument("--meshcat-host", default="localhost",
                   help="interface Meshcat listens on (default localhost; 0.0.0.0 exposes it to the network "
                        "-- do so on purpose only)")
    p.add_argument("--meshcat-port", type=int, default=None, help="Meshcat port (default: first free from 7000)")
    f = p.add_argument_group("--driver franka (drake-franka-driver's flags, and the PC's jitter)")
    f.add_argument("--expire-sec", type=nonnegative_seconds, default=0.1, metavar="S",
                   help="drop a command whose utime is more than S from the wall clock (the driver's --expire_sec; "
                   "default 0.1)")
    f.add_argument("--remove-gravity-compensation", action="store_true",
                   help="commands include gravity: subtract the arm's g(q) (the flag's documented meaning)")
    f.add_argument("--low-pass-freq", type=positive_rate, default=None, metavar="HZ",
                   help="libfranka's torque filter cutoff (default: the scenario's robot.actuators.low_pass_hz, "
                   "else the driver's 30; >= 1000: no filter)")
    f.add_argument("--joint-torque-limit", type=positive_torque, default=100.0, metavar="NM",
                   help="the collision thresholds the driver sets (N m; default 100)")
    f.add_argument("--jitter-us", type=nonnegative_number, default=20.0, metavar="US",
                   help="the PC's delay of each tick, |N(0, US)| (default 20)")
    f.add_argument("--late-tick-probability", type=nonnegative_number, default=1e-3, metavar="P",
                   help="the share of ticks 0.2 to 0.8 ms late (default 0.001)")
    f.add_argument("--jitter-seed", type=int, default=0, help="the jitter's seed (default 0)")
    p.add_argument("-v", "--verbose", action="store_true", help="progress lines on stderr")
    return p


def positive_torque(text):
    """argparse type: a finite torque (N m) > 0."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a torque in N m, got {text!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"must be a positive finite torque in N m, got {text!r}")
    return v


def _check_driver_options(p, args):
    """One line (exit 2) for an option of the other driver."""
    for dest, driver in DRIVER_ONLY.items():
        if driver != args.driver and getattr(args, dest) != p.get_default(dest):
            option = "--" + dest.replace("_", "-")
            p.error(f"{option} is an option of --driver {driver}, not of --driver {args.driver}")
    if args.driver == "franka" and len(args.channel_prefix) + len("_GROUND_TRUTH_POSE") > MAX_CHANNEL:
        p.error(f"--channel-prefix: at most {MAX_CHANNEL - len('_GROUND_TRUTH_POSE')} characters with --driver "
                f"franka (its channels end in _GROUND_TRUTH_POSE; LCM's limit is {MAX_CHANNEL})")
    f = args.low_pass_freq
    if f is not None and 0.5 * 1000.0 <= f < 1000.0:
        p.error(f"--low-pass-freq must be below 500 Hz (half the drives' 1 kHz) or >= 1000 (libfranka's "
                f"kMaxCutoffFrequency: no filter), got {f:g}")
    if args.late_tick_probability > 1:
        p.error(f"--late-tick-probability must be at most 1, got {args.late_tick_probability}")


def main(argv=None) -> int:
    """``apps/robot.py`` under the apps' policy (:func:`.common.run_app`)."""
    return run_app(_main, argv)


def _main(argv) -> int:
    """The app itself (``main`` runs it under the apps' policy)."""
    p = parser()
    args = p.parse_args(argv)
    if args.meshcat_port is not None and not 0 < args.meshcat_port < 65536:
        p.error(f"--meshcat-port must be from 1 to 65535, got {args.meshcat_port}")
    _check_driver_options(p, args)
    verbose_logging(args.verbose)
    if args.driver == "franka":
        return _main_franka(args)
    telemetry, scenario = _checked_run(args)
    rate = args.rate or default_rate(scenario)
    cfg = RobotSideConfig(rate_hz=rate, timeout=args.timeout or 5.0 / rate,
                          brake_time_constant=args.brake_time_constant,
                          brake_holds_gravity=not args.no_brake_gravity,
                          gravity_compensation=args.gravity_compensation,
                          resume_after_brake=not args.latch_brake, wait_for_controller=not args.no_wait,
                          handshake_timeout=args.handshake_timeout,
                          channels=Channels.with_prefix(args.channel_prefix), poll=args.poll,
                          spin=args.spin, torque_limit_factor=args.torque_limit_factor,
                          controller_lost_after=args.controller_lost_after, ground_truth=args.ground_truth)
    side = _open_side(args, build_robot_side, scenario, cfg)
    # The divergence is this app's one line (below), not also a log line.
    report, stop = _run_side(args, side, scenario, telemetry, ["the simulated arm diverged"], announce=True)
    if report is None:
        return EXIT_NO_PEER
    return _verdict(side, report, stop, telemetry)


def _main_franka(args) -> int:
    """``--driver franka`` (:mod:`drake_anc.hardware.franka_driver`)."""
    telemetry, scenario = _checked_run(args)
    cfg = FrankaDriverConfig(expire_sec=args.expire_sec, remove_gravity_compensation=args.remove_gravity_compensation,
                             low_pass_freq=args.low_pass_freq, joint_torque_limit=args.joint_torque_limit,
                             jitter=PcJitter(sigma_us=args.jitter_us, late_probability=args.late_tick_probability,
                                             seed=args.jitter_seed),
                             channels=FrankaChannels.with_prefix(args.channel_prefix), spin=args.spin,
                             controller_lost_after=args.controller_lost_after)
    side = _open_side(args, build_franka_side, scenario, cfg)
    report, stop = _run_side(args, side, scenario, telemetry,
                             ["the simulated arm diverged", "Control loop exception"])
    kept = f"telemetry written to {telemetry}" if telemetry is not None else "no --telemetry"
    ended = report["control_ended"]
    if not side.diverged and not stop.received and ended is not None:
        print(f"error: t = {report['time']:.3f} s: the control loop ended: {one_line(ended['message'])}; the driver "
              f"ran its automatic error recovery: control is over; report printed, {kept}", file=sys.stderr)
        return EXIT_CONTROL_ENDED
    return _verdict(side, report, stop, telemetry)


# ---------------------------------------------------------------- what both drivers share

def _checked_run(args):
    """The telemetry's destination and the scenario, the station built for
    the run's ``--duration`` (its sensor's tables, the path), before anything runs."""
    try:
        telemetry = check_file_destination(args.telemetry, "--telemetry") if args.telemetry else None
        scenario = load_scenario(args.scenario)
    except KeyboardInterrupt:
        raise Interrupted("interrupted before the robot started: nothing written") from None
    if args.duration is not None:
        scenario = dataclasses.replace(scenario, duration=args.duration)
    return telemetry, scenario


def _open_side(args, build, scenario, cfg):
    """``cfg`` checked, LCM and Meshcat opened, the side built by ``build``
    (a SetupError is bad input)."""
    try:
        try:
            cfg.validate()
        except SetupError as e:
            raise BadInput(one_line(e)) from None
        lcm = open_lcm(args.lcm_url)
        apply_rt_priority(args.rt_priority)
        meshcat = None
        if args.meshcat:
            try:
                meshcat = open_meshcat(args.meshcat_host, args.meshcat_port, live=True)
            except MeshcatError as e:
                raise BadInput(f"--meshcat-host/--meshcat-port: {one_line(e)}") from None
        try:
            side = build(scenario, lcm, cfg, meshcat=meshcat)
        except SetupError as e:
            raise BadInput(one_line(e)) from None
        if meshcat is not None:
            print(f"Meshcat: {meshcat.web_url()}", flush=True)
    except KeyboardInterrupt:
        raise Interrupted("interrupted before the robot started: nothing written") from None
    freeze_heap()
    return side


def _run_side(args, side, scenario, telemetry, quiet_messages, announce=False):
    """Runs ``side`` to the run's duration under :class:`StopSignals`, the
    log lines the app says itself (``quiet_messages``) dropped; prints the
    report and writes the telemetry.  Returns ``(report, stop)``; ``(None,
    stop)`` when no controller answered the handshake (said)."""
    robot_log = logging.getLogger("drake_anc.hardware.robot")
    quiet = [DropMessages(m) for m in quiet_messages]
    for q in quiet:
        robot_log.addFilter(q)

    def not_started():  # before the clock runs, a signal interrupts at once (nothing to keep)
        return side.simulator is None or side.context.get_time() <= 0.0

    try:
        with StopSignals(abort_now=not_started) as stop:
            try:
                report = side.run(args.duration or scenario.duration, report_period=args.report_period,
                                  should_stop=stop.stop)
            except NoAnswer as e:  # the handshake: no controller answered
                print(f"error: {one_line(e)}; nothing written", file=sys.stderr)
                return None, stop
            except KeyboardInterrupt:
                raise Interrupted(f"interrupted ({stop.name or 'SIGINT'}) before the clock started: nothing "
                                  f"written") from None
            if announce:
                side.announce_end()
            print(json.dumps(json_safe(report)), flush=True)
            if telemetry is not None:
                save_telemetry(telemetry, side, report)
    finally:
        for q in quiet:
            robot_log.removeFilter(q)
    return report, stop


def _verdict(side, report, stop, telemetry) -> int:
    """The exit code and its one line: diverged, interrupted, the controller lost, or done."""
    kept = f"telemetry written to {telemetry}" if telemetry is not None else "no --telemetry"
    if side.diverged:
        print(f"DIVERGED at {side.diverged}; {kept}", file=sys.stderr)
        return EXIT_DIVERGED
    if stop.received:
        raise Interrupted(f"interrupted ({stop.name}) at t = {side.context.get_time():.3f} s: stopped cleanly; "
                          f"report printed, {kept}")
    if report["controller_lost"]:
        print(f"error: {one_line(report['controller_lost'])}; report printed, {kept}", file=sys.stderr)
        return EXIT_PEER_LOST
    return EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
