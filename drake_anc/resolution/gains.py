"""Default gains of the paper's controller fitted to an arm at design time
(a design rule, like the sampling rule): ``K1`` and ``eps1`` keep the loop's
stiffness within Section V's along the path (docs/arms.md)."""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from pydrake.common.eigen_geometry import Quaternion
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.tree import JacobianWrtVariable

from .. import scenario as sc
from ..scenario import per_joint
from .arm_defaults import PUMA_K1, PUMA_ROBUST_BOUND, PUMA_ROBUST_EPSILON
from .robot_model import resolve_robot
from .sampling import robust_slope
from .task_path import task_path

#: How far past the budget a user's explicit gains may go before a warning.
WARNING_FACTOR = 1.5
#: How far the design path may fall behind the reference before a warning (m).
REACH_TOLERANCE = 5e-3


def _per_joint(values, n, name):
    return per_joint(np.atleast_1d(np.asarray(values, dtype=float)), n, name)


@dataclass(frozen=True)
class PathSamples:
    """Joint configurations along a run's path (``positions``: one row per
    time of ``times``) and the tool's largest distance from the reference
    after ``settled_after`` seconds (how well the design IK followed it)."""

    times: np.ndarray
    positions: np.ndarray
    settled_after: float
    max_position_error: float  # m
    max_orientation_error: float  # rad


@dataclass(frozen=True)
class ReferenceLoop:
    """The stiffness budget: Section V's loop on the PUMA 560, computed."""

    budget: float  # max along Section V's path of lambda_max(M^-1 (D + K1 + slope)) (1/s)
    K1: np.ndarray  # the paper's K1 per joint
    robust_bound: np.ndarray  # the paper's dM1 per joint
    robust_epsilon: float  # the paper's eps1
    inertia: float  # the PUMA's smallest effective joint inertia 1/(M^-1)_ii at its start (kg m^2)
    start_eigenvalue: float  # lambda_max at the start pose alone (1/s; sampling_report's number)


@dataclass(frozen=True)
class FittedGains:
    """``K1`` and ``robust_epsilon`` fitted for an arm (:func:`fit_gains`)."""

    K1: np.ndarray  # per joint (N m s/rad)
    robust_bound: np.ndarray  # dM1 per joint, as given (not chosen)
    robust_epsilon: float  # eps1
    max_eigenvalue: float  # max over the configurations of lambda_max(M^-1 (D + K1 + slope)) (1/s)
    budget: float  # the bound it was fitted to (1/s)
    explanation: str  # one line for the user

    def controller_yaml(self) -> str:
        """The fitted values as a scenario's ``controller`` keys."""
        return (f"K1: [{', '.join(_short(k) for k in self.K1)}], "
                f"robust_epsilon: {_short(self.robust_epsilon)}")


def _short(x) -> str:
    return f"{float(x):.4g}"


def _rate(x) -> str:
    """A rate in 1/s for a message: whole numbers from 100 up."""
    return f"{x:.0f}" if 100 <= x < 1e7 else f"{x:.3g}"


def _round_sig(x, digits=2, up=False):
    """``x`` > 0 to ``digits`` significant figures (rounded up with ``up``)."""
    if not (x > 0 and math.isfinite(x)):
        return x
    scale = 10.0 ** (math.floor(math.log10(x)) - digits + 1)
    q = x / scale
    return float(f"{(math.ceil(q - 1e-9) if up else round(q)) * scale:.{digits}g}")


# ---------------------------------------------------------------- the loop's stiffness

@dataclass(frozen=True)
class ArmLoop:
    """What the loop's stiffness depends on besides the gains: the model
    file's ``M(theta)`` at configurations along the path (``M``: one per
    row of ``positions``) and its joint damping (the station's viscous
    friction, ``damping``, N m s/rad per joint)."""

    positions: np.ndarray
    M: np.ndarray
    damping: np.ndarray


def arm_loop(robot, positions) -> ArmLoop:
    """The :class:`ArmLoop` of ``robot``'s model file (the nominal model) at ``positions``."""
    plant = robot.make_plant()
    context = plant.CreateDefaultContext()
    positions = np.atleast_2d(np.asarray(positions, dtype=float))
    M = []
    for theta in positions:
        plant.SetPositions(context, theta)
        M.append(plant.CalcMassMatrix(context))
    damping = np.array([plant.GetJointByName(name).default_damping() for name in robot.joint_names])
    return ArmLoop(positions=positions, M=np.array(M), damping=damping)


