"""Simulates one closed loop: Drake's Simulator, a divergence monitor, the logs."""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable, Dict, Optional

import numpy as np
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator
from pydrake.systems.framework import EventStatus

from .closed_loop import ClosedLoop, build_closed_loop
from .core.jit import jit
from .resolution import ResolvedScenario
from .scenario import Scenario


@dataclass
class Divergence:
    """Why a run stopped early."""

    time: float
    signal: str
    value: float
    message: str


@dataclass
class RunResult:
    """What one run gave: the logs (up to a divergence, if any) and its cost."""

    resolved: ResolvedScenario
    logs: Dict[str, np.ndarray]  # "t" and one (samples, size) array per logged signal
    wall_time: float  # Initialize and AdvanceTo, the kernels already compiled
    simulated_time: float
    controller: str  # the controller variant's name
    trajectory: dict  # which path ran (ClosedLoop.trajectory_description)
    divergence: Optional[Divergence] = None
    integrator_steps: int = 0
    derivative_evaluations: int = 0
    startup_time: float = 0.0  # the warm-up before the timed run (kernel compilation on a first run)

    @property
    def scenario(self) -> Scenario:
        return self.resolved.scenario

    @property
    def diverged(self) -> bool:
        return self.divergence is not None

    @property
    def realtime_factor(self) -> float:
        return self.simulated_time / self.wall_time if self.wall_time > 0 else float("inf")


@jit
def plant_check(x, n, max_speed):
    """``(index of the first non-finite entry or -1, index of the fastest
    joint, its signed speed)`` of a plant state ``[theta; thd]``."""
    for i in range(x.size):
        if not np.isfinite(x[i]):
            return i, 0, 0.0
    fastest, speed = 0, 0.0
    for i in range(n, x.size):
        if abs(x[i]) > abs(speed):
            fastest, speed = i - n, x[i]
    return -1, fastest, speed


#: The longest interval between two checks of the position error (s).
POSITION_CHECK_MAX_PERIOD = 0.01


class DivergenceMonitor:
    """Simulator monitor: stops the run when the plant's state is NaN/Inf, a
    joint speed exceeds ``max_joint_speed`` or the measured position error
    ``|pd - p|`` exceeds ``max_position_error``.

    It runs after every step and reads the plant's state only (continuous, or
    discrete for a fixed-rate run): a NaN anywhere in the controller reaches
    the torque and so the joint speeds within a step.  The position error is
    checked once per ``log_period`` or 10 ms, whichever is shorter (it needs
    the sensor and the trajectory at the new state), so a position
    divergence is reported up to that late."""

    def __init__(self, loop: ClosedLoop, root_context):
        s = loop.scenario
        self._loop = loop
        self._limit = s.max_joint_speed
        self._max_ep = s.max_position_error
        station = loop.diagram.GetSubsystemByName("station")
        self._station_context = station.GetMyContextFromRoot(root_context)
        self._pose = station.GetOutputPort("measured_pose")
        self._reference = loop.trajectory.GetOutputPort("reference")
        self._trajectory_context = loop.trajectory.GetMyContextFromRoot(root_context)
        plant = loop.plant
        self._plant_context = plant.GetMyContextFromRoot(root_context)
        self._discrete = plant.time_step() > 0
        self._n = plant.num_positions()
        self.divergence: Optional[Divergence] = None
        self._position_check_period = min(s.log_period, POSITION_CHECK_MAX_PERIOD)
        self._next_position_check = -np.inf

    def _plant_state(self):
        c = self._plant_context
        if self._discrete:
            return c.get_discrete_state(0).get_value()
        return c.get_continuous_state_vector().CopyToVector()

    def __call__(self, root_context):
        x = self._plant_state()
        bad, i, speed = plant_check(x, self._n, self._limit)
        if bad >= 0:
            name = f"theta[{bad}]" if bad < self._n else f"thd[{bad - self._n}]"
            return self._stop(root_context, "plant state", float(x[bad]), f"{name} is {x[bad]}")
        if abs(speed) > self._limit:
            return self._stop(root_context, "joint speed", float(speed),
                              f"|thd[{i}]| = {abs(speed):.4g} rad/s exceeds max_joint_speed = {self._limit}")
        t = root_context.get_time()
        if t < self._next_position_check:
            return EventStatus.Succeeded()
        self._next_position_check = t + self._position_check_period
        ep = np.linalg.norm(self._reference.Eval(self._trajectory_context)[:3]
                            - self._pose.Eval(self._station_context)[:3])
        if not np.isfinite(ep) or ep > self._max_ep:
            return self._stop(root_context, "position error", float(ep),
                              f"|pd - p| = {ep:.4g} m exceeds max_position_error = {self._max_ep}")
        return EventStatus.Succeeded()

    def _stop(self, root_context, signal, value, message):
        t = root_context.get_time()
        if self.divergence is None:  # the first is the report (the simulator may call again)
            self.divergence = Divergence(time=t, signal=signal, value=value, message=f"t = {t:.4f} s: {message}")
        return EventStatus.ReachedTermination(self._loop.diagram, self.divergence.message)


