"""The scenario: everything a run depends on, as data.

Loaded with ``pydrake.common.yaml.yaml_load_typed`` into dataclasses whose
defaults are the paper's Section V exactly (DESIGN.md §4).  Every choice the
paper leaves open (erratum E13) is a field with a documented default and the
reason for it.  ``validate`` checks every field and raises ``ScenarioError``
naming the field; nothing is simulated or written before it passes.
"""



import dataclasses
import difflib
import math
import re
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import List

import numpy as np
import yaml
from pydrake.common.yaml import yaml_dump_typed, yaml_load_typed
from pydrake.systems.analysis import GetIntegrationSchemes, SimulatorConfig

from .baselines.configs import (AdaptiveJacobianConfig, ComputedTorqueConfig, JointPdConfig,
                               validate_adaptive_jacobian)

PI_4 = math.pi / 4


class ScenarioError(ValueError):
    """A scenario field is invalid; the message names it."""


@dataclass
class TrajectoryConfig:
    """Desired end-effector motion in the task frame (DH frame 0, E11).

    Section V: ``pd(t) = amplitude * sin(frequency t) (1 - exp(-ramp_rate t^3)) + center``
    and a constant ``qd``; ``wd = wd_dot = 0``."""

    kind: str = "section_v"
    center: List[float] = field(default_factory=lambda: [0.02, -0.25, 0.40])
    amplitude: List[float] = field(default_factory=lambda: [0.1, 0.1, 0.1])
    frequency: float = 0.1  # rad/s
    ramp_rate: float = 0.01  # 1/s^3
    # Per-axis multiplier of ``frequency`` (Section V: all 1; [1, 2, 1] draws
    # a figure-eight in x-y).
    frequency_multiplier: List[float] = field(default_factory=lambda: [1.0, 1.0, 1.0])
    # Desired orientation, unit quaternion [w, x, y, z] (Hamilton, Drake order).
    orientation_wxyz: List[float] = field(default_factory=lambda: [-0.5, 0.5, 0.5, 0.5])
    # "constant" (Section V) or "rocking": Rd(t) = Rot(axis, angle(t)) Rd0 with
    # angle(t) = rocking_amplitude sin(rocking_frequency t) (1 - exp(-ramp_rate t^3)),
    # wd = axis angle_dot (world frame).
    orientation_motion: str = "constant"
    rocking_axis: List[float] = field(default_factory=lambda: [1.0, 1.0, 1.0])
    rocking_amplitude: float = 0.7853981633974483  # rad (45 deg)
    rocking_frequency: float = 0.5  # rad/s


@dataclass
class PlantConfig:
    """The true robot and what acts on it."""

    initial_positions: List[float] = field(default_factory=lambda: [PI_4] * 6)
    initial_velocities: List[float] = field(default_factory=lambda: [0.0] * 6)
    # Coulomb friction |G| Tc (DESIGN §5) scaled by this; 1 = Corke's values.
    friction_scale: float = 1.0
    # Coulomb sign smoothed as tanh(thd / v): 0.01 rad/s is well below the
    # joint speeds of the task yet keeps the force continuous for the integrator.
    friction_smoothing_velocity: float = 0.01
    # Multiplies the paper's tau_ed (applied to joints 1-3, E12); 0 turns it off.
    disturbance_scale: float = 1.0
    # A point-mass payload welded to the flange (link 6), unknown to the
    # controller: mass (kg) and position in the link-6 frame (m).  0 = none.
    payload_mass: float = 0.0
    payload_position: List[float] = field(default_factory=lambda: [0.0, 0.0, 0.05])
    # Motor torque limits, link side (N m): off in the paper's scenario.  The
    # values are the PUMA 560 limits commonly quoted in the time-optimal
    # control literature; the commanded torque is saturated to +-these.
    torque_limits: bool = False
    torque_limit_values: List[float] = field(default_factory=lambda: [97.6, 186.4, 89.4, 24.2, 20.1, 21.3])