def _lambda_max(M, gains) -> np.ndarray:
    """``lambda_max(M^-1 diag(gains))`` for each ``M`` of a stack (``gains >= 0``)."""
    if not np.all(np.isfinite(gains)):
        return np.full(len(M), math.inf)
    g = np.sqrt(gains)
    return np.array([np.linalg.eigvalsh(g[:, None] * np.linalg.inv(m) * g[None, :])[-1] for m in M])


def loop_stiffness(loop: ArmLoop, K1, robust_bound, robust_epsilon) -> np.ndarray:
    """``lambda_max(M^-1 (D + K1 + 2 ku dM1^2 / eps1))`` (1/s) at each of
    the loop's configurations (``D`` the joint damping): near ``e2 = 0``
    the loop is ``M e2_dot = -(D + K1 + slope) e2``, the fastest mode an
    explicit integrator's step (and a fixed-rate controller's period) must
    resolve."""
    n = loop.damping.size
    with np.errstate(over="ignore", divide="ignore"):
        gains = loop.damping + _per_joint(K1, n, "controller.K1") + robust_slope(
            _per_joint(robust_bound, n, "controller.robust_bound"), float(robust_epsilon))
    return _lambda_max(loop.M, gains)


def effective_inertia(M) -> np.ndarray:
    """``1 / (M^-1)_ii``: the inertia joint ``i`` feels with the others free (kg m^2)."""
    return 1.0 / np.diag(np.linalg.inv(np.asarray(M, dtype=float)))


# ---------------------------------------------------------------- the path in joint space

def path_configurations(robot, reference, duration, *, Kp=(2.0, 2.0, 2.0), Kv=(5.0, 5.0, 5.0),
                        null_space_gain=1.0, max_condition_number=1e3, step=0.01, samples=41) -> PathSamples:
    """Joint configurations along the reference path, from the start pose.

    The controller's own kinematic loop (15) with exact kinematics and a
    perfect inner loop (``thd = thd_d``): ``[Jv; Rd^T Jw] thd = [pd_dot + Kp
    ep; Rd^T wd - Kv ev]`` (the damped inverse of E14 above
    ``max_condition_number``, the joint-centring term of (15) in the null
    space for ``n > 6``), integrated by explicit Euler at ``step`` from the
    start pose, on the model file's kinematics (the nominal model).  This is
    a differential inverse kinematics that follows the branch the arm
    follows (the controller's loop is one), through the start transient;
    the arm lags it by the inner loop's error only.

    Args:
        robot: a ``RobotModel``.
        reference: the run's trajectory (anything with ``evaluate(t) -> (pd,
            pd_dot, pd_ddot, qd, wd, wd_dot)``, e.g. a ``TaskSpaceTrajectory``).
        duration: the run's length (s).
        samples: how many configurations to return, evenly in time (the
            start pose first).
    Returns:
        :class:`PathSamples`.
    """
    plant = robot.make_plant()
    context = plant.CreateDefaultContext()
    frame = robot.end_effector_frame(plant)
    world = plant.world_frame()
    offset = np.asarray(robot.config.tool_offset, dtype=float)
    X_offset = RigidTransform(offset)
    n = robot.n
    Kp, Kv = (np.broadcast_to(np.asarray(k, dtype=float), (3,)) for k in (Kp, Kv))
    centre, half = robot.joint_centre()
    redundant = n > 6 and null_space_gain > 0
    theta = np.asarray(robot.initial_positions, dtype=float).copy()
    wanted = np.linspace(0.0, float(duration), int(samples))
    steps = max(1, math.ceil(float(duration) / step))
    h = float(duration) / steps
    out, k = [], 0
    settle = 5.0  # the steady window (outputs.metrics.STEADY_AFTER): a shorter run is still closing its start offset
    worst_p = worst_o = 0.0
    for i in range(steps + 1):
        t = i * h
        plant.SetPositions(context, theta)
        X = frame.CalcPoseInWorld(context) @ X_offset
        pd, pd_dot, _, qd, wd, _ = (np.asarray(v, dtype=float) for v in reference.evaluate(t))
        Rd = RotationMatrix(Quaternion(qd / np.linalg.norm(qd)))
        ep = pd - X.translation()
        eq = (Rd.inverse() @ X.rotation()).ToQuaternion().wxyz()
        eq = eq if eq[0] >= 0 else -eq
        if t >= settle - 1e-12:
            worst_p = max(worst_p, float(np.linalg.norm(ep)))
            worst_o = max(worst_o, 2.0 * math.asin(min(1.0, float(np.linalg.norm(eq[1:])))))
        while k < wanted.size and wanted[k] <= t + 0.5 * h:
            out.append(theta.copy())
            k += 1
        if i == steps:
            break
        J = plant.CalcJacobianSpatialVelocity(context, JacobianWrtVariable.kV, frame, offset, world, world)
        RdT = Rd.matrix().T
        A = np.vstack([J[3:], RdT @ J[:3]])
        b = np.concatenate([pd_dot + Kp * ep, RdT @ wd - Kv * eq[1:]])
        U, s, Vt = np.linalg.svd(A, full_matrices=False)
        s_thr = s[0] / max_condition_number
        s_inv = 1.0 / s if s[-1] >= s_thr else s / (s * s + (1.0 - (s[-1] / s_thr) ** 2) * s_thr * s_thr)
        thd = Vt.T @ (s_inv * (U.T @ b))
        if redundant:
            lam = -null_space_gain * (theta - centre) / half ** 2
            thd += lam - Vt.T @ ((s * s_inv) * (Vt @ lam))
        theta = theta + h * thd
    while len(out) < wanted.size:
        out.append(theta.copy())
    return PathSamples(times=wanted, positions=np.array(out), settled_after=settle,
                       max_position_error=worst_p, max_orientation_error=worst_o)


