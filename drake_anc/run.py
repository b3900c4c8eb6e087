"""Simulates one scenario and collects its logs."""

import time
from dataclasses import dataclass, field
from typing import Callable, Dict, Optional

import numpy as np
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator
from pydrake.systems.framework import EventStatus

from .diagram import ClosedLoop, build_closed_loop
from .kernels import jit
from .scenario import Scenario
from .weight_adaptation import weight_norm


@dataclass
class Divergence:
    """Why a run stopped early."""

    time: float
    signal: str
    value: float
    message: str


@dataclass
class RunResult:
    scenario: Scenario
    logs: Dict[str, np.ndarray]  # "t" and one (samples, size) array per logged port
    wall_time: float
    simulated_time: float
    divergence: Optional[Divergence] = None
    integrator_steps: int = 0
    extras: dict = field(default_factory=dict)

    @property
    def diverged(self) -> bool:
        return self.divergence is not None

    @property
    def realtime_factor(self) -> float:
        return self.simulated_time / self.wall_time if self.wall_time > 0 else float("inf")


#: The longest interval between two checks of the position error (s).
POSITION_CHECK_MAX_PERIOD = 0.01


@jit
def state_checks(x, velocities, phi, lower, upper):
    """The monitor's per-step checks on the diagram's continuous state ``x``
    in one compiled pass.  ``velocities``, ``phi`` are (start, stop) spans of
    ``x`` (empty when absent).  Returns ``(first non-finite index or -1, index
    of the fastest joint in the velocity span, its speed, phi_hat excursion
    past [lower, upper])``."""
    bad = -1
    for i in range(x.size):
        if not np.isfinite(x[i]):
            bad = i
            break
    fastest, speed = 0, 0.0
    for i in range(velocities[1] - velocities[0]):
        s = abs(x[velocities[0] + i])
        if s > speed:
            fastest, speed = i, s
    phi_excursion = 0.0
    for i in range(phi[1] - phi[0]):
        v = x[phi[0] + i]
        phi_excursion = max(phi_excursion, lower[i] - v, v - upper[i])
    return bad, fastest, speed, phi_excursion


class DivergenceMonitor:
    """Simulator monitor: stops the run when a state is NaN/Inf, a joint
    speed exceeds the scenario's ``max_joint_speed`` or the measured position
    error ``|pd - p|`` exceeds ``max_position_error``.

    It runs after every integration step, so it reads the diagram's whole
    continuous state with one copy and slices it (NaN, speed and the
    projection excursions are checked every step); the position error is
    checked once per ``log_period`` or 10 ms, whichever is shorter, so a
    position divergence is reported up to that late."""

    def __init__(self, loop: ClosedLoop):
        self._loop = loop
        self._limit = loop.scenario.max_joint_speed
        self._max_ep = loop.scenario.max_position_error
        sensor, trajectory = loop.subsystem("sensor"), loop.subsystem("trajectory")
        self._p = (sensor, sensor.GetOutputPort("p"))
        self._pd = (trajectory, trajectory.GetOutputPort("pd"))
        diagram = loop.diagram
        # Where each subsystem's continuous state sits in the diagram's: set the
        # diagram's state to 0, 1, 2, ... on a probe context and read it back.
        probe = diagram.CreateDefaultContext()
        probe.SetContinuousState(np.arange(probe.num_continuous_states(), dtype=float))

        def span(system):
            index = system.GetMyContextFromRoot(probe).get_continuous_state_vector().CopyToVector()
            start = int(index[0]) if index.size else 0
            assert np.array_equal(index, np.arange(start, start + index.size))
            return slice(start, start + index.size)

        labels = {"plant": "plant state", "estimator": "phi_hat", "weight_adaptation": "W_hat"}
        self._watched = [(span(diagram.GetSubsystemByName(name)), label) for name, label in labels.items()
                         if diagram.HasSubsystemNamed(name)]
        plant = span(loop.plant)
        none = (0, 0)
        self._velocities = (plant.start + loop.plant.num_positions(), plant.stop)
        # The projection sets of the adaptive states, for their excursions.
        self._phi, self._lower, self._upper = none, np.zeros(0), np.zeros(0)
        self._weights, self._weight_gain, self._weight_bound = None, 1.0, 1.0
        self.excursions = {}
        if diagram.HasSubsystemNamed("estimator"):
            est = diagram.GetSubsystemByName("estimator")
            part = span(est)
            self._phi, self._lower, self._upper = (part.start, part.stop), *est.box
            self.excursions["max_phi_hat_state_excursion_m"] = 0.0
        if diagram.HasSubsystemNamed("weight_adaptation"):
            w = diagram.GetSubsystemByName("weight_adaptation")
            part = span(w)
            self._weights, (self._weight_gain, self._weight_bound) = part, w.bound
            self.excursions["max_Lw_state_excursion_relative"] = 0.0
        self.divergence: Optional[Divergence] = None
        # |pd - p| needs the sensor and the trajectory at the new state, a
        # derivative evaluation's worth of work the integrator does not reuse:
        # it is checked once per log period (at most 10 ms) instead of after
        # every step.
        self._position_check_period = min(loop.scenario.log_period, POSITION_CHECK_MAX_PERIOD)
        self._next_position_check = -np.inf

    def __call__(self, root_context):
        x = root_context.get_continuous_state_vector().CopyToVector()
        bad, i, speed, phi_excursion = state_checks(x, self._velocities, self._phi, self._lower, self._upper)
        if bad >= 0:
            for part, signal in self._watched:
                if part.start <= bad < part.stop:
                    j = bad - part.start
                    return self._stop(root_context, signal, float(x[bad]), f"{signal}[{j}] is {x[bad]}")
            return self._stop(root_context, "state", float(x[bad]), f"continuous state [{bad}] is {x[bad]}")
        e = self.excursions
        if "max_phi_hat_state_excursion_m" in e:
            e["max_phi_hat_state_excursion_m"] = max(e["max_phi_hat_state_excursion_m"], phi_excursion)
        if self._weights is not None:
            excess = weight_norm(x[self._weights], self._weight_gain) / self._weight_bound - 1.0
            e["max_Lw_state_excursion_relative"] = max(e["max_Lw_state_excursion_relative"], excess)
        if speed > self._limit:
            v = float(x[self._velocities[0] + i])
            return self._stop(root_context, "joint speed", v,
                              f"|thd[{i}]| = {speed:.4g} rad/s exceeds max_joint_speed = {self._limit}")
        t = root_context.get_time()
        if t < self._next_position_check:
            return EventStatus.Succeeded()
        self._next_position_check = t + self._position_check_period
        (sensor, p), (trajectory, pd) = self._p, self._pd
        ep = np.linalg.norm(pd.Eval(trajectory.GetMyContextFromRoot(root_context))
                            - p.Eval(sensor.GetMyContextFromRoot(root_context)))
        if ep > self._max_ep:
            return self._stop(root_context, "position error", float(ep),
                              f"|pd - p| = {ep:.4g} m exceeds max_position_error = {self._max_ep}")
        return EventStatus.Succeeded()

    def _stop(self, root_context, signal, value, message):
        t = root_context.get_time()
        self.divergence = Divergence(time=t, signal=signal, value=value, message=f"t = {t:.4f} s: {message}")
        return EventStatus.ReachedTermination(self._loop.diagram, self.divergence.message)


