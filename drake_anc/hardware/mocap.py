"""The motion capture as a process of its own (``apps/mocap.py``): the bench's
pose sensor (``robot.sensor``, the station's own model,
:mod:`drake_anc.station.pose_sensor`) sampling the robot side's ground truth
on its own schedule and its own clock (:class:`MocapPublisher`,
:class:`MocapNode`, :class:`MocapClock`); and a receiver's estimate of that
clock from arrival times (:class:`ClockAlignment`).

See docs/hardware.md, "The motion capture" and "Aligning the clocks"."""

from __future__ import annotations

import logging
import math
import struct
import time
from collections import deque
from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np
from drake import lcmt_scope

from ..resolution.bench import ResolvedSensor
from ..station.pose_sensor import SensorTables, noisy_sample
from .messages import Channels, MessageError, encode_pose, fingerprint

log = logging.getLogger("drake_anc.hardware.mocap")

_FP_SCOPE = fingerprint(lcmt_scope)

#: A ground-truth quaternion whose norm is further than this from 1 is refused.
UNIT_TOLERANCE = 1e-6

#: Seconds of samples the first noise tables cover; they double when a run outlasts them.
TABLE_SECONDS = 60.0


def decode_ground_truth(data: bytes):
    """``(utime, [p_WE; q_WE])`` of a ground-truth ``lcmt_scope``: 7 values,
    or 8 (the pose and the robot's time, the form of drake-franka-driver's
    simulated arm; the 8th is ignored); raises :class:`~.messages.MessageError`
    ("undecodable") unless the values are finite and the quaternion a unit one."""
    data = bytes(data)
    size = len(data)
    if size < 20 or data[:8] != _FP_SCOPE:
        raise MessageError("undecodable", "not an lcmt_scope")
    utime, count = struct.unpack_from(">qi", data, 8)
    if count not in (7, 8) or size != 20 + 8 * count:
        raise MessageError("undecodable", f"a ground-truth pose has 7 values (or 8), this lcmt_scope {count} in "
                                          f"{size} bytes")
    pose = np.frombuffer(data, dtype=">f8", count=7, offset=20).astype(float)
    if not np.all(np.isfinite(pose)):
        raise MessageError("undecodable", "a ground-truth pose that is not finite")
    if abs(np.linalg.norm(pose[3:]) - 1.0) > UNIT_TOLERANCE:
        raise MessageError("undecodable", f"a ground-truth quaternion of norm {np.linalg.norm(pose[3:]):.9g}")
    return utime, pose


class MocapClock:
    """The motion capture's clock, in seconds: the process's monotonic clock
    ``t_mono`` (``time.monotonic()``) plus ``offset``, running fast by
    ``skew_ppm`` parts per million from ``start``::

        t_mocap = start + offset + (1 + skew_ppm 1e-6) (t_mono - start)

    Its stamps are microseconds, ``origin_us + round(elapsed 1e6)`` with
    ``origin_us = round((start + offset) 1e6)`` and ``elapsed`` the mocap
    seconds since ``start`` (integers, so a clock of 1e9 s keeps its microseconds).

    Args:
        start: the monotonic time (s) at which the clock's ``elapsed`` is 0.
        offset: seconds added to the monotonic clock.
        skew_ppm: how much faster than the monotonic clock it runs (ppm).
    """

    def __init__(self, start: float, offset: float = 0.0, skew_ppm: float = 0.0):
        self.start, self.offset, self.skew_ppm = float(start), float(offset), float(skew_ppm)
        self.speed = 1.0 + self.skew_ppm * 1e-6
        self.origin_us = int(round((self.start + self.offset) * 1e6))

    def elapsed(self, monotonic: float) -> float:
        """Mocap seconds since ``start`` at monotonic time ``monotonic``."""
        return (monotonic - self.start) * self.speed

    def monotonic(self, elapsed: float) -> float:
        """The monotonic time at which the clock shows ``elapsed``."""
        return self.start + elapsed / self.speed

    def utime(self, elapsed: float) -> int:
        """The stamp (us) of ``elapsed``."""
        return self.origin_us + int(round(elapsed * 1e6))