def reach_warning(samples: PathSamples, tolerance=REACH_TOLERANCE, prefix="trajectory"):
    """A warning line when the design path (:func:`path_configurations`)
    falls more than ``tolerance`` (m) behind the reference after it settled
    (the path leaves the arm's reach, or crosses a singularity, from this
    start pose; the controller, whose loop (15) the design path is, misses
    it as well), else None."""
    if samples.max_position_error <= tolerance:
        return None
    return (f"{prefix}: the arm's own inverse kinematics (the nominal model, from the start pose) is up to "
            f"{samples.max_position_error * 1e3:.3g} mm and {math.degrees(samples.max_orientation_error):.3g} deg "
            f"off the path after {samples.settled_after:g} s: the path leaves the arm's reach or crosses a "
            f"singularity; move it (center, amplitude, orientation) or the start pose")


def scenario_path(scenario, robot=None, **kwargs) -> PathSamples:
    """:func:`path_configurations` of a scenario's trajectory and duration,
    with its controller's ``Kp``, ``Kv`` and ``null_space_gain`` when it is
    the paper's (``robot``: its resolved ``RobotModel``, resolved here if not given)."""
    robot = robot if robot is not None else resolve_robot(scenario.robot)
    reference = task_path(scenario.trajectory, robot.start_pose())
    c = scenario.controller
    if isinstance(c, sc.AdaptiveNn):
        kwargs = {"Kp": c.Kp, "Kv": c.Kv, "null_space_gain": c.null_space_gain,
                  "max_condition_number": c.max_condition_number, **kwargs}
    return path_configurations(robot, reference, scenario.duration, **kwargs)


# ---------------------------------------------------------------- the budget

@functools.lru_cache(maxsize=1)
def section_v_reference() -> ReferenceLoop:
    """Section V's loop on the PUMA 560 (the default scenario), computed as
    :func:`fit_gains` computes an arm's: the largest ``lambda_max(M^-1 (D +
    K1 + slope))`` over its path's configurations (:func:`scenario_path`)."""
    scenario = sc.Scenario()  # Section V: the PUMA 560, its path, the paper's controller
    robot = resolve_robot(scenario.robot)
    n = robot.n
    K1 = _per_joint(PUMA_K1, n, "controller.K1")
    bound = _per_joint(PUMA_ROBUST_BOUND, n, "controller.robust_bound")
    loop = arm_loop(robot, scenario_path(scenario, robot).positions)
    stiffness = loop_stiffness(loop, K1, bound, PUMA_ROBUST_EPSILON)
    return ReferenceLoop(budget=float(np.max(stiffness)), K1=K1, robust_bound=bound,
                         robust_epsilon=float(PUMA_ROBUST_EPSILON), inertia=float(np.min(effective_inertia(loop.M[0]))),
                         start_eigenvalue=float(stiffness[0]))


# ---------------------------------------------------------------- the fit

