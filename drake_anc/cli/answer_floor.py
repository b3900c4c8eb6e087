"""``python -m drake_anc.cli.answer_floor``: the answer floor's stand-in
controller (:mod:`drake_anc.hardware.answer_floor`) as a process, with the
controller's options that ``apps/lcm_measure.py`` passes it (docs/hardware.md,
"The answer floor").  Exit codes as the controller's under ``--driver
franka``: 6 when the arm's statuses stop (how every run ends), 1 internal
error, 2 bad input (nothing ran), 130 interrupted (the telemetry written)."""

from __future__ import annotations

import json
import sys

from ..hardware.answer_floor import HoldingStandIn
from ..hardware.errors import SetupError
from ..hardware.franka_controller import DEFAULT_IDLE_EXIT, FrankaControllerChannels
from ..hardware.telemetry import write_npz
from ..outputs.files import check_file_destination, json_safe
from ..scenario import load_scenario
from .common import ArgumentParser, BadInput, Interrupted, one_line, positive_seconds, run_app
from .hardware import EXIT_PEER_LOST, StopSignals, channel_prefix, freeze_heap, open_lcm


def parser() -> ArgumentParser:
    p = ArgumentParser(prog="answer_floor", description="A stand-in controller on drake-franka-driver's protocol "
                       "that answers each status at once with a joint hold: the answer floor of apps/lcm_measure.py "
                       "(docs/hardware.md).  Exit codes: 6 the arm's statuses stopped (the normal end), 1 internal "
                       "error, 2 bad input (nothing ran), 130 interrupted.")
    p.add_argument("--scenario", default=None, help="scenario file or shipped name (a 7-joint arm)")
    p.add_argument("--driver", choices=("franka",), default="franka", help="the protocol (drake-franka-driver's only)")
    p.add_argument("--lcm-url", default="udpm://239.255.76.67:7667?ttl=0")
    p.add_argument("--channel-prefix", type=channel_prefix, default="PANDA")
    p.add_argument("--idle-exit", type=positive_seconds, default=DEFAULT_IDLE_EXIT, metavar="S",
                   help=f"stop (exit 6) after S s without a status, once started (default {DEFAULT_IDLE_EXIT:g})")
    p.add_argument("--telemetry", default=None, metavar="FILE",
                   help="the answers' stamps to this .npz (utime, receive, send, CPU s; atomically)")
    return p


def main(argv=None) -> int:
    return run_app(_main, argv)


def _main(argv) -> int:
    args = parser().parse_args(argv)
    try:
        telemetry = check_file_destination(args.telemetry, "--telemetry") if args.telemetry else None
        scenario = load_scenario(args.scenario)
        lcm = open_lcm(args.lcm_url)
        channels = FrankaControllerChannels.with_prefix(args.channel_prefix)
        try:
            node = HoldingStandIn(scenario, lcm, channels)
        except SetupError as e:
            raise BadInput(one_line(e)) from None
    except KeyboardInterrupt:
        raise Interrupted("interrupted before the stand-in started: nothing written") from None
    freeze_heap()
    print(f"controller: ready (the answer floor's stand-in), waiting for {channels.status} on {args.lcm_url}",
          flush=True)
    with StopSignals() as stop:
        over = node.spin(args.idle_exit, should_stop=stop.stop)
        report = node.report()
        print(json.dumps(json_safe(report)), flush=True)
        if telemetry is not None:
            write_npz(telemetry, report=json.dumps(json_safe(report)), updates=node.array())
    kept = f"telemetry written to {telemetry}" if telemetry is not None else "nothing written"
    if not over:  # a signal stopped it
        raise Interrupted(f"interrupted ({stop.name}) after {report['answers']} answers; {kept}")
    print(f"error: the robot went silent: no status for {args.idle_exit:g} s after {report['answers']} answers, "
          f"and control is over; {kept}", file=sys.stderr)
    return EXIT_PEER_LOST


if __name__ == "__main__":
    sys.exit(main())
