"""What the hardware apps (:mod:`.robot`, :mod:`.controller`, :mod:`.lcm_measure`,
:mod:`.mocap`, :mod:`.target`) share on the command line, beside every app's
policy (:mod:`.common`: exit codes, one line, ``--debug``): :func:`open_lcm`
(a ``DrakeLcm`` on ``--lcm-url``, or exit 2), the argparse types
(:func:`rt_priority`, :func:`nonnegative_int`, :func:`channel_prefix`),
:func:`apply_rt_priority`, :class:`StopSignals` (a clean stop between two
steps, exit 130), :func:`verbose_logging`, :class:`DropMessages` and
:data:`EXIT_PEER_LOST` (6).

See docs/hardware.md, "Messages" (the LCM URL) and "Exit codes of the three apps"."""

from __future__ import annotations

import argparse
import gc
import logging
import os
import re
import signal
import sys
import tempfile

from pydrake.lcm import DrakeLcm

from .common import EXIT_PEER_LOST  # noqa: F401 - documented above, re-exported for the hardware apps
from .common import BadInput, one_line

#: Exit code of a side whose other side died during the run (the robot: no
#: valid command for the last ``--controller-lost-after`` s; the
#: controller: no status for ``--idle-exit`` s while the robot had not
#: ended its run); the report and telemetry are written.  Beside
#: ``common.EXIT_NO_PEER`` (the other side never answered, nothing ran).

#: The source location LCM's C code puts before some of its complaints.
_SOURCE = re.compile(r"^(\S+\.c:\d+ -- |Error: )")

#: LCM's providers (``lcm_create``); ``memq://`` is in-process only.
PROVIDERS = ("udpm", "mpudpm", "tcpq", "file", "memq")

#: LCM's limit on a channel name (``LCM_MAX_CHANNEL_NAME_LENGTH``), and the
#: longest suffix the apps add to ``--channel-prefix``.
MAX_CHANNEL = 63
LONGEST_SUFFIX = len("_MEASURED_POSE")


def open_lcm(url: str, option: str = "--lcm-url", in_process_ok: bool = False):
    """A ``DrakeLcm`` on ``url``, or :class:`BadInput` naming what LCM
    objected to (module docstring)."""
    provider = url.split("://", 1)[0] if "://" in url else None
    if provider not in PROVIDERS:
        raise BadInput(f"{option} {url!r}: unknown LCM provider {provider or url!r} (LCM knows "
                       f"{', '.join(p + '://' for p in PROVIDERS)})")
    if provider == "memq" and not in_process_ok:
        raise BadInput(f"{option} {url!r}: memq:// reaches only this process; the robot and the controller "
                       f"are two processes (use udpm://, e.g. udpm://239.255.76.67:7667?ttl=0)")
    error = None
    with CapturedStderr() as captured:
        try:
            lcm = DrakeLcm(url)
        except RuntimeError as e:  # LCM's self test failed
            error = one_line(e)
    complaints = "; ".join(_SOURCE.sub("", line.strip()) for line in captured["text"].splitlines() if line.strip())
    if error or complaints:
        raise BadInput(f"{option} {url!r}: LCM cannot use it: {one_line(complaints or error)}"
                       + (" (no multicast route? sudo ip route add 239.255.76.67/32 dev lo)"
                          if provider == "udpm" and error else ""))
    return lcm


class CapturedStderr:
    """What C code writes on file descriptor 2 inside the block, as
    ``captured["text"]``."""

    def __enter__(self):
        sys.stderr.flush()
        self._file = tempfile.TemporaryFile()
        self._saved = os.dup(2)
        os.dup2(self._file.fileno(), 2)
        self.result = {"text": ""}
        return self.result

    def __exit__(self, *exc):
        try:
            sys.stderr.flush()
        finally:
            os.dup2(self._saved, 2)
            os.close(self._saved)
        self._file.seek(0)
        self.result["text"] = self._file.read().decode(errors="replace")
        self._file.close()
        return False


def rt_priority(text):
    """argparse type: a SCHED_FIFO priority, 0 (normal scheduling) to the
    system's maximum (99 on Linux)."""
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    top = os.sched_get_priority_max(os.SCHED_FIFO) if hasattr(os, "SCHED_FIFO") else 0
    if not 0 <= v <= top:
        raise argparse.ArgumentTypeError(f"must be from 0 (normal scheduling) to {top}, got {text!r}")
    return v