def _largest_slope_scale(M, K, c, budget):
    """The largest ``u >= 0`` with ``budget M - K - u C >= 0`` at every ``M``
    (``K``, ``C = diag(c)`` diagonal, ``c >= 0``): then ``lambda_max(M^-1 (K
    + u C)) <= budget`` (``u = 1 / eps1``).  None if ``K`` alone is past the
    budget; inf if ``c`` is 0."""
    K = np.diag(K)
    if np.any(np.linalg.eigvalsh(budget * M - K)[:, 0] < 0.0):
        return None
    if not np.any(c > 0):
        return math.inf
    if np.all(c > 0):  # closed form, as sampled.ScheduledRobustSlope: lambda_min(C^-1/2 (B M - K) C^-1/2)
        r = 1.0 / np.sqrt(c)
        return max(0.0, float(np.min(np.linalg.eigvalsh(r[None, :, None] * (budget * M - K) * r[None, None, :])[:, 0])))

    def fits(u):
        return bool(np.all(np.linalg.eigvalsh(budget * M - K - u * np.diag(c))[:, 0] >= 0.0))
    lo, hi = 0.0, 1.0
    while fits(hi):
        lo, hi = hi, 2.0 * hi
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if fits(mid) else (lo, mid)
    return lo


def fit_gains(robot, positions, *, robust_bound=None, budget=None, reference=None) -> FittedGains:
    """``K1`` (per joint) and ``eps1`` for ``robot`` along ``positions``.

    * ``K1_i``: the paper's (the PUMA's) scaled with joint ``i``'s effective
      inertia ``1 / (M^-1)_ii`` at the start (the first row of ``positions``)
      where it is below the PUMA's lightest joint's, so that no joint's
      ``K1 / inertia`` exceeds the PUMA's (as the shipped UR5 and Panda
      scenarios do); the paper's where the joint is as heavy.
    * ``dM1`` (``robust_bound``) left out: the paper's 20 times
      ``sqrt(K1_i / 20)``, so that each joint's robust slope is in proportion
      to its ``K1`` as in Section V (a heavy joint keeps its robust term where
      one ``eps1`` for all would take it away); given: as given.
    * ``eps1``: the paper's 0.5 unless the robust slope ``2 ku dM1^2 / eps1``
      must still be smaller for
      ``max_theta lambda_max(M(theta)^-1 (D + K1 + slope)) <= budget``
      (``D`` the model file's joint damping); then the smallest ``eps1``
      that keeps it (rounded up to two figures).
    * If the damping alone takes more than half the budget, the budget
      becomes its ``lambda_max`` plus half the budget (no gains can make the
      loop softer than the plant itself); if ``D + K1`` is still past it,
      ``K1`` is scaled down until ``D + K1`` leaves half the room above ``D``
      to the robust slope.

    Args:
        robot: a ``RobotModel`` (its model file is the nominal model).
        positions: joint configurations along the path (rows), the start
            first (``path_configurations(...).positions``).
        robust_bound: ``dM1``, one or one per joint; None: scaled with ``K1``.
        budget: the bound on ``lambda_max`` (1/s); default Section V's
            (:func:`section_v_reference`).
        reference: a :class:`ReferenceLoop` (default Section V's).
    Returns:
        :class:`FittedGains`.
    """
    ref = reference if reference is not None else section_v_reference()
    B = float(budget) if budget is not None else ref.budget
    loop = arm_loop(robot, positions)
    notes = []
    plant_alone = float(np.max(_lambda_max(loop.M, loop.damping)))
    target = _fitted_budget(B, plant_alone, notes)
    K1 = _fitted_K1(ref, loop, target, plant_alone, notes)
    bound = _fitted_robust_bound(ref, K1, robust_bound, notes)
    eps = _fitted_epsilon(ref, loop, K1, bound, target, notes)
    stiffness = loop_stiffness(loop, K1, bound, eps)
    reached, where = float(np.max(stiffness)), int(np.argmax(stiffness))
    explanation = (f"K1 = [{', '.join(_short(k) for k in K1)}], dM1 = [{', '.join(_short(b) for b in bound)}], "
                   f"eps1 = {_short(eps)} chosen so that lambda_max"
                   f"(M^-1 (D + K1 + 2 ku dM1^2/eps1)) along the path <= {_rate(target)} 1/s "
                   + ("(PUMA Section V's)" if target == B else f"(Section V's {_rate(B)} plus the damping's)")
                   + f": {_rate(reached)} 1/s at configuration {where + 1} of {len(loop.M)}"
                   + ("; " + "; ".join(notes) if notes else ""))
    return FittedGains(K1=K1, robust_bound=bound, robust_epsilon=float(eps), max_eigenvalue=reached, budget=target,
                       explanation=explanation)


