"""What the tests of the controller on drake-franka-driver's protocol share:
the Panda with a motion capture, a stand-in motion capture (its own skewed
clock, its latency, the sensor frame, switched off and on), and both sides in
one process over ``memq://`` with injected clocks (deterministic).

Not a test module; imported by those tests (pytest puts their folder on the
path)."""

from __future__ import annotations

import struct
import threading
import time

import numpy as np
from pydrake.lcm import DrakeLcm
from pydrake.math import RigidTransform

from drake_anc.hardware import franka_driver as fd
from drake_anc.hardware.franka_controller import FrankaControllerConfig, FrankaControllerNode
from drake_anc.hardware.messages import encode_pose
from drake_anc.hardware.start_checks import pose_to_transform, transform_to_pose
from drake_anc.resolution.bench import resolve_sensor

#: The Panda at its start pose, no disturbance, no controller section (the
#: driver's own behaviour; 2 s).
PANDA_QUIET = """\
name: panda_quiet
duration: 2.0
robot:
  model: package://example-robot-data/robots/panda_description/urdf/panda.urdf
  end_effector_frame: panda_link8
  initial_positions: [0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.785]
  disturbance_scale: 0.0
"""


#: The Panda (scenarios/panda.yaml's arm and path) with a motion capture at
#: 120 Hz, 8 ms late, its frame 5 mm off the arm's base (the controller does
#: not know it), no noise, no dropouts; the Franka's drives (:func:`panda_mocap`).
PANDA_MOCAP = """\
name: panda_mocap
duration: {duration}
robot:
  model: package://example-robot-data/robots/panda_description/urdf/panda.urdf
  end_effector_frame: panda_link8
  initial_positions: [0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.785]
  disturbance_scale: {disturbance}
  kinematic_parameters: {{initial_estimate: [], lower: [], upper: [], initial_error: 0.3, bound_factors: [0.5, 1.5]}}
  actuation: gravity_excluded
  sensor: {{rate_hz: 120.0, latency: 0.008, frame_offset: [0.003, -0.004, 0.0]}}
  actuators: {{}}
trajectory: !Sinusoid
  relative_to_start: true
  center: [0.03, -0.04, 0.05]
  amplitude: [0.1, 0.1, 0.1]
  frequency: 0.1
  ramp_rate: 0.01
  orientation:
    wxyz: [0.9238795325112867, 0.3826834323650898, 0.0, 0.0]
    rocking_axis: [0.0, 0.0, 1.0]
    rocking_amplitude: 0.3490658503988659
    rocking_frequency: 0.5
controller: !AdaptiveNn
  K1: [4.5, 20.0, 6.0, 19.0, 1.6, 1.6, 0.36]
  robust_bound: [9.5, 20.0, 11.0, 19.5, 5.7, 5.7, 2.7]
  null_space_gain: 1.0
  estimator: {{gain: [2.0]}}
  network: {{enabled: {network}}}
"""


def panda_mocap(duration=3.0, disturbance=0.0, network=False):
    """The Panda with a motion capture; ``network`` off by default (the
    kinematic loop, law (25) and K1 alone), to keep these protocol tests
    short; law (26) behind the Franka's 30 Hz drives is docs/sampling.md's
    "The weight step behind the drive" (unstable before its lag-scaled step)."""
    return PANDA_MOCAP.format(duration=duration, disturbance=disturbance, network=str(bool(network)).lower())


class StandInMocap:
    """A motion capture on its own clock ``c = offset + (1 + skew) r`` (s;
    ``r`` the arm's time): it captures the arm's true pose at ``c = k /
    rate`` (the ground truth of the first robot tick at or after that
    instant), in the sensor frame ``S`` (``X_SE = X_WS^-1 X_WE``), stamps it
    with ``c`` in us and publishes it ``latency`` later (at the first ground
    truth of a robot time at or after it).  ``off(r0, r1)``: nothing is
    captured in between (the process killed)."""

    def __init__(self, sensor_config, lcm, channel="PANDA_MOCAP_POSE", offset=1.234e6, skew_ppm=0.0):
        sensor = resolve_sensor(sensor_config)
        self.X_SW = sensor.X_WS.inverse()
        self.rate, self.latency = sensor_config.rate_hz, sensor_config.latency
        self.lcm, self.channel = lcm, channel
        self.offset, self.speed = float(offset), 1.0 + skew_ppm * 1e-6
        self.next_k = None
        self.queue = []  # (publish robot time, stamp us, pose)
        self.gaps = []
        self.published = []  # (stamp us, robot time captured)

    def off(self, start, end):
        self.gaps.append((start, end))

    def clock(self, r):
        return self.offset + self.speed * r

    def on_ground_truth(self, data):
        utime, count = struct.unpack_from(">qi", data, 8)
        values = np.frombuffer(data, dtype=">f8", count=count, offset=20)
        r = values[7] * 1e-6  # the robot time of this ground truth
        c = self.clock(r)
        if self.next_k is None:
            self.next_k = int(np.ceil(c * self.rate - 1e-9))
        while self.next_k / self.rate <= c + 1e-12:
            capture = self.next_k / self.rate
            self.next_k += 1
            if any(a <= r < b for a, b in self.gaps):
                continue
            X_SE = self.X_SW @ pose_to_transform(values[:7])
            r_capture = (capture - self.offset) / self.speed
            self.queue.append((r_capture + self.latency, int(round(capture * 1e6)), transform_to_pose(X_SE), r))
        while self.queue and self.queue[0][0] <= r + 1e-9:
            _, stamp, pose, r_true = self.queue.pop(0)
            self.published.append((stamp, r_true))
            self.lcm.Publish(self.channel, encode_pose(stamp, pose))

    def subscribe(self, channel="PANDA_GROUND_TRUTH_POSE"):
        self.lcm.Subscribe(channel, self.on_ground_truth)