@dataclass
class _Truth:
    arrival: float
    utime: int
    pose: np.ndarray


class MocapPublisher:
    """The motion capture's logic, with no clock and no transport of its own:
    :meth:`receive` the ground truth with its arrival time, :meth:`advance`
    to a monotonic time; samples go to ``publish(utime, pose)``.

    Sample ``k`` is taken at ``k / rate_hz`` on the mocap clock (``k = 0`` at
    its start), of the newest ground truth that arrived by then: ``[p_SE;
    q_SE]`` of ``X_SE = X_WS^-1 X_WE`` with the noise of row ``k`` of the
    seeded tables (``w >= 0``), stamped with its capture time
    (:meth:`MocapClock.utime`), published ``latency`` mocap seconds later
    (a queue), unless it was taken in a dropout burst (never published).
    A capture with no ground truth that arrived within ``lost_after``
    seconds before it (or none yet) takes nothing (a real mocap loses the
    marker): counted, and said once per outage (a warning), once it has
    lasted ``lost_after``; its return is an INFO line.

    Args:
        sensor: the resolved ``robot.sensor``.
        clock: the mocap's clock.
        publish: ``publish(utime, pose)`` for each published sample.
        lost_after: seconds without ground truth after which a capture takes nothing.
        source: the ground truth's channel, for the messages.
    """

    def __init__(self, sensor: ResolvedSensor, clock: MocapClock, publish: Callable[[int, np.ndarray], None],
                 lost_after: float = 0.1, source: str = "the ground-truth channel"):
        c = sensor.config
        self.sensor, self.clock, self._publish = sensor, clock, publish
        self.rate, self.latency = float(c.rate_hz), float(c.latency)
        self.lost_after, self.source = float(lost_after), source
        X_SW = sensor.X_WS.inverse()
        q = X_SW.rotation().ToQuaternion().wxyz()
        self._X_SW = (np.ascontiguousarray(X_SW.rotation().matrix()), X_SW.translation().copy(),
                      -q if q[0] < 0 else q)
        self.tables = SensorTables(c, 0, int(math.ceil(TABLE_SECONDS * self.rate)) + 1)
        self._k = 0
        self._truth: deque = deque(maxlen=4096)
        self._queue: deque = deque()
        self._lost = False
        self._warned = False
        self.counters = {"received": 0, "rejected": 0, "captured": 0, "published": 0, "dropped": 0,
                         "no_ground_truth": 0}
        self.capture_lateness_max = 0.0
        self.publish_lateness_max = 0.0
        self.newest_ground_truth_utime = None

    # ------------------------------------------------------------ the model

    def sample(self, k: int, world_pose) -> np.ndarray:
        """Sample ``k`` of the true ``[p_WE; q_WE]``: ``[p_SE; q_SE]`` with its noise."""
        i = self._row(k)  # first: it may grow the tables
        return noisy_sample(np.asarray(world_pose, dtype=float), *self._X_SW, self.tables.position[i],
                            self.tables.rotation[i])

    def dropped(self, k: int) -> bool:
        """Whether sample ``k`` is taken in a dropout burst."""
        i = self._row(k)  # first: it may grow the tables
        return bool(self.tables.dropped[i])

    def _row(self, k: int) -> int:
        if k >= self.tables.size:  # a longer table begins with the shorter one's rows
            self.tables = SensorTables(self.sensor.config, 0, max(2 * self.tables.size, k + 1))
        return k

    # ------------------------------------------------------------ input

    def receive(self, data: bytes, arrival: float) -> None:
        """A ground-truth message that arrived at monotonic time ``arrival``
        (a time before the previous arrival counts as that one); an
        undecodable one is counted (``rejected``) and ignored."""
        try:
            utime, pose = decode_ground_truth(data)
        except MessageError:
            self.counters["rejected"] += 1
            return
        self.counters["received"] += 1
        if self._truth and arrival < self._truth[-1].arrival:
            arrival = self._truth[-1].arrival
        self._truth.append(_Truth(float(arrival), int(utime), pose))
        self.newest_ground_truth_utime = int(utime)

    # ------------------------------------------------------------ time

    def next_event(self) -> float:
        """The monotonic time of the next capture or publication."""
        due = self._k / self.rate
        if self._queue:
            due = min(due, self._queue[0][0])
        return self.clock.monotonic(due)

    def advance(self, now: float) -> float:
        """Every capture and publication due by monotonic time ``now``, in
        time order (a capture before a publication at the same instant);
        returns :meth:`next_event` (an event is due when its monotonic time,
        as :meth:`next_event` gives it, is not after ``now``)."""
        e_now = self.clock.elapsed(now)
        while True:
            t_capture = self._k / self.rate
            t_publish = self._queue[0][0] if self._queue else math.inf
            if self.clock.monotonic(min(t_capture, t_publish)) > now:
                break
            if t_capture <= t_publish:
                self.capture_lateness_max = max(self.capture_lateness_max, e_now - t_capture)
                self._capture(self._k, t_capture)
                self._k += 1
            else:
                due, utime, pose = self._queue.popleft()
                self.publish_lateness_max = max(self.publish_lateness_max, e_now - due)
                self._publish(utime, pose)
                self.counters["published"] += 1
        return self.next_event()

    def _capture(self, k: int, t: float) -> None:
        self.counters["captured"] += 1
        at = self.clock.monotonic(t)
        truth = self._truth
        while len(truth) >= 2 and truth[1].arrival <= at:  # keep the newest arrived by now, and later ones
            truth.popleft()
        newest = truth[0] if truth and truth[0].arrival <= at else None
        since = at - (newest.arrival if newest is not None else self.clock.start)
        if newest is None or since > self.lost_after:
            self.counters["no_ground_truth"] += 1
            if not self._lost:
                self._lost, self._warned = True, False
            if not self._warned and since >= self.lost_after:
                self._warned = True
                what = (f"for {since:.3g} s" if newest is not None else f"yet, {since:.3g} s after the start")
                log.warning("mocap: no ground truth on %s %s: publishing nothing until it comes (the marker is "
                            "lost)", self.source, what)
            return
        if self._lost:
            self._lost = False
            log.info("mocap: ground truth again on %s at capture %d", self.source, k)
        if self.dropped(k):
            self.counters["dropped"] += 1
            return
        self._queue.append((t + self.latency, self.clock.utime(t), self.sample(k, newest.pose)))

    def report(self) -> dict:
        """The counters, the clock, the timing."""
        return {"counters": dict(self.counters), "rate_hz": self.rate, "latency": self.latency,
                "captures": self._k, "in_flight": len(self._queue),
                "clock": {"offset": self.clock.offset, "skew_ppm": self.clock.skew_ppm,
                          "origin_us": self.clock.origin_us},
                "capture_lateness_max": self.capture_lateness_max,
                "publish_lateness_max": self.publish_lateness_max,
                "newest_ground_truth_utime": self.newest_ground_truth_utime}