def _fitted_budget(B, plant_alone, notes) -> float:
    """The bound :func:`fit_gains` fits to: ``B``, unless the model's joint
    damping alone (``plant_alone``, its ``lambda_max``) takes more than half
    of it; then ``plant_alone`` plus half ``B`` (no gains can make the loop
    softer than the plant itself)."""
    if plant_alone > 0.5 * B:
        notes.append(f"the model's joint damping alone gives {_rate(plant_alone)} 1/s ({plant_alone / B:.2g}x "
                     f"Section V's {_rate(B)}), so the gains may add half of that budget")
        return plant_alone + 0.5 * B
    return B


def _fitted_K1(ref, loop, target, plant_alone, notes) -> np.ndarray:
    """``K1`` per joint: the paper's scaled with the joint's effective inertia
    at the start where it is below the PUMA's lightest joint's; then, if ``D
    + K1`` alone is past ``target``, scaled down until ``D + K1`` leaves half
    the room above ``D`` to the robust slope."""
    M, D, n = loop.M, loop.damping, loop.damping.size
    inertia = effective_inertia(M[0])
    K1_paper = float(np.max(ref.K1))
    K1 = np.array([_round_sig(K1_paper * min(1.0, m / ref.inertia)) for m in inertia])
    scaled = [i for i in range(n) if K1[i] < K1_paper]
    if scaled:
        notes.append(f"K1 scaled on joint(s) {', '.join(str(i + 1) for i in scaled)} with their effective "
                     f"inertia (below the PUMA's {ref.inertia:.3g} kg m^2)")
    if _largest_slope_scale(M, D + K1, np.zeros(n), target) is None:  # D + K1 alone past the target
        alone = float(np.max(_lambda_max(M, D + K1)))
        factor = _largest_slope_scale(M, D, K1, 0.5 * (target + plant_alone))  # D + factor K1 takes half the room
        K1 = np.array([_round_sig(k * min(1.0, factor)) for k in K1])
        notes.append(f"K1 then scaled down (D + K1 alone gave {_rate(alone)} 1/s)")
    return K1


def _fitted_robust_bound(ref, K1, robust_bound, notes) -> np.ndarray:
    """``dM1`` per joint: ``robust_bound`` if given, else the paper's times
    ``sqrt(K1_i / K1_paper)``, so that each joint's robust slope is in
    proportion to its ``K1`` as in Section V."""
    if robust_bound is not None:
        return _per_joint(robust_bound, K1.size, "controller.robust_bound")
    K1_paper = float(np.max(ref.K1))
    dM1_paper = float(np.max(ref.robust_bound))
    bound = np.array([_round_sig(dM1_paper * math.sqrt(k / K1_paper), digits=3) for k in K1])
    if np.any(bound < dM1_paper):
        notes.append(f"dM1 scaled with sqrt(K1 / {_short(K1_paper)}) (each joint's robust slope in proportion "
                     f"to its K1, as Section V's)")
    return bound


def _fitted_epsilon(ref, loop, K1, bound, target, notes) -> float:
    """``eps1``: the paper's unless the robust slope ``2 ku dM1^2 / eps1``
    must be smaller for ``lambda_max(M^-1 (D + K1 + slope)) <= target`` at
    every configuration; then the smallest ``eps1`` that keeps it (rounded
    up to two figures); inf when no slope fits."""
    c = robust_slope(bound, 1.0)  # slope = c / eps1
    u = _largest_slope_scale(loop.M, loop.damping + K1, c, target)
    eps = ref.robust_epsilon
    if u is None or u <= 0.0:
        eps = math.inf
    elif 1.0 / u > eps * (1.0 + 1e-9):
        eps = _round_sig(1.0 / u, up=True)
        notes.append(f"eps1 raised from the paper's {_short(ref.robust_epsilon)} (the ultimate bound (35) grows "
                     f"with eps1)")
    return eps