@dataclass
class KinematicsConfig:
    """Kinematic-parameter estimator, law (25) with projection.  phi = [a2, a3, d3, d4]."""

    initial_estimate: List[float] = field(default_factory=lambda: [0.1, 0.1, 0.1, 0.1])
    lower: List[float] = field(default_factory=lambda: [0.0, 0.0, 0.0, 0.0])
    upper: List[float] = field(default_factory=lambda: [0.5, 0.5, 0.5, 0.5])
    gain: List[float] = field(default_factory=lambda: [2.0, 2.0, 2.0, 2.0])  # Gamma_b diagonal
    # False freezes phi_hat at initial_estimate (the "exact kinematics" ablation
    # sets it to the true phi and adapt=False).
    adapt: bool = True
    # Composite adaptation (not in the paper): law (25) plus the prediction
    # error of the measured position, p = F(theta) phi exactly:
    #   phi_hat_dot = Gamma_b [Y_J^T Lambda^T e1 - composite_gain F^T (F phi_hat - p)].
    # 0 is the paper's law.
    composite_gain: float = 0.0


@dataclass
class ControllerConfig:
    """Which controller runs, and the paper's backstepping gains, eqs. (15), (18), (23)."""

    # "adaptive_nn" (the paper's), or a baseline: "computed_torque",
    # "joint_pd_gravity", "adaptive_jacobian" (their gains under baselines).
    kind: str = "adaptive_nn"
    Kp: List[float] = field(default_factory=lambda: [2.0, 2.0, 2.0])
    Kv: List[float] = field(default_factory=lambda: [5.0, 5.0, 5.0])
    K1: List[float] = field(default_factory=lambda: [20.0] * 6)
    # lambda of (15); must be zero for the PUMA (no null space in a 6-D task).
    null_space: List[float] = field(default_factory=lambda: [0.0] * 6)
    robust_bound: float = 20.0  # delta_M1 in (23)
    robust_epsilon: float = 0.5  # epsilon_1 in (23)
    # "pd_minus_p" is the corrected eq. (9) (E1); "p_minus_pd" is the paper as
    # printed, which diverges -- kept only to demonstrate the erratum.
    position_error: str = "pd_minus_p"
    # E14: (Lambda J_hat) is inverted with a damped least-squares inverse once
    # its condition number exceeds this; the logged condition number and the
    # number of logged samples above the limit are reported.
    max_condition_number: float = 1.0e3
    # 0: continuous time (the paper).  > 0: the controller runs at this rate
    # with zero-order hold (drake_anc/sampled_controller.py).  The diagram
    # refuses a rate at which the held robust term is unstable
    # (h lambda_max(M^-1 G) >= 2) unless rate_aware_robust_term caps its slope
    # or allow_unstable_sampling is set (to watch it chatter).
    sample_rate_hz: float = 0.0
    rate_aware_robust_term: bool = False
    allow_unstable_sampling: bool = False


@dataclass
class NetworkConfig:
    """RBF network (6) that learns F1 (19); weight law (26) corrected (E2, E3)."""

    # False is the ablation W_hat = 0 (no network, no weight law).
    enabled: bool = True
    # 64 nodes: enough to represent the slowly varying F1 along one path; the
    # cost is linear in this (issue: benchmark sweeps 16..1024).
    num_nodes: int = 64
    # Gamma_w = gain * I.  With S nearly constant along the path, law (26)
    # acts as integral action on e2: 500 learns gravity and friction within the
    # transient and rejects most of the slowly varying tau_ed.  About 1 is too
    # slow (the loop diverges near 16 s, DESIGN §4); 50 leaves ~1.5 mm of
    # disturbance-driven position error even with exact kinematics.
    gain: float = 500.0
    weight_bound: float = 500.0  # W_m
    # W_hat(0) = initial_weight everywhere (paper: 0); must satisfy (28).
    initial_weight: float = 0.0
    # Z1 = [e1, e2, pd, pd_dot, pd_ddot, q, wd, wd_dot] (31) is divided by this
    # per block before entering the network so each block is O(1) on the task.
    input_scale_e1: float = 0.1
    input_scale_e2: float = 1.0
    input_scale_pd: float = 0.5
    input_scale_pd_dot: float = 0.05
    input_scale_pd_ddot: float = 0.01
    input_scale_q: float = 1.0
    input_scale_wd: float = 1.0
    input_scale_wd_dot: float = 1.0
    # Centres: a seeded Latin hypercube in [-center_spread, center_spread]^31
    # of the scaled input; widths sigma_i = width for all nodes, chosen so a
    # node still answers at the far side of the box (|Z - mu|^2 ~ 31/3).
    center_spread: float = 1.0
    width: float = 4.0
    seed: int = 0
    # Which quaternion enters Z1 (E13): "measured" q (the paper's letter),
    # sign chosen in the hemisphere of qd so it is continuous, or "desired" qd.
    quaternion_input: str = "measured"


