"""``apps/mocap.py``: the motion capture of a scenario's ``robot.sensor`` as
a process of its own (:mod:`drake_anc.hardware.mocap`; docs/hardware.md):
its options, the checks before anything runs, and its exit codes."""

from __future__ import annotations

import argparse
import json
import math
import sys
import time

from ..hardware.messages import Channels
from ..hardware.mocap import MocapNode
from ..outputs.files import json_safe
from ..resolution.bench import resolve_sensor
from ..scenario import load_scenario
from .common import (EXIT_OK, ArgumentParser, BadInput, Interrupted, positive_seconds, run_app)
from .hardware import MAX_CHANNEL, StopSignals, channel_prefix, freeze_heap, open_lcm, verbose_logging

#: The longest channel suffix of the motion capture.
SUFFIX = "_GROUND_TRUTH_POSE"
#: The largest clock skew accepted (ppm): a quartz clock is within 100.
MAX_SKEW_PPM = 1e4


def finite_number(text):
    """argparse type: any finite number."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"must be finite, got {text!r}")
    return v


def skew_ppm(text):
    """argparse type: a clock skew in ppm, finite, at most :data:`MAX_SKEW_PPM` either way."""
    v = finite_number(text)
    if abs(v) > MAX_SKEW_PPM:
        raise argparse.ArgumentTypeError(f"must be within +-{MAX_SKEW_PPM:g} ppm, got {text!r}")
    return v


def parser() -> ArgumentParser:
    p = ArgumentParser(prog="mocap.py", description="The motion capture of a scenario's robot.sensor as a "
                       "process of its own: the robot's ground truth (<prefix>_GROUND_TRUTH_POSE, apps/robot.py "
                       "--ground-truth) sampled at the sensor's rate on its own clock, with its latency, noise, "
                       "dropouts and frame, published on <prefix>_MOCAP_POSE (drake_anc.hardware.mocap; "
                       "docs/hardware.md).  Exit codes: 0 done (--duration reached), 1 internal error, 2 bad input "
                       "(nothing ran), 130 interrupted (the report printed).")
    p.add_argument("--scenario", default=None, help="scenario file or shipped name, with a robot.sensor section; "
                   "default: the built-in Section V (which has none: refused)")
    p.add_argument("--lcm-url", default="udpm://239.255.76.67:7667?ttl=0",
                   help="LCM URL; ttl=0 keeps the traffic on this machine")
    p.add_argument("--channel-prefix", type=channel_prefix, default="PANDA")
    p.add_argument("--clock-offset", type=finite_number, default=None, metavar="S",
                   help="seconds added to the monotonic clock (default: the wall time at the start, an offset "
                   "that looks random to the other processes)")
    p.add_argument("--clock-skew", type=skew_ppm, default=0.0, metavar="PPM",
                   help="the mocap clock runs this many parts per million fast (negative: slow; default 0)")
    p.add_argument("--duration", type=positive_seconds, default=None,
                   help="seconds of its own clock to run (default: until stopped)")
    p.add_argument("--lost-after", type=positive_seconds, default=0.1, metavar="S",
                   help="a capture with no ground truth for S s takes nothing (the marker is lost; default 0.1)")
    p.add_argument("--report-period", type=positive_seconds, default=1.0, metavar="S",
                   help="seconds between summary lines (-v)")
    p.add_argument("-v", "--verbose", action="store_true", help="progress lines on stderr")
    return p


def main(argv=None) -> int:
    """``apps/mocap.py`` under the apps' policy (:func:`.common.run_app`)."""
    return run_app(_main, argv)


def _main(argv) -> int:
    """The app itself (``main`` runs it under the apps' policy)."""
    start_wall = time.time()
    p = parser()
    args = p.parse_args(argv)
    if len(args.channel_prefix) + len(SUFFIX) > MAX_CHANNEL:
        p.error(f"--channel-prefix: at most {MAX_CHANNEL - len(SUFFIX)} characters (the channels end in {SUFFIX}; "
                f"LCM's limit is {MAX_CHANNEL})")
    verbose_logging(args.verbose)
    try:  # every check before anything runs
        scenario = load_scenario(args.scenario)
        if scenario.robot.sensor is None:
            raise BadInput(f"--scenario {args.scenario or 'section_v (built-in)'}: no robot.sensor section (the "
                           f"motion capture's rate, latency, noise, dropouts and frame); add one")
        sensor = resolve_sensor(scenario.robot.sensor)
        lcm = open_lcm(args.lcm_url)
        offset = start_wall if args.clock_offset is None else args.clock_offset
        node = MocapNode(sensor, lcm, Channels.with_prefix(args.channel_prefix), offset=offset,
                         skew_ppm=args.clock_skew, lost_after=args.lost_after)
    except KeyboardInterrupt:
        raise Interrupted("interrupted before the motion capture started: nothing published") from None
    freeze_heap()
    with StopSignals() as stop:
        report = node.run(args.duration, should_stop=stop.stop, report_period=args.report_period)
    print(json.dumps(json_safe(report)), flush=True)
    if stop.received:
        raise Interrupted(f"interrupted ({stop.name}) after {report['time']:.3f} s: stopped cleanly; "
                          f"{report['counters']['published']} samples published, report printed")
    return EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
