"""The benchmark's measurements: what the diagram costs, against baselines
measured in the same run (medians of ``repeats`` runs, ratios, never absolute
targets; the list: docs/blocks.md).  Nothing here asserts on a timing;
``report`` formats, ``apps/benchmark.py`` writes.
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
import time
from dataclasses import asdict, dataclass
from importlib import metadata
from pathlib import Path
from typing import Callable, Dict, List, Optional, Sequence, Tuple

import numpy as np
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator, SimulatorConfig
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput, Multiplexer

from ...closed_loop import build_closed_loop
from ...controller.estimator import KinematicParameterEstimator
from ...controller.torque_controller import AdaptiveNeuralTorqueController
from ...controller.weight_adaptation import RbfWeightAdaptation
from ...core.layout import POSE_SIZE, REFERENCE_SIZE
from ...outputs.metrics import STEADY_AFTER, tracking_metrics
from ...paths import PACKAGE
from ...resolution import ResolvedScenario, resolve, resolve_robot
from ...resolution.gains import arm_loop, loop_stiffness, scenario_path, section_v_reference
from ...run import simulate_closed_loop
from ...scenario import load_scenario
from ..profiling import profile_systems
from ..reference_loop import ReferenceLoop, simulate_reference

#: The fixed-rate rows: label, scenario YAML.
SAMPLED_CASES = (
    ("2 kHz", "controller: !AdaptiveNn {sample_rate_hz: 2000}"),
    ("1 kHz, rate-aware robust term", "controller: !AdaptiveNn {sample_rate_hz: 1000, rate_aware_robust_term: true}"),
    ("1 kHz, unstable (forced)", "controller: !AdaptiveNn {sample_rate_hz: 1000, allow_unstable_sampling: true}"),
)

#: Integrators compared on continuous Section V, after the default scenario's,
#: against a tight reference (``INTEGRATOR_REFERENCE``).
INTEGRATOR_CASES = (
    "{integration_scheme: runge_kutta3, accuracy: 1.0e-3, max_step_size: 0.001}",
    "{integration_scheme: bogacki_shampine3, accuracy: 1.0e-4, max_step_size: 0.001}",
    "{integration_scheme: runge_kutta5, accuracy: 1.0e-4, max_step_size: 0.002}",
    "{integration_scheme: runge_kutta2, max_step_size: 0.0005, use_error_control: false}",
    "{integration_scheme: explicit_euler, max_step_size: 0.0005, use_error_control: false}",
)
INTEGRATOR_REFERENCE = "{integration_scheme: runge_kutta5, accuracy: 1.0e-10, max_step_size: 0.0005}"

#: Other arms, by shipped scenario, against the PUMA's Section V.
ARM_SCENARIOS = ("ur5", "panda")

_ROBOTS = "package://example-robot-data/robots/"
_UR_START = "[0.0, -1.2, 1.6, -1.97, -1.57, 0.0]"
# The UR3 is half the UR5's size: from the UR5's start pose the default path
# stretches its elbow straight (the reach warning; docs/arms.md), so its
# elbow starts more bent (the tool pointing down as well).
_UR3_START = "[0.0, -1.6, 2.2, -2.17, -1.57, 0.0]"


def arm_recipe(model: str, frame: str, start: str) -> str:
    """The recipe of docs/arms.md as YAML: only the model, its end-effector
    frame and the start pose written (everything else follows the arm)."""
    return f"robot:\n  model: {model}\n  end_effector_frame: {frame}\n  initial_positions: {start}\n"


#: Other arms from the recipe alone (label, YAML; docs/arms.md): the
#: example-robot-data arms of six or more joints, and two it refuses.
ARM_RECIPES = (
    ("UR3 (ur3_robot.urdf; tool0)", arm_recipe(_ROBOTS + "ur_description/urdf/ur3_robot.urdf", "tool0", _UR3_START)),
    ("UR3 (ur3_gripper.urdf; tool0)",
     arm_recipe(_ROBOTS + "ur_description/urdf/ur3_gripper.urdf", "tool0", _UR3_START)),
    ("UR5 (ur5_robot.urdf; tool0)", arm_recipe(_ROBOTS + "ur_description/urdf/ur5_robot.urdf", "tool0", _UR_START)),
    ("UR5 (ur5_gripper.urdf; tool0)",
     arm_recipe(_ROBOTS + "ur_description/urdf/ur5_gripper.urdf", "tool0", _UR_START)),
    ("UR10 (ur10_robot.urdf; tool0)",
     arm_recipe(_ROBOTS + "ur_description/urdf/ur10_robot.urdf", "tool0", _UR_START)),
    ("Panda (panda.urdf, hand locked; panda_link8)", arm_recipe(
        _ROBOTS + "panda_description/urdf/panda.urdf", "panda_link8", "[0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.785]")),
    ("xArm7 (xarm7.urdf; link7)",
     arm_recipe(_ROBOTS + "xarm_description/urdf/xarm7.urdf", "link7", "[0.0, -0.5, 0.0, 0.8, 0.0, 1.3, 0.0]")),
    ("Unitree z1 (z1.urdf, gripper locked; link06)",
     arm_recipe(_ROBOTS + "z1_description/urdf/z1.urdf", "link06", "[0.0, 1.5, -1.0, -0.54, 0.0, 0.0]")),
    ("Kinova Jaco2 (kinova.urdf; j2s6s200_end_effector)",
     arm_recipe(_ROBOTS + "kinova_description/robots/kinova.urdf", "j2s6s200_end_effector",
                "[0.0, 2.9, 1.3, 4.2, 1.4, 0.0]")),
    ("SO-100 (so100.urdf; gripper)",
     arm_recipe(_ROBOTS + "so_arm_description/urdf/so100.urdf", "gripper", "[0.0, 0.0, 0.0, 0.0, 0.0]")),
)
#: Logged configurations of an arm's run at which its loop's lambda_max is computed.
ARM_RUN_SAMPLES = 201


@dataclass
class BenchmarkConfig:
    sim_seconds: float = 2.0
    repeats: int = 3
    # RK4 steps tried for the plain loop, coarsest first; each divides log_period.
    steps: Sequence[float] = (1.0e-3, 0.5e-3, 0.25e-3, 0.125e-3)
    # Cross-check tolerance on e1, relative to its peak (tests/studies/test_reference_loop.py).
    tolerance: float = 1.0e-6
    latency_calls: int = 2000
    derivative_calls: int = 300
    node_counts: Sequence[int] = (16, 64, 256, 1024)
    arms: Sequence[str] = ARM_SCENARIOS
    arm_recipes: Sequence[Tuple[str, str]] = ARM_RECIPES  # (label, YAML)
    # Simulated seconds of each arm row (and of Section V's, their reference):
    # the error after 5 s needs a run of 10 s at least.
    arm_seconds: float = 20.0
    arms_only: bool = False  # Section V and the arm rows only
    compare_with: Optional[str] = None  # an older checkout to time in the same run
    quick: bool = False

    @classmethod
    def quick_config(cls) -> "BenchmarkConfig":
        """Tiny sizes, to check the harness end to end (figures meaningless)."""
        return cls(sim_seconds=0.05, repeats=1, steps=(1.0e-3, 0.5e-3), latency_calls=30, derivative_calls=10,
                   node_counts=(16, 64), arms=(), arm_recipes=(), arm_seconds=0.05, quick=True)


def _median(values) -> float:
    return float(np.median(np.asarray(values, dtype=float)))


def relative_difference(a: Dict[str, np.ndarray], b: Dict[str, np.ndarray], name: str) -> float:
    """``max_t |a - b|_inf / max_t |b|_inf`` over the common samples."""
    k = min(len(a["t"]), len(b["t"]))
    return float(np.abs(a[name][:k] - b[name][:k]).max() / np.abs(b[name][:k]).max())


def machine_info() -> dict:
    cpu = "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:
        usable = os.cpu_count()

    def version(name):
        try:
            return metadata.version(name)
        except metadata.PackageNotFoundError:
            return "not installed"

    return {"nproc": usable, "cpu_count": os.cpu_count(), "cpu_model": cpu, "python": platform.python_version(),
            "drake": version("drake"), "numpy": version("numpy"), "numba": version("numba"),
            "platform": platform.platform()}


def load_average():
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:
        return None


def _scenario(cfg, extra=""):
    return load_scenario(data=f"duration: {cfg.sim_seconds!r}\n{extra}\n")


def timed_runs(scenario, repeats, log, label):
    """``repeats`` runs of a scenario (or of a resolved one): per-run figures
    and the first run's logs."""
    resolved = scenario if isinstance(scenario, ResolvedScenario) else resolve(scenario)
    runs, logs = [], None
    for i in range(repeats):
        closed = build_closed_loop(resolved)
        cpu = time.process_time()
        r = simulate_closed_loop(closed)  # its wall_time spans Initialize and AdvanceTo, after the warm-up
        cpu = time.process_time() - cpu
        if r.diverged:
            raise RuntimeError(f"{label} diverged: {r.divergence.message}")
        runs.append({"wall_s": r.wall_time, "cpu_s": cpu, "simulated_s": r.simulated_time,
                     "steps": r.integrator_steps, "derivative_evaluations": r.derivative_evaluations,
                     "startup_s": r.startup_time})
        logs = logs if logs is not None else r.logs
        log(f"  {label} run {i + 1}/{repeats}: {r.wall_time:.2f} s wall for {r.simulated_time:g} s")
    return runs, logs