@dataclass
class BaselinesConfig:
    """Gains of the comparison controllers (used when controller.kind names them)."""

    computed_torque: ComputedTorqueConfig = field(default_factory=ComputedTorqueConfig)
    joint_pd_gravity: JointPdConfig = field(default_factory=JointPdConfig)
    adaptive_jacobian: AdaptiveJacobianConfig = field(default_factory=AdaptiveJacobianConfig)


@dataclass
class Scenario:
    """One run.  Defaults reproduce the paper's Section V."""

    name: str = "section_v"
    duration: float = 20.0
    # Sample period of the loggers (and of the figures and metrics).
    log_period: float = 0.005
    # The robust term gamma1 is high-gain (~450 N m s/rad near e2 = 0 against
    # ~0.19 kg m^2 of wrist inertia; M^-1 (K1 + dgamma1/de2) has eigenvalues up
    # to ~2700 1/s), so explicit RK3 is only stable below ~0.92 ms; with error
    # control at 1e-4 it takes ~0.8 ms steps.
    simulator: SimulatorConfig = field(
        default_factory=lambda: SimulatorConfig(
            integration_scheme="runge_kutta3", max_step_size=1e-3, accuracy=1e-4,
            use_error_control=True))
    # The run stops and is reported diverged when any |thd_i| exceeds this
    # (rad/s; the PUMA's joints stay below ~5 rad/s in any sane run) or any
    # state becomes NaN/Inf.
    max_joint_speed: float = 50.0
    # ... or when the measured position error |pd - p| exceeds this (m): the
    # Section V path spans 10 cm and starts 9 cm off, so 25 cm is divergence.
    max_position_error: float = 0.25
    trajectory: TrajectoryConfig = field(default_factory=TrajectoryConfig)
    plant: PlantConfig = field(default_factory=PlantConfig)
    kinematics: KinematicsConfig = field(default_factory=KinematicsConfig)
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    network: NetworkConfig = field(default_factory=NetworkConfig)
    baselines: BaselinesConfig = field(default_factory=BaselinesConfig)


# ---------------------------------------------------------------- loading

def load_scenario(filename=None, data=None):
    """Loads and validates a scenario (file or YAML string).  Keys absent
    from the file keep their Section V defaults; unknown keys, duplicate keys
    and values of the wrong type are errors that name the field."""
    where = str(filename) if filename is not None else "<string>"
    if filename is not None:
        path = Path(filename)
        if not path.is_file():
            raise ScenarioError(f"scenario file {where!r} does not exist")
        text = path.read_text()
    else:
        text = data if data is not None else "{}"
    try:
        raw = load_yaml(text)
    except yaml.YAMLError as e:
        raise ScenarioError(f"{where}: not valid YAML: {_clean(e)}") from None
    if raw is None:
        raw = {}
    _check_raw(raw, Scenario, "")
    try:
        scenario = yaml_load_typed(schema=Scenario, data=text if raw else "{}",
                                   allow_yaml_with_no_schema=False,
                                   allow_schema_with_no_yaml=True,
                                   retain_map_defaults=True)
    except Exception as e:  # anything _check_raw did not anticipate
        raise ScenarioError(f"{where}: {_clean(e)}") from None
    validate(scenario)
    return scenario


_YAML12_FLOAT = re.compile(r"^[-+]?(\.[0-9]+|[0-9]+\.[0-9]*|[0-9]+[eE][-+]?[0-9]+|[0-9]+\.[0-9]*[eE][-+]?[0-9]+|\.[0-9]+[eE][-+]?[0-9]+)\Z")


_NAME = re.compile(r"^[A-Za-z0-9_-][A-Za-z0-9_.-]{0,63}\Z")


class _StrictLoader(yaml.SafeLoader):
    """SafeLoader that refuses duplicate keys (a silent override is a typo)."""