def whole_number(text, minimum: int = 0, what: str = "a whole number", why: str = ""):
    """argparse type: a whole number >= ``minimum`` (``what`` names it, ``why`` says why the minimum)."""
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
    if v < minimum:
        raise argparse.ArgumentTypeError(f"must be >= {minimum}{why}, got {text!r}")
    return v


def nonnegative_int(text):
    """argparse type: a whole number >= 0."""
    return whole_number(text)


def channel_prefix(text):
    """argparse type: the prefix of the three channel names (non-empty, no
    spaces, short enough for LCM's 63-character channel names)."""
    if not text or any(c.isspace() or not c.isprintable() for c in text):
        raise argparse.ArgumentTypeError(f"must be a non-empty name without spaces, got {text!r}")
    if len(text) + LONGEST_SUFFIX > MAX_CHANNEL:
        raise argparse.ArgumentTypeError(f"must be at most {MAX_CHANNEL - LONGEST_SUFFIX} characters (LCM's "
                                         f"channel names are at most {MAX_CHANNEL}), got {len(text)}")
    return text


def apply_rt_priority(priority: int) -> None:
    """SCHED_FIFO at ``priority`` for this process (0: leave it); a refusal
    (no CAP_SYS_NICE, an RT limit of 0) is :class:`BadInput`."""
    if priority <= 0:
        return
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (OSError, AttributeError) as e:
        raise BadInput(f"--rt-priority {priority}: the system refuses SCHED_FIFO: "
                       f"{getattr(e, 'strerror', None) or e} (needs CAP_SYS_NICE or an rtprio limit; "
                       f"0 runs with normal scheduling)") from None


def freeze_heap() -> None:
    """Before a real-time loop: a full garbage collection, then every object
    made so far (Drake's, numba's, the built diagram's) moved out of the
    collector's reach (``gc.freeze``), so that its later collections scan
    only what the loop makes.  Measured on the Franka controller: one update
    of 269 ms at 0.7 s into a three-process run (the collector walking the
    whole heap), then 117 and 35 ms, each a burst of expired commands."""
    gc.collect()
    gc.freeze()


def verbose_logging(enabled: bool) -> None:
    """``-v``: the hardware loggers' INFO lines (progress, a summary line per
    report period) on stderr with a time stamp; without it only their
    warnings (braking) reach stderr, as ``warning: ...``."""
    if not enabled:
        return
    logger = logging.getLogger("drake_anc.hardware")
    if any(getattr(h, "_drake_anc_verbose", False) for h in logger.handlers):
        return
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("%(asctime)s %(message)s"))
    handler._drake_anc_verbose = True
    logger.addHandler(handler)
    logger.setLevel(logging.INFO)
    logger.propagate = False


class DropMessages(logging.Filter):
    """Drops the records of a logger whose message contains ``text`` (a
    line the app prints itself, as its one line)."""

    def __init__(self, text: str):
        super().__init__()
        self.text = text

    def filter(self, record):
        try:
            return self.text not in record.getMessage()
        except Exception:  # noqa: BLE001 - a filter must not raise
            return True


#: The signals that stop a loop cleanly.
STOP = tuple(s for s in (signal.SIGINT, getattr(signal, "SIGTERM", None), getattr(signal, "SIGHUP", None)) if s)


class StopSignals:
    """Inside the block, Ctrl-C, SIGTERM and SIGHUP (those not ignored) set
    :attr:`received` and let the loop stop between two steps (``stop()`` is
    the loop's ``should_stop``); while ``abort_now()`` is true (nothing has
    run yet) they raise KeyboardInterrupt at once instead."""

    def __init__(self, abort_now=None):
        self.abort_now = abort_now
        self.received = None
        self._previous = {}

    def __enter__(self):
        for s in STOP:
            try:
                if signal.getsignal(s) is not signal.SIG_IGN:
                    self._previous[s] = signal.signal(s, self._handle)
            except ValueError:  # not the main thread
                pass
        return self

    def __exit__(self, *exc):
        for s, handler in self._previous.items():
            signal.signal(s, handler)
        self._previous = {}
        return False

    def _handle(self, signum, frame):
        if self.received is None:
            self.received = signum
        if self.abort_now is not None and self.abort_now():
            raise KeyboardInterrupt

    def stop(self) -> bool:
        return self.received is not None

    @property
    def name(self) -> str:
        return signal.Signals(self.received).name if self.received else ""