def warm_up() -> None:
    """Calls the compiled sample once (numba loads it on the first call)."""
    one = np.array([1.0, 0.0, 0.0, 0.0])
    noisy_sample(np.r_[0.0, 0.0, 0.0, one], np.eye(3), np.zeros(3), one, np.zeros(3), one)


class MocapNode:
    """:class:`MocapPublisher` on LCM in real time: the ground truth
    received on ``channels.ground_truth`` (arrival stamped with
    ``time.monotonic()``), the samples published on ``channels.mocap``
    (:func:`~.messages.encode_pose`).  The clock starts when the node is
    made (after :func:`warm_up`).

    Args:
        sensor: the resolved ``robot.sensor``.
        lcm: a ``DrakeLcm``.
        channels: the ground truth's and the mocap's channels.
        offset, skew_ppm: the clock's (:class:`MocapClock`).
        lost_after: as :class:`MocapPublisher`'s.
    """

    def __init__(self, sensor: ResolvedSensor, lcm, channels: Channels, offset: float = 0.0, skew_ppm: float = 0.0,
                 lost_after: float = 0.1, monotonic: Callable[[], float] = time.monotonic):
        self.lcm, self.channels, self._monotonic = lcm, channels, monotonic
        warm_up()  # the kernel's first call loads it (a second or more), before the clock starts
        self.clock = MocapClock(monotonic(), offset, skew_ppm)
        self.publisher = MocapPublisher(sensor, self.clock, self._send, lost_after, source=channels.ground_truth)
        lcm.Subscribe(channels.ground_truth, self._on_message)

    def _on_message(self, data):
        try:
            self.publisher.receive(data, self._monotonic())
        except BaseException:  # noqa: BLE001 - never raise into LCM's C code
            self.publisher.counters["rejected"] += 1

    def _send(self, utime: int, pose) -> None:
        self.lcm.Publish(self.channels.mocap, encode_pose(utime, pose))

    def elapsed(self) -> float:
        return self.clock.elapsed(self._monotonic())

    def run(self, duration: Optional[float] = None, should_stop: Optional[Callable[[], bool]] = None,
            report_period: float = 1.0) -> dict:
        """Captures and publishes until ``duration`` mocap seconds from the
        clock's start (None: for ever) or ``should_stop()``; waits in LCM's
        handler (woken by each message), the last ~1 ms before an event in
        short sleeps.  Returns :meth:`report`."""
        clock, publisher, lcm = self.clock, self.publisher, self.lcm
        end = math.inf if duration is None else clock.monotonic(float(duration))
        next_report = clock.monotonic(report_period)
        while True:
            now = self._monotonic()
            next_event = publisher.advance(min(now, end))
            if now >= end or (should_stop is not None and should_stop()):
                break
            if now >= next_report:
                log.info("mocap: %s", self.summary_line())
                next_report += report_period
            wait = min(next_event, end, next_report) - self._monotonic()
            if wait > 1.5e-3:
                lcm.HandleSubscriptions(int(wait * 1000.0 - 0.5))  # returns early on a message
            elif lcm.HandleSubscriptions(0) == 0 and wait > 0.0:
                time.sleep(min(wait, 2e-4))
        return self.report()

    def summary_line(self) -> str:
        c = self.publisher.counters
        return (f"{self.elapsed():.3f} s, captured {c['captured']}, published {c['published']}, dropped "
                f"{c['dropped']}, no ground truth {c['no_ground_truth']}, ground truth received {c['received']}")

    def report(self) -> dict:
        out = self.publisher.report()
        out["time"] = self.elapsed()
        out["channels"] = {"ground_truth": self.channels.ground_truth, "mocap": self.channels.mocap}
        return out