def _per_sim_second(runs, key):
    return _median([r[key] / r["simulated_s"] for r in runs])


# ---------------------------------------------------------------- the floor

def floor_run(scenario, steps, duration):
    """The floor: the closed loop with every Python system replaced by a C++
    constant source of the same size -- the same station plant (with its
    scene graph), the same one-port log at the same period, the same
    integrator -- stepped ``steps`` times at a fixed step over ``duration``
    (the diagram's own step count).  What the diagram would cost if the
    controller, the sensor, the friction and the trajectory were free.
    Returns (wall seconds, derivative evaluations)."""
    robot = resolve_robot(scenario.robot)
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlantSceneGraph(builder, 0.0)
    robot.add_to_plant(plant)
    plant.Finalize()
    plant.SetDefaultPositions(robot.initial_positions)
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, robot.initial_positions)
    n = plant.num_velocities()
    actuation = builder.AddSystem(ConstantVectorSource(-plant.CalcGravityGeneralizedForces(context)))
    builder.Connect(actuation.get_output_port(), plant.get_actuation_input_port())
    force = builder.AddSystem(ConstantVectorSource(np.zeros(n)))
    builder.Connect(force.get_output_port(), plant.get_applied_generalized_force_input_port())
    sizes = [2 * n, POSE_SIZE, REFERENCE_SIZE, n]  # plant state, a pose, a reference, a torque: what the log stacks
    mux = builder.AddSystem(Multiplexer(sizes))
    builder.Connect(plant.get_state_output_port(), mux.get_input_port(0))
    for i, size in enumerate(sizes[1:], start=1):
        builder.Connect(builder.AddSystem(ConstantVectorSource(np.zeros(size))).get_output_port(), mux.get_input_port(i))
    LogVectorOutput(mux.get_output_port(), builder, publish_period=scenario.log_period)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    ApplySimulatorConfig(SimulatorConfig(integration_scheme=scenario.simulator.integration_scheme,
                                         max_step_size=duration / steps, use_error_control=False), simulator)
    simulator.Initialize()
    start = time.perf_counter()
    simulator.AdvanceTo(duration)
    wall = time.perf_counter() - start
    return wall, simulator.get_integrator().get_num_derivative_evaluations()


