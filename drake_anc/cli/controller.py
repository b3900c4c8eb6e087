"""``apps/controller.py``: the scenario's controller as its own process at
a fixed rate on LCM (:mod:`drake_anc.hardware.controller_side`, or with
``--driver franka`` on drake-franka-driver's protocol,
:mod:`drake_anc.hardware.franka_controller`; docs/hardware.md): its options,
the checks before anything runs, and its exit codes."""

from __future__ import annotations

import json
import logging
import sys

from ..hardware.controller_side import ControllerNode, ControllerSideConfig, controller_period
from ..hardware.errors import SetupError
from ..hardware.franka_controller import (DEFAULT_IDLE_EXIT, DEFAULT_POSE_TIMEOUT, FrankaControllerChannels,
                                          FrankaControllerConfig, FrankaControllerNode, franka_period)
from ..hardware.messages import Channels
from ..hardware.telemetry import write_npz
from ..outputs.files import check_file_destination, json_safe
from ..scenario import load_scenario
from .common import (EXIT_BAD_INPUT, EXIT_DIVERGED, EXIT_INTERNAL, EXIT_NO_PEER, EXIT_OK, ArgumentParser, BadInput,
                     Interrupted, nonnegative_number, nonnegative_seconds, one_line, positive_rate, positive_seconds,
                     run_app)
from .hardware import (EXIT_PEER_LOST, DropMessages, StopSignals, apply_rt_priority, channel_prefix, freeze_heap,
                       nonnegative_int, open_lcm, rt_priority, verbose_logging, whole_number)


def parser() -> ArgumentParser:
    p = ArgumentParser(prog="controller.py", description="The scenario's controller at a fixed rate on LCM "
                       "(drake_anc.hardware.controller_side; docs/hardware.md).  Exit codes: 0 done, 1 internal "
                       "error, 2 bad input or a refused start, 3 its torque went non-finite, 5 no status within "
                       "--start-timeout, 6 the robot went silent without ending its run (--driver franka: how "
                       "every run ends, the driver sending no last status), 130 interrupted (the last checkpoint "
                       "and the telemetry written).")
    p.add_argument("--scenario", default=None, help="scenario file or shipped name; default: the "
                   "built-in Section V")
    p.add_argument("--driver", choices=("drake_anc", "franka"), default="drake_anc",
                   help="the robot's protocol: drake_anc (default: sim-time stamps, the pose of the same utime on "
                   "<prefix>_MEASURED_POSE, the robot's last status) or franka (drake-franka-driver's torque mode: "
                   "the arm's robot_utime, the wall-clock utime echoed, the pose from the motion capture on "
                   "<prefix>_MOCAP_POSE, 1 kHz, 7 joints, gravity excluded; a silence ends it)")
    p.add_argument("--lcm-url", default="udpm://239.255.76.67:7667?ttl=0")
    p.add_argument("--channel-prefix", type=channel_prefix, default="PANDA")
    p.add_argument("--rate", type=positive_rate, default=None, help="loop rate (Hz) of a continuous-time "
                   "controller; the fixed-rate one runs at its sample_rate_hz (another --rate is refused)")
    p.add_argument("--checkpoint", default=None, metavar="FILE",
                   help="checkpoint file (resumed from when it exists; written atomically)")
    p.add_argument("--checkpoint-every", type=nonnegative_int, default=1000,
                   help="updates between checkpoints (0: only at exit)")
    p.add_argument("--fresh", action="store_true", help="ignore (and overwrite) an existing checkpoint")
    p.add_argument("--fsync", action="store_true", help="fsync each checkpoint (survives a power cut)")
    p.add_argument("--joint-tolerance", type=nonnegative_number, default=0.05, metavar="RAD",
                   help="fresh start: the largest joint offset from the scenario's initial_positions")
    p.add_argument("--pose-tolerance", type=nonnegative_number, default=0.02, metavar="M",
                   help="fresh start: the largest tool position offset from the scenario's start pose")
    p.add_argument("--orientation-tolerance", type=nonnegative_number, default=0.1, metavar="RAD",
                   help="fresh start: the largest tool orientation offset from the scenario's start pose")
    p.add_argument("--resume-tolerance", type=nonnegative_number, default=0.05, metavar="M",
                   help="resume: the largest tool position offset from the checkpoint's last pose")
    p.add_argument("--idle-exit", type=positive_seconds, default=None, metavar="S",
                   help=f"stop (exit 6) after this many s without a status (default 2; --driver franka "
                   f"{DEFAULT_IDLE_EXIT:g})")
    p.add_argument("--pose-timeout", type=positive_seconds, default=None, metavar="S",
                   help=f"--driver franka: no motion-capture sample arriving for S s brings the arm to "
                   f"rest until it returns (default {DEFAULT_POSE_TIMEOUT:g})")
    p.add_argument("--delay-budget", type=delay_ticks, default=None, metavar="TICKS",
                   help="--driver franka: the ticks between a status and the driver tick its answer acts at, for "
                   "the sampling rule (default 1, the protocol's own; more for answers that reach the driver late: "
                   "the loop's limits fall, docs/sampling.md)")
    p.add_argument("--start-timeout", type=nonnegative_seconds, default=0.0, metavar="S",
                   help="give up (exit 5) if no status comes within S s (0: wait)")
    p.add_argument("--telemetry", default=None, metavar="FILE",
                   help="write per-update stamps to this .npz (atomically; replaced if it exists)")
    p.add_argument("--busy-wait", action="store_true", help="poll LCM without sleeping (costs a core)")
    p.add_argument("--rt-priority", type=rt_priority, default=0, help="run under SCHED_FIFO at this priority "
                   "(needs CAP_SYS_NICE; the kernel's RT throttling still leaves 5%% to others); 0: normal "
                   "scheduling")
    p.add_argument("-v", "--verbose", action="store_true", help="progress lines on stderr")
    return p