class ClockAlignment:
    """The map from a sender's stamps (us, its own clock) to the receiver's
    clock (s), estimated from arrival times alone: the lower envelope of
    ``arrival - stamp`` (docs/hardware.md, "Aligning the clocks").

    A sample stamped ``s`` (sender time of its capture ``c`` on the
    receiver's clock, ``s = (1 + skew) c + offset``) arrives at ``a = c + d``,
    ``d >= d_min`` its delay (the sender's latency, the transport, the
    queues).  ``y = a - s`` (both in seconds) then lies on or above the line
    ``d_min - offset - skew c``: the estimate keeps the lowest ``y`` of each
    ``block`` seconds of stamps over the last ``window`` seconds, fits a line
    to those minima (least squares; a constant, their minimum, until they
    span ``window / 4``) and lowers it onto the lowest of them.  So
    :meth:`to_receiver_time` is ``c + d_min - assumed_delay``: the capture
    time once ``assumed_delay`` is the part of ``d_min`` the receiver knows
    (the sender's own latency); the rest, the transport's floor, is the
    estimate's bias (one-way delay cannot be told from offset without a
    round trip).  A point further than ``reset_after`` s from the line (the
    sender restarted) starts the estimate again.

    Args:
        window: seconds of stamps the fit looks at (the skew's drift within
            it is fitted, not a bias).
        block: seconds of stamps per minimum.
        assumed_delay: seconds of ``d_min`` known to the receiver.
        reset_after: a jump (s) that restarts the estimate.
    """

    def __init__(self, window: float = 4.0, block: float = 0.25, assumed_delay: float = 0.0,
                 reset_after: float = 0.5):
        if not (window > 0 and 0 < block <= window and reset_after > 0):
            raise ValueError(f"ClockAlignment: needs window > 0, 0 < block <= window, reset_after > 0; got "
                             f"window={window}, block={block}, reset_after={reset_after}")
        self.window, self.block = float(window), float(block)
        self.assumed_delay, self.reset_after = float(assumed_delay), float(reset_after)
        self.resets = 0
        self._clear()

    def _clear(self):
        self._ref = None  # the first stamp (us): x = (stamp - ref) 1e-6 keeps the microseconds
        self._blocks: deque = deque()  # (block index, x, y) of each block's minimum, in stamp order
        self._a, self._b = 0.0, 0.0  # y(x) = a + b x
        self._x = self._newest = 0.0  # the latest stamp's x, the newest's

    @property
    def ready(self) -> bool:
        """Whether a sample has been seen."""
        return self._ref is not None

    @property
    def skew_ppm(self) -> float:
        """How much faster the sender's clock runs than the receiver's (ppm; 0 until fitted)."""
        return -self._b / (1.0 + self._b) * 1e6

    def update(self, stamp_us: int, arrival_s: float) -> float:
        """Takes a sample stamped ``stamp_us`` that arrived at ``arrival_s``
        (receiver's clock); returns :attr:`offset` (receiver seconds minus
        stamp seconds, at this stamp)."""
        if self._ref is None:
            self._ref = int(stamp_us)
        x = (int(stamp_us) - self._ref) * 1e-6
        y = float(arrival_s) - x
        if self._blocks and abs(y - (self._a + self._b * x)) > self.reset_after:
            self.resets += 1
            self._clear()
            return self.update(stamp_us, arrival_s)
        index = math.floor(x / self.block)
        blocks = self._blocks
        if not blocks or index > blocks[-1][0]:
            blocks.append((index, x, y))
        else:  # this block, or an earlier one (a sample that came out of order)
            for i in range(len(blocks) - 1, -1, -1):
                if blocks[i][0] == index:
                    if y < blocks[i][2]:
                        blocks[i] = (index, x, y)
                    break
        self._x, self._newest = x, max(x, self._newest)
        while len(blocks) > 1 and blocks[0][1] < self._newest - self.window:
            blocks.popleft()
        self._fit()
        return self.offset

    def _fit(self):
        blocks = list(self._blocks)
        ys_all = np.array([b[2] for b in blocks])
        if len(blocks) > 3:  # the newest block is still filling: its minimum is not one yet
            blocks = blocks[:-1]
        xs = np.array([b[1] for b in blocks])
        ys = np.array([b[2] for b in blocks])
        if xs.size >= 3 and xs.max() - xs.min() >= 0.25 * self.window:
            b, a = np.polyfit(xs - xs.mean(), ys, 1)
            a -= b * xs.mean()
            a += float(np.min(ys - (a + b * xs)))  # onto the lowest minimum
        else:
            a, b = float(ys_all.min()), 0.0
        self._a, self._b = float(a), float(b)

    @property
    def offset(self) -> float:
        """Receiver seconds minus stamp seconds at the latest stamp (the
        estimate of ``d_min - assumed_delay`` minus the sender's offset)."""
        if self._ref is None:
            raise RuntimeError("ClockAlignment: no sample yet")
        return self._a + self._b * self._x - self.assumed_delay - self._ref * 1e-6

    def to_receiver_time(self, stamp_us: int) -> float:
        """The receiver's time (s) of the capture stamped ``stamp_us``."""
        if self._ref is None:
            raise RuntimeError("ClockAlignment: no sample yet")
        x = (int(stamp_us) - self._ref) * 1e-6
        return x + self._a + self._b * x - self.assumed_delay

    def to_stamp_us(self, receiver_time: float) -> float:
        """The sender's stamp (us) of receiver time ``receiver_time`` (the
        inverse of :meth:`to_receiver_time`)."""
        if self._ref is None:
            raise RuntimeError("ClockAlignment: no sample yet")
        x = (float(receiver_time) + self.assumed_delay - self._a) / (1.0 + self._b)
        return self._ref + x * 1e6