# ---------------------------------------------------------------- continuous time

def bench_continuous(cfg: BenchmarkConfig, log=print) -> dict:
    scenario = _scenario(cfg)
    runs, diagram_logs = timed_runs(scenario, cfg.repeats, log, "diagram")
    steps = int(_median([r["steps"] for r in runs]))
    floor = []
    for i in range(cfg.repeats):
        wall, evaluations = floor_run(scenario, steps, cfg.sim_seconds)
        floor.append({"wall_s": wall, "derivative_evaluations": evaluations})
    floor_us = _median([f["wall_s"] / f["derivative_evaluations"] * 1e6 for f in floor])
    log(f"  floor (plant + integrator, C++ only, {steps} fixed steps): {floor_us:.1f} us per evaluation")

    resolved = resolve(scenario)
    loop = ReferenceLoop(resolved)
    search, chosen, chosen_result = [], None, None
    for step in cfg.steps:
        r = simulate_reference(resolved, step, duration=cfg.sim_seconds, log_states=True, loop=loop)
        entry = {"step_s": step, "wall_s": r.wall_time, "cpu_s": r.cpu_time, "diverged": r.diverged,
                 "derivative_evaluations": r.derivative_evaluations}
        if r.diverged is None:
            entry["e1_max_difference_relative"] = relative_difference(r.logs, diagram_logs, "e1")
            entry["e1_max_difference"] = float(np.abs(r.logs["e1"] - diagram_logs["e1"]).max())
        search.append(entry)
        log(f"  plain RK4 h = {step * 1e3:g} ms: {r.wall_time:.2f} s wall, e1 differs from the diagram's by "
            f"{entry.get('e1_max_difference_relative', float('nan')):.2e} of its peak")
        chosen, chosen_result = step, r
        if r.diverged is None and entry["e1_max_difference_relative"] <= cfg.tolerance:
            break
    matched = search[-1].get("e1_max_difference_relative", np.inf) <= cfg.tolerance
    walls, cpus = [chosen_result.wall_time], [chosen_result.cpu_time]
    for _ in range(cfg.repeats - 1):
        r = simulate_reference(resolved, chosen, duration=cfg.sim_seconds, loop=loop)
        walls.append(r.wall_time)
        cpus.append(r.cpu_time)
    wall = _per_sim_second(runs, "wall_s")
    evals = _per_sim_second(runs, "derivative_evaluations")
    baseline_wall = _median(walls) / chosen_result.simulated_time
    us = wall / evals * 1e6
    return {
        "sim_seconds": cfg.sim_seconds,
        "diagram": {
            "integrator": {"scheme": scenario.simulator.integration_scheme, "accuracy": scenario.simulator.accuracy,
                           "max_step_size": scenario.simulator.max_step_size,
                           "use_error_control": scenario.simulator.use_error_control},
            "wall_s_per_sim_s": wall, "cpu_s_per_sim_s": _per_sim_second(runs, "cpu_s"),
            "realtime_factor": 1.0 / wall, "derivative_evaluations_per_sim_s": evals,
            "steps_per_sim_s": _per_sim_second(runs, "steps"), "us_per_derivative_evaluation": us,
            "startup_s": [r["startup_s"] for r in runs], "runs": runs,
        },
        "floor": {"fixed_steps": steps, "us_per_derivative_evaluation": floor_us, "runs": floor,
                  "ratio_diagram_to_floor": us / floor_us},
        "baseline": {
            "step_s": chosen, "matched_within_tolerance": bool(matched), "tolerance_e1_relative": cfg.tolerance,
            "wall_s_per_sim_s": baseline_wall, "realtime_factor": 1.0 / baseline_wall,
            "us_per_derivative_evaluation": (baseline_wall * chosen_result.simulated_time
                                             / chosen_result.derivative_evaluations * 1e6),
            "runs_wall_s": walls, "step_search": search,
        },
        "ratio_diagram_to_baseline": wall / baseline_wall,
        "_reference_logs": chosen_result.logs, "_diagram_logs": diagram_logs, "_loop": loop,
    }