class InProcess:
    """The simulated Franka (``build_franka_side``, no real time, its
    simulated wall clock and PC jitter) and a :class:`FrankaControllerNode`
    on one ``memq://`` DrakeLcm, with the stand-in motion capture; the
    controller's clock is the arm's time (plus ``clock_offset``) at each
    tick: every message arrives during the tick after it was sent.
    ``drop(k)``: the status of tick k never reaches the controller."""

    def __init__(self, scenario, config=None, driver=None, skew_ppm=0.0, clock_offset=50.0, drop=None):
        self.lcm = DrakeLcm("memq://")
        self.side = fd.build_franka_side(scenario, self.lcm, driver or fd.FrankaDriverConfig(), realtime=False)
        self.now = clock_offset
        self.clock_offset = clock_offset
        self.drop = drop or (lambda k: False)
        cfg = config or FrankaControllerConfig()
        relay = "PANDA_STATUS_RELAYED"
        cfg.channels = type(cfg.channels)(status=relay, command=cfg.channels.command, mocap=cfg.channels.mocap)
        self.node = FrankaControllerNode(scenario, self.lcm, cfg, clock=lambda: self.now)
        self.dropped = 0

        def relay_status(data):
            k = struct.unpack_from(">q", data, len(data) - 9)[0] // 1000  # robot_utime
            if self.drop(k):
                self.dropped += 1
                return
            self.lcm.Publish(relay, data)
        self.lcm.Subscribe("PANDA_STATUS", relay_status)
        self.mocap = StandInMocap(scenario.robot.sensor, self.lcm, skew_ppm=skew_ppm)
        self.mocap.subscribe()

    def run(self, ticks):
        self.side.initialize()
        for _ in range(int(ticks)):
            k = int(self.side.loop.state_vector(self.side.loop_context())[self.side.loop._x.tick])
            self.now = self.clock_offset + k * fd.PERIOD
            if self.side.step() == 0:
                break

    def tool_positions(self):
        """The logged true tool positions in the sensor frame and their times."""
        logs = self.side.logs()
        X_SW = self.mocap.X_SW
        p = np.array([X_SW @ np.asarray(x[:3]) for x in logs["tool_pose"]])
        return logs["t"], p

    def X_SW(self) -> RigidTransform:
        return self.mocap.X_SW


#: The robot's exits a real-time run on a loaded machine may end with: done;
#: its controller's last commands all expired (the controller behind by more
#: than 0.1 s); a reflex of the arm's state (the arm's process catching up
#: faster than real time puts many ticks between a status and its answer, a
#: delay the loop is not stable with).  Never the controller's command: a
#: wrong one, a non-finite one, one beyond a joint's limit.
ROBOT_EXITS = (0, 6, 7)
STATE_REFLEXES = ("joint_velocity_limit", "joint_position_limit", "collision")


def check_robot_outcome(code, report, err, ticks):
    """What a real-time Franka run may end with on a loaded machine
    (:data:`ROBOT_EXITS`), and the counts that must hold whatever."""
    assert code in ROBOT_EXITS, err
    assert report["diverged"] is None and report["counters"]["undecodable"] == 0
    ended = report["control_ended"]
    if code == 7:
        assert ended is not None and ended["reason"] in STATE_REFLEXES, ended
    else:
        assert ended is None
        assert (report["controller_lost"] is not None) == (code == 6)
    c = report["counters"]
    done = c["command_ticks"] + c["damping_ticks"]  # every tick the arm ran (its own clock)
    if ended is None:
        assert done == ticks, c
        assert c["command_ticks"] > 50
    else:  # up to the tick that ended it
        assert abs(done - report["time"] / 1e-3) <= 2, (c, report["time"])
        # A state reflex can come early: on CI's 2-core runner at 0.59 s, after
        # 8 commands (docs/hardware.md, "Three terminals": the answers come
        # ticks late there).  The loop ran: commands came and were applied.
        assert c["received"] >= 1 and c["command_ticks"] >= 1, c


class StdoutLines:
    """The lines a process writes to its stdout (``stdout=PIPE``, text),
    read on a thread: a test waits for one (:meth:`wait_for`: the
    controller's "ready", its diagram built and warmed up) and still has
    them all at the end (:meth:`text`)."""

    def __init__(self, proc):
        self.proc, self.lines = proc, []
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self):
        with self.proc.stdout:  # closed at its end (the process ended)
            for line in self.proc.stdout:
                self.lines.append(line)

    def wait_for(self, text, timeout=120.0):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if any(text in line for line in list(self.lines)):
                return
            if self.proc.poll() is not None and not self._thread.is_alive():
                raise AssertionError(f"the process ended (exit {self.proc.returncode}) before {text!r}")
            time.sleep(0.05)
        raise AssertionError(f"no {text!r} within {timeout:g} s")

    def text(self, timeout=30.0) -> str:
        """Everything it wrote, once it has ended (raises if its output has not ended by ``timeout``)."""
        self._thread.join(timeout)
        if self._thread.is_alive():
            raise AssertionError(f"the process's output did not end within {timeout:g} s")
        return "".join(self.lines)