def simulate(scenario: Scenario, meshcat=None, record: bool = False,
             progress: Optional[Callable[[float], None]] = None, true_phi=None,
             chunks: int = 200) -> RunResult:
    """Builds and runs one scenario.

    Args:
        meshcat: if given, visualise the run there (and record it if ``record``).
        progress: called with the simulated time after each of ``chunks`` slices.
    Returns the logs up to the end, or up to the divergence if the run diverged.
    """
    loop = build_closed_loop(scenario, meshcat=meshcat, true_phi=true_phi)
    return simulate_closed_loop(loop, record=record, progress=progress, chunks=chunks)


def simulate_closed_loop(loop: ClosedLoop, record=False, progress=None, chunks=200) -> RunResult:
    s = loop.scenario
    simulator = Simulator(loop.diagram)
    ApplySimulatorConfig(s.simulator, simulator)
    context = simulator.get_mutable_context()
    loop.set_initial_state(context)
    monitor = DivergenceMonitor(loop)
    simulator.set_monitor(monitor)
    if record and loop.visualizer is not None:
        loop.visualizer.StartRecording(set_transforms_while_recording=True)
    start = time.perf_counter()
    simulator.Initialize()
    divergence = None
    for t in np.linspace(0.0, s.duration, chunks + 1)[1:]:
        try:
            simulator.AdvanceTo(float(t))
        except RuntimeError as e:  # integrator gave up (step size underflow, NaN in derivatives, ...)
            now = context.get_time()
            divergence = Divergence(time=now, signal="integrator", value=float("nan"),
                                    message=f"t = {now:.4f} s: {' '.join(str(e).split())}")
            break
        if progress is not None:
            progress(context.get_time())
        if monitor.divergence is not None:
            divergence = monitor.divergence
            break
    wall = time.perf_counter() - start
    if record and loop.visualizer is not None:
        loop.visualizer.StopRecording()
        loop.visualizer.PublishRecording()
    logs = collect_logs(loop, context)
    integrator = simulator.get_integrator()
    return RunResult(scenario=s, logs=logs, wall_time=wall, simulated_time=context.get_time(),
                     divergence=divergence, integrator_steps=integrator.get_num_steps_taken(),
                     extras={
                         "derivative_evaluations": integrator.get_num_derivative_evaluations(),
                         **monitor.excursions,
                     })


def collect_logs(loop: ClosedLoop, root_context) -> Dict[str, np.ndarray]:
    """Logged samples as arrays of shape (samples, size), plus ``t``."""
    logs = {}
    t_ref = None
    for name, logger in loop.loggers.items():
        log = logger.FindLog(root_context)
        t = log.sample_times()
        if t_ref is None:
            t_ref = t
        k = min(len(t_ref), len(t))
        logs[name] = log.data().T.copy()
        t_ref = t_ref[:k]
    k = len(t_ref)
    logs = {name: data[:k] for name, data in logs.items()}
    logs["t"] = t_ref.copy()
    return logs