# ---------------------------------------------------------------- fixed rate

def bench_sampled(cfg: BenchmarkConfig, continuous_logs, continuous_wall, log=print) -> dict:
    rows = []
    ep_cont = np.linalg.norm(continuous_logs["pd"] - continuous_logs["p"], axis=1)
    for label, extra in SAMPLED_CASES:
        resolved = resolve(_scenario(cfg, extra))
        runs, logs = timed_runs(resolved, cfg.repeats, log, f"sampled {label}")
        ep = np.linalg.norm(logs["pd"] - logs["p"], axis=1)
        k = min(len(ep), len(ep_cont))
        rule = resolved.sampling  # the resolved controller's (the scenario's K1 left out is filled in there)
        wall = _per_sim_second(runs, "wall_s")
        t, tau = logs["t"], logs["tau"]
        ripple = float(tau[t > t[-1] / 2, 3:].std(axis=0).max())  # chatter shows on the wrist
        rows.append({"case": label, "wall_s_per_sim_s": wall, "realtime_factor": 1.0 / wall,
                     "ratio_to_continuous": wall / continuous_wall, "h_lambda": rule.h_lambda,
                     "robust_slope_Nm_s_per_rad": rule.robust_slope, "effective_epsilon": rule.effective_epsilon,
                     "wrist_torque_ripple_Nm": ripple,
                     "position_error_rms_m": float(np.sqrt(np.mean(ep ** 2))),
                     "continuous_position_error_rms_m": float(np.sqrt(np.mean(ep_cont[:k] ** 2))),
                     "max_position_error_difference_m": float(np.abs(ep[:k] - ep_cont[:k]).max())})
    return {"rows": rows}


# ---------------------------------------------------------------- latency

def _percentiles(samples_ns):
    us = np.asarray(samples_ns, dtype=float) / 1e3
    return {"median_us": float(np.median(us)), "p99_us": float(np.percentile(us, 99))}


def _time_calls(fn: Callable[[int], object], calls: int) -> List[int]:
    out = []
    clock = time.perf_counter_ns
    for i in range(calls):
        t0 = clock()
        fn(i)
        out.append(clock() - t0)
    return out


class FixedRateUpdate:
    """One update of the deployable fixed-rate controller (the paper's blocks
    at 2 kHz): the torque controller's ``tau`` evaluated and the estimator's
    and weight adaptation's periodic updates computed, each block in its own
    context with ``FixValue`` inputs, as a driver loop would call them."""

    def __init__(self, loop: ReferenceLoop, period=5e-4):
        c = loop.scenario.controller
        robot = loop.robot
        self.torque = AdaptiveNeuralTorqueController(
            robot.chain, loop.network, Kp=c.Kp, Kv=c.Kv, K1=np.asarray(c.K1, dtype=float),
            robust_bound=np.asarray(c.robust_bound, dtype=float),
            robust_epsilon=c.robust_epsilon, parameter_box=(robot.lower, robot.upper),
            weight_set=(c.network.gain, c.network.weight_bound), max_condition_number=c.max_condition_number)
        self.estimator = KinematicParameterEstimator(robot.initial_estimate, robot.lower, robot.upper,
                                                     loop.estimator.gain, period=period)
        self.weights = RbfWeightAdaptation(loop.l, loop.n, c.network.gain, c.network.weight_bound, period=period)
        self.ct, self.ce, self.cw = (s.CreateDefaultContext() for s in (self.torque, self.estimator, self.weights))
        self.tau = self.torque.GetOutputPort("tau")
        self.terms = self.torque.GetOutputPort("terms")
        L = self.torque.layout
        self.slices = (L["regression_term"], L["prediction_term"], L["S"], L["e2"], L["feedback_gain"])

    def __call__(self, x_plant, p, q, phi_state, W_state, reference):
        ct = self.ct
        t = self.torque
        t.GetInputPort("joint_state").FixValue(ct, x_plant)
        t.GetInputPort("measured_pose").FixValue(ct, np.concatenate([p, q]))
        t.GetInputPort("reference").FixValue(ct, np.concatenate(reference))
        t.GetInputPort("phi_hat").FixValue(ct, phi_state)
        t.GetInputPort("W_hat").FixValue(ct, W_state)
        tau = self.tau.Eval(ct).copy()
        terms = self.terms.Eval(ct)
        reg, pred, S, e2, gain = (terms[s] for s in self.slices)
        self.ce.SetDiscreteState(phi_state)
        self.estimator.GetInputPort("regression_term").FixValue(self.ce, reg)
        phi_next = self.estimator.EvalUniquePeriodicDiscreteUpdate(self.ce).get_vector().CopyToVector()
        self.cw.SetDiscreteState(W_state)
        self.weights.GetInputPort("S").FixValue(self.cw, S)
        self.weights.GetInputPort("e2").FixValue(self.cw, e2)
        self.weights.GetInputPort("feedback_gain").FixValue(self.cw, gain)  # the normalised step
        W_next = self.weights.EvalUniquePeriodicDiscreteUpdate(self.cw).get_vector().CopyToVector()
        return tau, phi_next, W_next