def warm_up(loop: ClosedLoop, seconds=2e-3) -> float:
    """Runs the first ``seconds`` of the loop on a scratch context (every
    event, derivative and output a run evaluates), so that the compiled
    kernels are compiled, or loaded from the cache, before the timed run;
    returns the wall seconds it took."""
    start = time.perf_counter()
    simulator = Simulator(loop.diagram, loop.diagram.CreateDefaultContext())
    ApplySimulatorConfig(loop.scenario.simulator, simulator)
    simulator.Initialize()
    simulator.AdvanceTo(min(seconds, loop.scenario.duration))
    return time.perf_counter() - start


def simulate(resolved: ResolvedScenario, meshcat=None, record: bool = False,
             progress: Optional[Callable[[float], None]] = None, chunks: int = 200,
             trajectory=None, command_ages=None) -> RunResult:
    """Builds and runs one resolved scenario.

    Args:
        resolved: ``drake_anc.resolve(scenario)``.
        meshcat: if given, visualise the run there (and record it if ``record``).
        progress: called with the simulated time after each of ``chunks`` slices.
        trajectory: a user-written trajectory system (``build_closed_loop``).
        command_ages: a driver's recorded command delays to replay (``build_closed_loop``).
    Returns:
        The :class:`RunResult`: the logs up to the end, or up to the
        divergence if the run diverged.
    """
    loop = build_closed_loop(resolved, meshcat=meshcat, trajectory=trajectory, command_ages=command_ages)
    return simulate_closed_loop(loop, record=record, progress=progress, chunks=chunks)


def simulate_closed_loop(loop: ClosedLoop, record=False, progress=None, chunks=200, warm=True) -> RunResult:
    """Runs a built closed loop.

    Args:
        loop: ``build_closed_loop(resolved)``.
        record: record the run in the loop's Meshcat (when it has one).
        progress: called with the simulated time after each of ``chunks`` slices.
        warm: run :func:`warm_up` first (the kernels compiled before the timed run).

    A station with a payload to pick up (``robot.pickup``) is advanced to its
    time exactly and the payload's mass set there (``RobotStation.pickup``).

    Returns:
        The :class:`RunResult`, up to a divergence if the run diverged.
    """
    s = loop.scenario
    startup = warm_up(loop) if warm else 0.0
    simulator = Simulator(loop.diagram)
    ApplySimulatorConfig(s.simulator, simulator)
    context = simulator.get_mutable_context()
    monitor = DivergenceMonitor(loop, context)
    simulator.set_monitor(monitor)
    if record and loop.visualizer is not None:
        loop.visualizer.StartRecording(set_transforms_while_recording=True)
    start = time.perf_counter()
    divergence = None
    pickup = getattr(loop.station, "pickup", None)  # (time, mass); a hardware station has none
    try:
        simulator.Initialize()
        for t in np.linspace(0.0, s.duration, chunks + 1)[1:] if monitor.divergence is None else []:
            if pickup is not None and pickup[0] <= t:
                simulator.AdvanceTo(pickup[0])
                if monitor.divergence is not None:
                    divergence = monitor.divergence
                    break
                loop.station.set_payload_mass(context, pickup[1])
                pickup = None
            simulator.AdvanceTo(float(t))
            if progress is not None:
                progress(context.get_time())
            if monitor.divergence is not None:
                divergence = monitor.divergence
                break
    except RuntimeError as e:  # the integrator gave up (step size underflow, NaN in derivatives, ...)
        now = context.get_time()
        divergence = Divergence(time=now, signal="integrator", value=float("nan"),
                                message=f"t = {now:.4f} s: {' '.join(str(e).split())}")
    if divergence is None and monitor.divergence is not None:
        divergence = monitor.divergence
    wall = time.perf_counter() - start
    if record and loop.visualizer is not None:
        loop.visualizer.StopRecording()
        loop.visualizer.PublishRecording()
    logs = loop.logs(context)
    integrator = simulator.get_integrator()
    return RunResult(resolved=loop.resolved, logs=logs, wall_time=wall, simulated_time=context.get_time(),
                     controller=loop.controller_kind, trajectory=loop.trajectory_description,
                     divergence=divergence, integrator_steps=integrator.get_num_steps_taken(),
                     derivative_evaluations=integrator.get_num_derivative_evaluations(), startup_time=startup)