def delay_ticks(text):
    """argparse type: a whole number of ticks >= 1 (``--delay-budget``)."""
    return whole_number(text, 1, "a whole number of ticks", " (the protocol's own tick)")


def main(argv=None) -> int:
    """``apps/controller.py`` under the apps' policy (:func:`.common.run_app`)."""
    return run_app(_main, argv)


def _main(argv) -> int:
    """The app itself (``main`` runs it under the apps' policy)."""
    p = parser()
    args = p.parse_args(argv)
    franka = args.driver == "franka"
    for given, option in ((args.pose_timeout, "--pose-timeout"), (args.delay_budget, "--delay-budget")):
        if not franka and given is not None:
            p.error(f"{option} is an option of --driver franka, not of --driver drake_anc")
    idle_exit = args.idle_exit if args.idle_exit is not None else (DEFAULT_IDLE_EXIT if franka else 2.0)
    verbose_logging(args.verbose)
    try:  # every check before anything runs
        telemetry = check_file_destination(args.telemetry, "--telemetry") if args.telemetry else None
        checkpoint = check_file_destination(args.checkpoint, "--checkpoint") if args.checkpoint else None
        if telemetry is not None and telemetry == checkpoint:
            raise BadInput(f"--telemetry and --checkpoint are the same file, {telemetry}")
        scenario = load_scenario(args.scenario)
        try:
            (franka_period if franka else controller_period)(scenario, args.rate)
        except SetupError as e:
            raise BadInput(one_line(e)) from None
        lcm = open_lcm(args.lcm_url)
        apply_rt_priority(args.rt_priority)
        common = dict(rate_hz=args.rate, checkpoint=None if checkpoint is None else str(checkpoint),
                      checkpoint_every=args.checkpoint_every, fresh=args.fresh, fsync=args.fsync,
                      joint_tolerance=args.joint_tolerance, pose_tolerance=args.pose_tolerance,
                      orientation_tolerance=args.orientation_tolerance, resume_tolerance=args.resume_tolerance)
        if franka:
            cfg = FrankaControllerConfig(channels=FrankaControllerChannels.with_prefix(args.channel_prefix),
                                         pose_timeout=args.pose_timeout or DEFAULT_POSE_TIMEOUT,
                                         delay_budget=args.delay_budget or 1, **common)
        else:
            cfg = ControllerSideConfig(channels=Channels.with_prefix(args.channel_prefix), **common)
        try:  # a checkpoint that cannot be resumed (CheckpointError), a controller LCM cannot run
            node = (FrankaControllerNode if franka else ControllerNode)(scenario, lcm, cfg)
        except SetupError as e:
            raise BadInput(one_line(e)) from None
        if checkpoint is not None:
            try:
                checkpoint.parent.mkdir(parents=True, exist_ok=True)
            except OSError as e:
                raise BadInput(f"--checkpoint {checkpoint}: cannot create its folder: {e.strerror or e}") from None
    except KeyboardInterrupt:
        raise Interrupted("interrupted before the controller started: nothing written") from None
    if node.note:
        print(f"controller: {node.note}", flush=True)
    freeze_heap()
    print(f"controller: ready, waiting for {cfg.channels.status} on {args.lcm_url}", flush=True)
    # A refusal or a stop is this app's one line (below), not also a log line.
    quiet = [DropMessages(text) for text in ("refusing to start", "controller: stopped:", "did not end its run",
                                             "control is over")]
    log = logging.getLogger("drake_anc.hardware.controller")
    for f in quiet:
        log.addFilter(f)
    with StopSignals() as stop:
        try:
            report = node.spin(idle_exit=idle_exit, start_timeout=args.start_timeout, should_stop=stop.stop,
                               busy_wait=args.busy_wait)
        finally:
            for f in quiet:
                log.removeFilter(f)
        print(json.dumps(json_safe(report)), flush=True)
        if node.refused and not node.records.rows:
            print(f"error: the controller refused to start: {one_line(node.refused)}; nothing written",
                  file=sys.stderr)
            return EXIT_BAD_INPUT
        if telemetry is not None:
            write_npz(telemetry, report=json.dumps(json_safe(report)), updates=node.telemetry_array())
    kept = [f"telemetry written to {telemetry}"] if telemetry is not None else []
    if checkpoint is not None and node.counts["checkpoints"]:
        kept.insert(0, f"checkpoint written to {checkpoint}")
    return _exit_code(node, stop, "; ".join(kept) or "nothing written", cfg.channels.status, args)