def _update_inputs(loop: ReferenceLoop, logs) -> list:
    """(x_plant, p, q, phi_state, W_state, reference) at every logged sample."""
    m = loop.m
    out = []
    for k, t in enumerate(logs["t"]):
        adaptive = logs["adaptive_state"][k]
        out.append((logs["plant_state"][k].copy(), logs["p"][k].copy(), logs["q"][k].copy(), adaptive[:m].copy(),
                    adaptive[m:].copy(), tuple(np.array(v, dtype=float) for v in loop.trajectory.evaluate(float(t)))))
    return out


def bench_latency(cfg: BenchmarkConfig, loop: ReferenceLoop, logs, log=print) -> dict:
    inputs = _update_inputs(loop, logs)
    fixed_rate = FixedRateUpdate(loop)
    count = len(inputs)

    def plain(i):
        return loop.controller_update(*inputs[i % count])

    def drake(i):
        return fixed_rate(*inputs[i % count])

    worst = 0.0
    for i in range(min(count, 50)):  # the two paths compute the same torque
        tau_plain = plain(i)[-1]
        worst = max(worst, float(np.abs(tau_plain - drake(i)[0]).max()))
    runs = {"plain": [], "drake": []}
    for r in range(cfg.repeats):
        for name, fn in (("plain", plain), ("drake", drake)):
            fn(0)
            runs[name].append(_percentiles(_time_calls(fn, cfg.latency_calls)))
        log(f"  latency run {r + 1}/{cfg.repeats}: plain {runs['plain'][-1]['median_us']:.0f} us, fixed-rate "
            f"blocks {runs['drake'][-1]['median_us']:.0f} us (median)")
    out = {"calls_per_run": cfg.latency_calls, "distinct_inputs": count, "max_abs_tau_difference": worst}
    for name in runs:
        out[name] = {key: _median([r[key] for r in runs[name]]) for key in ("median_us", "p99_us")}
        out[name]["runs"] = runs[name]
    out["ratio_median"] = out["drake"]["median_us"] / out["plain"]["median_us"]
    return out


# ---------------------------------------------------------------- node count

def _derivative_caller(l, cfg, logs, rng):
    scenario = _scenario(cfg, f"controller: !AdaptiveNn {{network: {{num_nodes: {int(l)}}}}}")
    closed = build_closed_loop(resolve(scenario))
    diagram = closed.diagram
    context = diagram.CreateDefaultContext()
    derivatives = diagram.AllocateTimeDerivatives()
    est, w = closed.subsystem("estimator"), closed.subsystem("weight_adaptation")
    n = closed.robot.n
    states = []
    for k in np.linspace(0, len(logs["t"]) - 1, 8).astype(int):
        closed.plant.SetPositionsAndVelocities(closed.plant.GetMyMutableContextFromRoot(context),
                                               logs["plant_state"][k])
        est.GetMyMutableContextFromRoot(context).SetContinuousState(logs["phi_hat"][k])
        w.GetMyMutableContextFromRoot(context).SetContinuousState(0.05 * rng.standard_normal(int(l) * n))
        states.append((float(logs["t"][k]), context.get_continuous_state_vector().CopyToVector()))

    def call(i):
        t, x = states[i % len(states)]
        context.SetTimeAndContinuousState(t + 1e-9 * i, x)  # a new (t, x), as an integrator stage
        diagram.CalcTimeDerivatives(context, derivatives)
    return call


def bench_node_count(cfg: BenchmarkConfig, logs, log=print) -> dict:
    """All node counts are built first and measured interleaved, one batch of
    calls per node count per repeat, so a change of machine load during the
    sweep does not masquerade as a cost of ``l``."""
    rng = np.random.default_rng(0)
    callers = {int(l): _derivative_caller(l, cfg, logs, rng) for l in cfg.node_counts}
    runs = {l: [] for l in callers}
    for r in range(cfg.repeats):
        for l, call in callers.items():
            call(0)
            runs[l].append(_percentiles(_time_calls(call, cfg.derivative_calls))["median_us"])
        log(f"  run {r + 1}/{cfg.repeats}: " + ", ".join(f"l = {l}: {runs[l][-1]:.0f} us" for l in callers))
    rows = [{"l": l, "us": _median(v), "runs_us": v} for l, v in runs.items()]
    ref = next((r for r in rows if r["l"] == 64), rows[0])
    for r in rows:
        r["ratio_to_l64"] = r["us"] / ref["us"]
    return {"calls_per_run": cfg.derivative_calls, "reference_l": ref["l"], "rows": rows}


# ---------------------------------------------------------------- other arms