def _mapping_no_duplicates(loader, node, deep=False):
    seen = set()
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=deep)
        if not isinstance(key, (str, int, float, bool)) and key is not None:
            raise yaml.constructor.ConstructorError(
                None, None, f"a mapping key must be a plain name, got {key!r}", key_node.start_mark)
        if key in seen:
            raise yaml.constructor.ConstructorError(
                None, None, f"duplicate key {key!r}", key_node.start_mark)
        seen.add(key)
    return loader.construct_mapping(node, deep=deep)


_StrictLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _mapping_no_duplicates)
# YAML 1.2 floats such as 1e-4 (no dot) are floats to Drake's reader; teach
# PyYAML the same, so that only quoted text stays a string.
_StrictLoader.add_implicit_resolver("tag:yaml.org,2002:float", _YAML12_FLOAT, list("-+0123456789."))


def load_yaml(text):
    """YAML as scenario files are read (also for study files): duplicate keys
    refused, YAML 1.2 floats (``1e-4``) read as floats."""
    return yaml.load(text, Loader=_StrictLoader)


def is_valid_name(name) -> bool:
    """A scenario or study name: safe as a file name (letters, digits, ``_ - .``,
    not starting with ``.``, at most 64 characters)."""
    return isinstance(name, str) and _NAME.match(name) is not None


def _fields_of(schema):
    if dataclasses.is_dataclass(schema):
        return typing.get_type_hints(schema)
    return {f.name: f.type for f in schema.__fields__}  # Drake-bound config


def _check_raw(raw, schema, path):
    """Checks the raw YAML tree against the schema, naming the field."""
    label = path or "the scenario"
    if not isinstance(raw, dict):
        raise ScenarioError(f"{label}: expected a mapping of fields, got {raw!r}")
    fields = _fields_of(schema)
    for key, value in raw.items():
        name = f"{path}.{key}" if path else str(key)
        if key not in fields:
            close = difflib.get_close_matches(str(key), list(fields), n=1)
            hint = f" (did you mean {(path + '.' if path else '') + close[0]!r}?)" if close else ""
            raise ScenarioError(f"{name}: unknown field{hint}; known fields: {', '.join(fields)}")
        _check_value(value, fields[key], name)


def _check_value(value, kind, name):
    origin = typing.get_origin(kind)
    if origin in (list, List):
        (item,) = typing.get_args(kind)
        if not isinstance(value, list):
            raise ScenarioError(f"{name}: expected a list, got {value!r}")
        for i, v in enumerate(value):
            _check_value(v, item, f"{name}[{i}]")
    elif kind is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ScenarioError(f"{name}: expected a number, got {value!r}")
        if isinstance(value, int) and abs(value) > 1e300:
            raise ScenarioError(f"{name}: {str(value)[:12]}... ({len(str(value))} digits) is out of range")
    elif kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ScenarioError(f"{name}: expected an integer, got {value!r}")
        if abs(value) > 2 ** 31:
            raise ScenarioError(f"{name}: {str(value)[:12]}... ({len(str(value))} digits) is out of range")
    elif kind is bool:
        if not isinstance(value, bool):
            raise ScenarioError(f"{name}: expected true or false, got {value!r}")
    elif kind is str:
        if not isinstance(value, str):
            raise ScenarioError(f"{name}: expected a string, got {value!r}")
    else:
        _check_raw(value, kind, name)


def dump_scenario(scenario: Scenario) -> str:
    return yaml_dump_typed(scenario)


def _clean(e: Exception) -> str:
    return " ".join(str(e).split())


# ---------------------------------------------------------------- validation

def _finite(name, value):
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ScenarioError(f"{name}: expected a number, got {value!r}") from None
    if not math.isfinite(v):
        raise ScenarioError(f"{name}: must be finite, got {value!r}")
    return v


def _positive(name, value, allow_zero=False):
    v = _finite(name, value)
    if v < 0 or (v == 0 and not allow_zero):
        bound = ">= 0" if allow_zero else "> 0"
        raise ScenarioError(f"{name}: must be {bound}, got {v!r}")
    return v