def _exit_code(node, stop, kept: str, channel: str, args) -> int:
    """How the run ended, as the exit code and its one line (``kept``: what was written)."""
    if node.refused:  # after updates: a status the loop cannot take (another rate)
        print(f"error: the controller stopped: {one_line(node.refused)}; {kept}", file=sys.stderr)
        return EXIT_BAD_INPUT
    if node.failed:
        if node.diverged:  # a non-finite torque: exit 3; an error inside an update is a bug: exit 1
            print(f"DIVERGED: the controller stopped: {one_line(node.failed)}; {kept}", file=sys.stderr)
            return EXIT_DIVERGED
        print(f"error: internal error: the controller stopped: {one_line(node.failed)}; {kept}", file=sys.stderr)
        return EXIT_INTERNAL
    if stop.received:
        raise Interrupted(f"interrupted ({stop.name}) after {len(node.records.rows)} updates: stopped cleanly; "
                          f"{kept}")
    if node.robot_lost:
        print(f"error: the robot went silent: {one_line(node.robot_lost)}; {kept}", file=sys.stderr)
        return EXIT_PEER_LOST
    if node.no_status:
        hint = f" (is the robot running on {args.lcm_url!r}?)" if node.pairing.nothing_arrived() else ""
        print(f"error: no status on {channel} within --start-timeout {args.start_timeout:g} s: "
              f"{node.no_status}{hint}; {kept}", file=sys.stderr)
        return EXIT_NO_PEER
    return EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