def _arm_stiffness(resolved, logs) -> dict:
    """``lambda_max(M^-1 (D + K1 + slope))`` of the resolved controller's
    gains on the model file's ``M``: along the design path
    (``gains.scenario_path``, what the fit saw) and at ``ARM_RUN_SAMPLES``
    configurations the run logged (what the integrator met); and with the
    joint damping ``D`` alone (the plant's own)."""
    c, robot = resolved.controller, resolved.robot
    design = arm_loop(robot, scenario_path(resolved.scenario, robot).positions)
    q = logs["plant_state"][:, :robot.n]
    run = arm_loop(robot, q[np.unique(np.linspace(0, len(q) - 1, ARM_RUN_SAMPLES).astype(int))])
    zero = np.zeros(robot.n)
    return {"lambda_max_design_path": float(np.max(loop_stiffness(design, c.K1, c.robust_bound, c.robust_epsilon))),
            "lambda_max_run": float(np.max(loop_stiffness(run, c.K1, c.robust_bound, c.robust_epsilon))),
            "lambda_max_damping_alone": float(np.max(loop_stiffness(run, zero, zero, 1.0)))}


def _failed(row, e, log):
    row["failed"] = f"{type(e).__name__}: {' '.join(str(e).split())}"
    log(f"  {row['arm']}: {row['failed'][:300]}")


def _arm_row(row, resolved, runs, logs):
    """Fills one arm's row: its resolved gains, the loop's stiffness, its
    cost per simulated second and its tracking after 5 s."""
    c = resolved.controller
    metrics = tracking_metrics(logs, STEADY_AFTER)
    steady = metrics["steady"]
    after = steady["note"] is None
    row.update({
        "joints": resolved.robot.n, "notes": list(resolved.notes),
        "K1": list(c.K1), "robust_bound": list(c.robust_bound), "robust_epsilon": float(c.robust_epsilon),
        **_arm_stiffness(resolved, logs),
        "steps_per_sim_s": _per_sim_second(runs, "steps"), "wall_s_per_sim_s": _per_sim_second(runs, "wall_s"),
        "derivative_evaluations_per_sim_s": _per_sim_second(runs, "derivative_evaluations"),
        "position_error_after_5s_m": steady["position_error_m"] if after else None,
        "orientation_error_after_5s_deg": steady["orientation_error_deg"] if after else None,
        "position_error_whole_run_m": metrics["whole_run"]["position_error_m"], "runs": runs,
    })
    row["realtime_factor"] = 1.0 / row["wall_s_per_sim_s"]
    row["us_per_derivative_evaluation"] = row["wall_s_per_sim_s"] / row["derivative_evaluations_per_sim_s"] * 1e6


def bench_arms(cfg: BenchmarkConfig, log=print) -> dict:
    """Other arms, continuous, against the PUMA's Section V run for as long
    (``arm_seconds``) in the same process: the shipped scenarios
    (``cfg.arms``) and the recipes alone (``cfg.arm_recipes``).  Each row:
    ``lambda_max`` along the run against Section V's budget
    (``gains.section_v_reference``), integrator steps and wall time per
    simulated second against Section V's, the position error after 5 s
    (against the shipped UR5's, when it ran); ``failed`` (the one-line
    reason) where an arm is refused, cannot be built or diverges.  The
    repeats are interleaved, one run of every arm per repeat, so that a
    change of machine load during the sweep does not masquerade as a cost
    of one arm."""
    duration = float(cfg.arm_seconds)
    budget = section_v_reference().budget
    cases = [("PUMA 560, Section V", load_scenario(data=f"duration: {duration!r}\n"), "section_v")]
    for name in cfg.arms:
        scenario = load_scenario(name)
        scenario.duration = duration
        cases.append((f"shipped scenarios/{name}.yaml", scenario, "shipped"))
    for label, text in cfg.arm_recipes:
        cases.append((label, load_scenario(data=f"duration: {duration!r}\n{text}"), "recipe"))
    rows, resolved, runs, logs = [], {}, {}, {}
    for i, (label, scenario, source) in enumerate(cases):
        rows.append({"arm": label, "source": source})
        try:
            resolved[i] = resolve(scenario)
        except Exception as e:  # noqa: BLE001 - an arm that cannot run is a result here
            _failed(rows[i], e, log)
    for repeat in range(cfg.repeats):
        for i in list(resolved):
            try:
                (run,), first = timed_runs(resolved[i], 1, lambda message: None, rows[i]["arm"])
            except Exception as e:  # noqa: BLE001 - not built, or diverged
                _failed(rows[i], e, log)
                del resolved[i]
                continue
            runs.setdefault(i, []).append(run)
            logs.setdefault(i, first)
            log(f"  {rows[i]['arm']} run {repeat + 1}/{cfg.repeats}: {run['wall_s']:.2f} s wall for "
                f"{run['simulated_s']:g} s")
    for i in resolved:
        _arm_row(rows[i], resolved[i], runs[i], logs[i])
    puma = rows[0]
    if "failed" in puma:
        raise RuntimeError(f"Section V, the arms' reference, failed: {puma['failed']}")
    ur5 = next((r for r in rows if r["arm"] == "shipped scenarios/ur5.yaml" and "failed" not in r), None)
    for r in rows:
        if "failed" in r:
            continue
        r["lambda_ratio_to_budget"] = r["lambda_max_run"] / budget
        r["lambda_design_ratio_to_budget"] = r["lambda_max_design_path"] / budget
        r["steps_ratio_to_section_v"] = r["steps_per_sim_s"] / puma["steps_per_sim_s"]
        r["wall_ratio_to_section_v"] = r["wall_s_per_sim_s"] / puma["wall_s_per_sim_s"]
        err, ref = r["position_error_after_5s_m"], ur5 and ur5["position_error_after_5s_m"]
        r["error_ratio_to_shipped_ur5"] = err["rms"] / ref["rms"] if err and ref and err["rms"] is not None else None
    return {"sim_seconds": duration, "budget_per_s": budget, "rows": rows}