def _vector(name, value, size, positive=False, allow_zero=False):
    if not isinstance(value, (list, tuple, np.ndarray)):
        raise ScenarioError(f"{name}: expected a list of {size} numbers, got {value!r}")
    if len(value) != size:
        raise ScenarioError(f"{name}: expected {size} entries, got {len(value)}")
    out = np.array([_finite(f"{name}[{i}]", v) for i, v in enumerate(value)])
    if positive:
        for i, v in enumerate(out):
            _positive(f"{name}[{i}]", v, allow_zero=allow_zero)
    return out


def _choice(name, value, choices):
    if value not in choices:
        raise ScenarioError(f"{name}: must be one of {', '.join(map(repr, choices))}, got {value!r}")


def validate(s: Scenario) -> None:
    """Raises ScenarioError naming the first invalid field."""
    if not is_valid_name(s.name):
        raise ScenarioError(f"name: must be 1 to 64 letters, digits, '_', '-' or '.' (not starting "
                            f"with '.'), got {s.name!r}")
    _positive("duration", s.duration)
    _positive("log_period", s.log_period)
    if s.log_period > s.duration:
        raise ScenarioError(f"log_period: {s.log_period} exceeds duration {s.duration}")
    _positive("max_joint_speed", s.max_joint_speed)
    _positive("max_position_error", s.max_position_error)
    sim = s.simulator
    _choice("simulator.integration_scheme", sim.integration_scheme, list(GetIntegrationSchemes()))
    _positive("simulator.max_step_size", sim.max_step_size)
    _positive("simulator.accuracy", sim.accuracy)
    _positive("simulator.target_realtime_rate", sim.target_realtime_rate, allow_zero=True)
    if sim.start_time != 0.0:
        raise ScenarioError(f"simulator.start_time: must be 0 (the trajectory starts at t = 0), got {sim.start_time}")

    t = s.trajectory
    _choice("trajectory.kind", t.kind, ["section_v"])
    _vector("trajectory.center", t.center, 3)
    _vector("trajectory.amplitude", t.amplitude, 3)
    _finite("trajectory.frequency", t.frequency)
    _vector("trajectory.frequency_multiplier", t.frequency_multiplier, 3)
    _choice("trajectory.orientation_motion", t.orientation_motion, ["constant", "rocking"])
    axis = _vector("trajectory.rocking_axis", t.rocking_axis, 3)
    if not 1e-9 < np.max(np.abs(axis)) < 1e100:
        raise ScenarioError(f"trajectory.rocking_axis: must be a non-zero vector of moderate size, got {t.rocking_axis}")
    _finite("trajectory.rocking_amplitude", t.rocking_amplitude)
    _finite("trajectory.rocking_frequency", t.rocking_frequency)
    _positive("trajectory.ramp_rate", t.ramp_rate)
    q = _vector("trajectory.orientation_wxyz", t.orientation_wxyz, 4)
    if np.max(np.abs(q)) > 2.0:
        raise ScenarioError(f"trajectory.orientation_wxyz: must be a unit quaternion, got {t.orientation_wxyz}")
    if abs(np.linalg.norm(q) - 1.0) > 1e-6:
        raise ScenarioError(
            f"trajectory.orientation_wxyz: must be a unit quaternion (norm within 1e-6 of 1), "
            f"has norm {np.linalg.norm(q):.9g}")
    t.orientation_wxyz = (q / np.linalg.norm(q)).tolist()  # exactly unit from here on

    p = s.plant
    _vector("plant.initial_positions", p.initial_positions, 6)
    _vector("plant.initial_velocities", p.initial_velocities, 6)
    _positive("plant.friction_scale", p.friction_scale, allow_zero=True)
    _positive("plant.friction_smoothing_velocity", p.friction_smoothing_velocity)
    _positive("plant.disturbance_scale", p.disturbance_scale, allow_zero=True)
    _positive("plant.payload_mass", p.payload_mass, allow_zero=True)
    _vector("plant.payload_position", p.payload_position, 3)
    _vector("plant.torque_limit_values", p.torque_limit_values, 6, positive=True)

    k = s.kinematics
    phi0 = _vector("kinematics.initial_estimate", k.initial_estimate, 4)
    lo = _vector("kinematics.lower", k.lower, 4)
    hi = _vector("kinematics.upper", k.upper, 4)
    _vector("kinematics.gain", k.gain, 4, positive=True)
    for i in range(4):
        if not lo[i] < hi[i]:
            raise ScenarioError(f"kinematics.lower[{i}]: {lo[i]} must be below kinematics.upper[{i}] = {hi[i]}")
        if not lo[i] <= phi0[i] <= hi[i]:
            raise ScenarioError(
                f"kinematics.initial_estimate[{i}]: {phi0[i]} lies outside its bounds "
                f"[{lo[i]}, {hi[i]}] (condition (27))")
    _positive("kinematics.composite_gain", k.composite_gain, allow_zero=True)
    if not isinstance(k.adapt, bool):
        raise ScenarioError(f"kinematics.adapt: expected true or false, got {k.adapt!r}")

    c = s.controller
    _choice("controller.kind", c.kind, ["adaptive_nn", "computed_torque", "joint_pd_gravity",
                                        "adaptive_jacobian"])
    _vector("controller.Kp", c.Kp, 3, positive=True)
    _vector("controller.Kv", c.Kv, 3, positive=True)
    _vector("controller.K1", c.K1, 6, positive=True)
    if np.any(_vector("controller.null_space", c.null_space, 6)):
        raise ScenarioError("controller.null_space: must be all zero: a 6-joint arm tracking a 6-D "
                            "task has no null space for lambda of eq. (15) to act in")
    _positive("controller.robust_bound", c.robust_bound, allow_zero=True)
    _positive("controller.robust_epsilon", c.robust_epsilon)
    _choice("controller.position_error", c.position_error, ["pd_minus_p", "p_minus_pd"])
    _positive("controller.sample_rate_hz", c.sample_rate_hz, allow_zero=True)
    for flag in ("rate_aware_robust_term", "allow_unstable_sampling"):
        if c.sample_rate_hz == 0 and getattr(c, flag):
            raise ScenarioError(f"controller.{flag}: needs controller.sample_rate_hz > 0")
    if c.sample_rate_hz > 0 and c.kind != "adaptive_nn":
        raise ScenarioError(f"controller.sample_rate_hz: only the paper's controller has a sampled "
                            f"version, not {c.kind!r}")
    if _finite("controller.max_condition_number", c.max_condition_number) <= 1.0:
        raise ScenarioError(f"controller.max_condition_number: must be > 1, got {c.max_condition_number}")

    b = s.baselines
    _vector("baselines.computed_torque.Kp", b.computed_torque.Kp, 6, positive=True)
    _vector("baselines.computed_torque.Kd", b.computed_torque.Kd, 6, positive=True)
    _vector("baselines.joint_pd_gravity.Kp", b.joint_pd_gravity.Kp, 6, positive=True)
    _vector("baselines.joint_pd_gravity.Kd", b.joint_pd_gravity.Kd, 6, positive=True)
    _positive("baselines.joint_pd_gravity.ik_period", b.joint_pd_gravity.ik_period)
    validate_adaptive_jacobian(b.adaptive_jacobian, "baselines.adaptive_jacobian")

    n = s.network
    if not isinstance(n.num_nodes, int) or isinstance(n.num_nodes, bool) or not 1 <= n.num_nodes <= 100_000:
        raise ScenarioError(f"network.num_nodes: must be an integer from 1 to 100000, got {n.num_nodes!r}")
    _positive("network.gain", n.gain)
    _positive("network.weight_bound", n.weight_bound)
    w0 = _finite("network.initial_weight", n.initial_weight)
    for f in dataclasses.fields(NetworkConfig):
        if f.name.startswith("input_scale_"):
            _positive(f"network.{f.name}", getattr(n, f.name))
    _positive("network.center_spread", n.center_spread, allow_zero=True)
    _positive("network.width", n.width)
    if not isinstance(n.seed, int) or n.seed < 0:
        raise ScenarioError(f"network.seed: must be a non-negative integer, got {n.seed!r}")
    _choice("network.quaternion_input", n.quaternion_input, ["measured", "desired"])
    Lw0 = n.num_nodes * 6 * w0 * w0 / n.gain
    if Lw0 > n.weight_bound:
        raise ScenarioError(
            f"network.initial_weight: Tr(W0^T Gamma_w^-1 W0) = {Lw0:.6g} exceeds "
            f"network.weight_bound = {n.weight_bound} (condition (28))")