def stiffness_warning(robot, positions, K1, robust_bound, robust_epsilon, *, budget=None, factor=WARNING_FACTOR,
                      prefix="controller"):
    """A warning line when the user's gains make the loop stiffer than
    ``factor`` times the budget along ``positions`` (else None): how much
    stiffer, what it costs (an explicit integrator's steps per simulated
    second grow about as ``lambda_max``) and the ``robust_epsilon`` (with the
    user's ``K1``; or the fitted ``K1`` too, when ``K1`` alone is too stiff)
    that brings it within the budget.  The budget is the one
    :func:`fit_gains` uses (Section V's, or more for a heavily damped model)."""
    ref = section_v_reference()
    B = float(budget) if budget is not None else ref.budget
    loop = arm_loop(robot, positions)
    n = robot.n
    K1 = _per_joint(K1, n, f"{prefix}.K1")
    bound = _per_joint(robust_bound, n, f"{prefix}.robust_bound")
    fitted = fit_gains(robot, positions, robust_bound=bound, budget=B)
    target = fitted.budget
    lam = float(np.max(loop_stiffness(loop, K1, bound, robust_epsilon)))
    if lam <= factor * target:
        return None
    ratio = lam / B
    head = (f"{prefix}: lambda_max(M^-1 (D + K1 + 2 ku dM1^2/eps1)) reaches {_rate(lam)} 1/s along the path, "
            f"{ratio:.2g}x Section V's {_rate(B)} 1/s: expect up to about {ratio:.2g}x its integrator steps per "
            f"simulated second")
    u = _largest_slope_scale(loop.M, loop.damping + K1, robust_slope(bound, 1.0), target)
    if u is not None and u > 0.0:
        eps = _round_sig(1.0 / u, up=True) if math.isfinite(u) else robust_epsilon
        return (f"{head}; {prefix}.robust_epsilon: {_short(eps)} (with these K1) brings it within "
                f"{_rate(target)} 1/s")
    return (f"{head}; K1 alone is past that: {prefix}.K1: [{', '.join(_short(k) for k in fitted.K1)}] with "
            f"{prefix}.robust_epsilon: {_short(fitted.robust_epsilon)} bring it to {_rate(fitted.max_eigenvalue)} 1/s")


# ---------------------------------------------------------------- the weight step behind the arm's drive

def weight_step_factor(lag) -> float:
    """The factor on the fixed-rate weight step's margin with the arm's drive
    in the loop (``sampling.drive_lag``; None: no drive, 1).

    Stepped at ``h``, law (26) is an integral of ``e2`` in joint ``j``'s
    torque, of gain ``K_I = Gamma_w |S|^2 d_j``, and the step's normalisation
    ``d_j`` keeps ``r = h K_I / G_j`` below ``STEP_MARGIN`` (0.5), half the held
    loop's limit 1 (docs/sampling.md, the weight step).  With the drive's
    low-pass ``a`` and tick of delay in the loop, one tick of a mode of
    inertia ``m`` maps ``e+ = e + (h/m) y``, ``N+ = N - h K_I e``, ``y+ = y + a
    (N - G e - y)``: in ``w = z - 1``, ``w^3 + a w^2 + a g w + a g r`` with ``g =
    h G / m``.  For the slow modes (``g -> 0``) the pair near ``z = 1`` is ``w
    = +-i sqrt(g r) - g (1 - r / a) / 2 + ...``, inside the unit circle iff ``r <
    a / (1 + a)``; stiffer modes have less (about ``(1 - g) a / (1 + a)``).  So
    the limit falls from 1 to ``a / (1 + a)`` per loop tick, and the margin
    scales by this factor: ``a / ((1 + a) steps)`` (a controller ``steps``
    times faster than the drive steps the weights ``steps`` times a tick).
    A rate-only drive (``a = 1``, its tick alone) halves it; libfranka's 30 Hz
    filter at 1 kHz (``a = 0.159``) takes it to 0.137."""
    if lag is None:
        return 1.0
    return float(lag.a / ((1.0 + lag.a) * lag.steps))


def weight_step_note(lag, low_pass_hz) -> str:
    """The resolution's note on the weight step's margin behind the drive (:func:`weight_step_factor`)."""
    f = weight_step_factor(lag)
    return (f"controller.network: the drive's {low_pass_hz:g} Hz low-pass and tick of delay are in the loop "
            f"(a = {lag.a:.3g} per {'controller period' if lag.steps == 1 else f'tick of {lag.steps:g} periods'}): "
            f"the weight step's integral gain is capped at "
            f"{f:.3g} of its drive-free cap, as the held loop's limit falls with the lag (docs/sampling.md)")