# ---------------------------------------------------------------- integrators, profile

def bench_integrators(cfg: BenchmarkConfig, log=print) -> dict:
    """Derivative evaluations per simulated second and the e1 error against a
    tight reference for each of ``INTEGRATOR_CASES`` (one run each; counts)."""
    def run(simulator):
        try:
            return simulate_closed_loop(build_closed_loop(resolve(_scenario(cfg, f"simulator: {simulator}")))), None
        except Exception as e:  # noqa: BLE001 - an integrator that cannot run is a result here
            return None, " ".join(str(e).split())[:200]

    reference, error = run(INTEGRATOR_REFERENCE)
    if reference is None or reference.diverged:
        raise RuntimeError(f"the integrator reference run failed: {error or reference.divergence.message}")
    ref = reference.logs
    sim = load_scenario().simulator
    default = (f"{{integration_scheme: {sim.integration_scheme}, accuracy: {sim.accuracy!r}, "
               f"max_step_size: {sim.max_step_size!r}, use_error_control: {str(sim.use_error_control).lower()}}}")
    rows = []
    for case in [default, *(INTEGRATOR_CASES[:1] if cfg.quick else INTEGRATOR_CASES)]:
        r, error = run(case)
        row = {"simulator": case}
        if r is None or r.diverged:
            row["failed"] = error or r.divergence.message
        else:
            k = min(len(r.logs["t"]), len(ref["t"]))
            diff = float(np.abs(r.logs["e1"][:k] - ref["e1"][:k]).max())
            row.update({"derivative_evaluations_per_sim_s": r.derivative_evaluations / r.simulated_time,
                        "e1_max_error": diff, "e1_max_error_relative": diff / float(np.abs(ref["e1"][:k]).max())})
        rows.append(row)
        log(f"  {case}: " + (row.get("failed") or f"{row['derivative_evaluations_per_sim_s']:.0f} evaluations "
                             f"per simulated s, e1 error {row['e1_max_error_relative']:.1e} of its peak"))
    return {"reference": INTEGRATOR_REFERENCE,
            "reference_derivative_evaluations_per_sim_s":
                reference.derivative_evaluations / reference.simulated_time, "rows": rows}


def bench_profile(cfg: BenchmarkConfig, log=print) -> dict:
    out = {}
    for key, extra in (("continuous", ""), ("sampled_2kHz", "controller: !AdaptiveNn {sample_rate_hz: 2000}")):
        out[key] = profile_systems(_scenario(cfg, extra))
        log(f"  profile {key}: {out[key]['total']['ms_per_simulated_s']:.0f} ms per simulated s, "
            f"{out[key]['python']['ms_per_simulated_s']:.0f} in Python callbacks")
    return out


# ---------------------------------------------------------------- an older checkout

_OLDER = """
import json, sys, time
from drake_anc.scenario import load_scenario
from drake_anc.run import simulate
import importlib, pathlib
import drake_anc
# (the checkout's own folder: an editable install's finder would find another checkout's module)
if (pathlib.Path(drake_anc.__file__).parent / "resolution").is_dir():
    resolve = importlib.import_module("drake_anc.resolution").resolve
else:  # a checkout before the resolve step: its builders take the scenario
    resolve = lambda scenario: scenario  # noqa: E731
import drake_anc
print("CHECKOUT " + drake_anc.__file__)
rows = {}
for key, text in json.loads(sys.argv[1]).items():
    simulate(resolve(load_scenario(data=text.replace("DURATION", "0.01"))))  # warm (compilation)
    r = simulate(resolve(load_scenario(data=text.replace("DURATION", sys.argv[2]))))
    rows[key] = [r.wall_time / r.simulated_time]
print("RESULT " + json.dumps(rows))
"""


def _time_checkout(root: Path, cases: dict, cfg: BenchmarkConfig) -> Tuple[Optional[dict], str]:
    """One run of each case in the checkout at ``root`` (a subprocess with
    that checkout first on its path): ``({case: [wall s per simulated s]},
    "")``, or ``(None, why it failed)``."""
    env = dict(os.environ, PYTHONPATH=str(root))
    # cwd: with -c, the current folder comes first on sys.path (it must be the checkout's)
    r = subprocess.run([sys.executable, "-c", _OLDER, json.dumps(cases), repr(cfg.sim_seconds)],
                       capture_output=True, text=True, env=env, timeout=3600, cwd=root)
    line = next((x for x in r.stdout.splitlines() if x.startswith("RESULT ")), None)
    if r.returncode != 0 or line is None:
        return None, " ".join((r.stderr or r.stdout).split())[-400:]
    imported = next((x for x in r.stdout.splitlines() if x.startswith("CHECKOUT ")), "")[len("CHECKOUT "):]
    if not Path(imported).resolve().is_relative_to(root):
        return None, f"the subprocess imported {imported}, not the checkout at {root}"
    return json.loads(line[len("RESULT "):]), ""


def bench_older_checkout(cfg: BenchmarkConfig, current: dict, log=print) -> dict:
    """Continuous Section V and the 2 kHz fixed-rate controller timed in an
    older checkout (``cfg.compare_with``) and in this one, alternately, one
    subprocess each per repeat (so that a change of the machine's speed
    during the run does not masquerade as a difference: measured one after
    the other, a drifting machine once read 0.69x where interleaved runs gave
    1.09x); each checkout's scenario schema is its own (the older files use
    ``controller: {...}`` without tags).  ``current``: this run's in-process
    figures, reported beside them."""
    cases = {"continuous": "duration: DURATION\n",
             "sampled_2kHz": "duration: DURATION\ncontroller: {sample_rate_hz: 2000}\n"}
    roots = {"older": Path(cfg.compare_with).resolve(), "this": PACKAGE.parent.resolve()}
    walls = {name: {key: [] for key in cases} for name in roots}
    order = []  # which checkout each subprocess timed, in the order they ran
    for _ in range(cfg.repeats):
        for name, root in roots.items():
            result, failed = _time_checkout(root, cases, cfg)
            if result is None:
                return {"checkout": cfg.compare_with, "failed": f"{name} checkout: {failed}"}
            order.append(name)
            for key, values in result.items():
                walls[name][key] += values
    out = {"checkout": cfg.compare_with, "interleaved_repeats": cfg.repeats, "order": order, "rows": []}
    for key in cases:
        older, now = _median(walls["older"][key]), _median(walls["this"][key])
        out["rows"].append({"case": key, "older_wall_s_per_sim_s": older, "older_realtime_factor": 1.0 / older,
                            "wall_s_per_sim_s": now, "realtime_factor": 1.0 / now, "speedup": older / now,
                            "older_runs": walls["older"][key], "runs": walls["this"][key],
                            "in_process_realtime_factor": 1.0 / current[key]})
        log(f"  older checkout, {key}: {1.0 / older:.2f}x real time (this one, interleaved: {1.0 / now:.2f}x, "
            f"{older / now:.2f}x faster)")
    return out


# ---------------------------------------------------------------- all

def _header(cfg, start, started, load_start) -> dict:
    return {
        "config": {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(cfg).items()},
        "machine": machine_info(),
        "load_average_1_5_15min": {"start": load_start, "end": load_average()},
        "started_utc": started,
        "benchmark_wall_s": time.perf_counter() - start,
        "command": " ".join([Path(sys.argv[0]).name] + sys.argv[1:]) if sys.argv else "",
    }


def run_benchmark(cfg: BenchmarkConfig, log=print) -> dict:
    start = time.perf_counter()
    started = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
    load_start = load_average()
    if cfg.arms_only:
        log(f"other arms, {cfg.arm_seconds:g} s simulated, {cfg.repeats} repeats, against Section V")
        arms = bench_arms(cfg, log)
        return {**_header(cfg, start, started, load_start), "arms": arms}
    log(f"continuous Section V, {cfg.sim_seconds:g} s simulated, {cfg.repeats} repeats")
    continuous = bench_continuous(cfg, log)
    ref_logs, loop = continuous.pop("_reference_logs"), continuous.pop("_loop")
    diagram_logs = continuous.pop("_diagram_logs")
    wall = continuous["diagram"]["wall_s_per_sim_s"]
    log("fixed-rate controller")
    sampled = bench_sampled(cfg, diagram_logs, wall, log)
    log(f"controller update latency, {cfg.latency_calls} calls x {cfg.repeats}")
    latency = bench_latency(cfg, loop, ref_logs, log)
    log(f"derivative evaluation against l, {cfg.derivative_calls} calls x {cfg.repeats}")
    nodes = bench_node_count(cfg, diagram_logs, log)
    arms = {"rows": []}
    if cfg.arms or cfg.arm_recipes:
        log(f"other arms, {cfg.arm_seconds:g} s simulated, against Section V as long")
        arms = bench_arms(cfg, log)
    log("where the time goes, per system")
    profile = bench_profile(cfg, log)
    log("integrators on continuous Section V, against a tight reference")
    integrators = bench_integrators(cfg, log)
    older = None
    if cfg.compare_with:
        log(f"the older checkout {cfg.compare_with}")
        older = bench_older_checkout(cfg, {"continuous": wall, "sampled_2kHz": sampled["rows"][0]["wall_s_per_sim_s"]},
                                     log)
    return {
        **_header(cfg, start, started, load_start),
        "continuous": continuous, "sampled_controller": sampled, "controller_update_latency": latency,
        "node_count": nodes, "arms": arms, "profile": profile, "integrators": integrators, "older_checkout": older,
    }
