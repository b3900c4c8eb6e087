"""Numbers computed from a run's logs (and the scenario that made them).

Every function here survives any log a run can leave: one sample, none after
the steady-state window starts, NaN or infinite values (a diverged run), a
singular estimated Jacobian.  A number that cannot be computed is ``None``,
never an exception: reporting must never cost the logs.
"""

from __future__ import annotations

from typing import NamedTuple, Optional

import numpy as np

from ..core.quaternion import orientation_error, rotation_from_wxyz
from ..resolution.bench import ResolvedActuators, ResolvedSensor, resolve_actuators, resolve_sensor
from ..scenario import AdaptiveNn

#: The steady-state window starts here by default (s); ``steady_after``
#: arguments override it.
STEADY_AFTER = 5.0


def orientation_error_angle(eq) -> np.ndarray:
    """Rotation angle of ``R_tilde`` (rad) from ``eq = [eo, ev]``, ``eo >= 0``."""
    eq = np.atleast_2d(eq)
    return 2.0 * np.arctan2(np.linalg.norm(eq[:, 1:], axis=1), np.abs(eq[:, 0]))


def _finite(x):
    x = np.asarray(x, dtype=float)
    return x[np.isfinite(x)]


def error_stats(x):
    """``{"rms", "peak"}`` of the finite entries of ``x`` (None for none)."""
    x = _finite(x)
    if x.size == 0:
        return {"rms": None, "peak": None}
    return {"rms": float(np.sqrt(np.mean(x ** 2))), "peak": float(np.max(np.abs(x)))}


def window_mask(t, t_start):
    return t > t_start if t_start > 0 else np.ones_like(t, dtype=bool)


def steady_window(t, steady_after=STEADY_AFTER):
    """``(t_start, mask, note)``: the samples after ``steady_after``; when a run
    is too short to have any, the whole run, and a note that says so."""
    m = window_mask(t, steady_after)
    if m.any() or t.size == 0:
        return steady_after, m, None
    return 0.0, np.ones_like(t, dtype=bool), (f"the run ends at {t[-1]:.3g} s, before the steady window "
                                              f"(t > {steady_after:g} s): the whole run is used")


def scored_pose(logs):
    """``(p, q)`` the run is scored by: the bench's true ``X_SE`` (``true_pose``,
    in the sensor's frame ``S`` the reference is given in) when it is logged,
    else the measured pose (then exact: the ideal sensor)."""
    if "true_pose" in logs:
        return logs["true_pose"][:, :3], logs["true_pose"][:, 3:]
    return logs["p"], logs["q"]


def scored_position(logs):
    """The position of :func:`scored_pose`."""
    return logs["true_pose"][:, :3] if "true_pose" in logs else logs["p"]


def position_errors(logs):
    """``ep = pd - p`` (E1) from the logged reference and the scored
    position (:func:`scored_pose`)."""
    return logs["pd"] - scored_position(logs)


def pose_errors(pd, qd, p, q):
    """``ep = pd - p`` and ``eq = quat(Rd^T R)`` (``eo >= 0``) row by row;
    rows with a non-finite or non-normalisable quaternion give NaN."""
    ep = np.asarray(pd, dtype=float) - np.asarray(p, dtype=float)
    eq = np.full((len(q), 4), np.nan)
    for k, (qd_k, q_k) in enumerate(zip(qd, q)):
        if np.all(np.isfinite(qd_k)) and np.all(np.isfinite(q_k)) and np.linalg.norm(q_k) > 0.5:
            eq[k] = orientation_error(rotation_from_wxyz(qd_k), rotation_from_wxyz(q_k / np.linalg.norm(q_k)))
    return ep, eq


def task_errors(logs):
    """``ep = pd - p`` and ``eq = quat(Rd^T R)`` (``eo >= 0``) from the logged
    references and the scored pose (:func:`scored_pose`) alone, so every
    controller is judged by the same numbers whatever it computes inside.
    Rows with a non-finite or non-normalisable quaternion give NaN."""
    p, q = scored_pose(logs)
    return pose_errors(logs["pd"], logs["qd"], p, q)


def tracking_metrics(logs, steady_after=STEADY_AFTER) -> dict:
    """Error RMS and peak over the whole run and the steady window
    (``after_5s`` by default).  Position in metres (norm of ``ep``),
    orientation as the angle of ``R_tilde`` in degrees and as ``|ev|``."""
    ep, eq = task_errors(logs)
    return errors_report(logs["t"], ep, eq, steady_after)


def errors_report(t, ep, eq, steady_after=STEADY_AFTER) -> dict:
    """:func:`tracking_metrics` of given errors ``ep`` (m) and ``eq``."""
    ep_norm = np.linalg.norm(ep, axis=1)
    ev_norm = np.linalg.norm(eq[:, 1:], axis=1)
    angle = np.degrees(orientation_error_angle(eq)) if len(eq) else np.zeros(0)
    start, steady, note = steady_window(t, steady_after)
    out = {}
    for name, m, t0 in (("whole_run", np.ones_like(t, dtype=bool), 0.0), ("steady", steady, start)):
        out[name] = {
            "t_start": t0,
            "samples": int(m.sum()),
            "position_error_m": error_stats(ep_norm[m]),
            "position_error_axis_rms_m": (np.sqrt(np.nanmean(ep[m] ** 2, axis=0)).tolist()
                                          if m.any() and np.isfinite(ep[m]).any() else None),
            "orientation_error_deg": error_stats(angle[m]),
            "ev_norm": error_stats(ev_norm[m]),
        }
    out["steady"]["note"] = note
    return out


def joint_range_report(logs, robot) -> dict:
    """Joint angles reached against the model file's ranges (the paper, and
    the default continuous plant, ignore them)."""
    n = robot.n
    theta = logs["plant_state"][:, :n]
    lo, hi = robot.joint_lower, robot.joint_upper
    if theta.size == 0 or not np.isfinite(theta).any():
        return {"min_rad": None, "max_rad": None, "lower_rad": lo.tolist(), "upper_rad": hi.tolist(),
                "excess_rad": None, "joints_out_of_range": None, "min_margin_rad": None}
    tmin, tmax = np.nanmin(theta, axis=0), np.nanmax(theta, axis=0)
    excess = np.nan_to_num(np.maximum(lo - tmin, tmax - hi).clip(min=0.0), posinf=0.0)
    margin = np.minimum(tmin - lo, hi - tmax)
    finite_margin = margin[np.isfinite(margin)]
    return {
        "min_rad": tmin.tolist(),
        "max_rad": tmax.tolist(),
        "lower_rad": lo.tolist(),
        "upper_rad": hi.tolist(),
        "excess_rad": excess.tolist(),
        "joints_out_of_range": [i + 1 for i in range(n) if excess[i] > 0],
        "min_margin_rad": float(finite_margin.min()) if finite_margin.size else None,
    }


def position_gain_eigenvalues(robot, theta, phi_hat):
    """Eigenvalues of the position block of ``J(theta, phi) J_hat^+``: by how
    much the estimated kinematics scale the commanded task velocity (and so
    the gain Kp) of the loop (15).  All 1 with exact kinematics.  None when
    the state is not finite or ``J_hat`` is singular."""
    theta, phi_hat = np.asarray(theta, dtype=float), np.asarray(phi_hat, dtype=float)
    if not (np.all(np.isfinite(theta)) and np.all(np.isfinite(phi_hat))):
        return None
    try:
        true = robot.true_chain()
        J = true.jacobian(theta, np.zeros(0))
        J_hat = robot.chain.jacobian(theta, phi_hat)
        s = np.linalg.svd(J_hat, compute_uv=False)
        if s[-1] <= 1e-12 * s[0]:
            return None
        G = J @ np.linalg.pinv(J_hat)
        values = np.linalg.eigvals(G[:3, :3]).real
    except (np.linalg.LinAlgError, ValueError):
        return None
    return sorted(float(x) for x in values) if np.all(np.isfinite(values)) else None


def jacobian_report(logs, max_condition_number) -> dict:
    """``cond(Lambda J_hat)`` over the run: its largest value and when, and how
    long the damped inverse (E14, above ``max_condition_number``) was engaged."""
    t, cond = logs["t"], logs["jacobian_condition"][:, 0]
    finite = np.isfinite(cond)
    damped = (cond > max_condition_number) | (~finite & ~np.isnan(cond))
    dt = float(np.median(np.diff(t))) if t.size > 1 else 0.0
    return {
        "max_condition_number": float(np.max(np.where(np.isnan(cond), -np.inf, cond))) if cond.size
        and not np.isnan(cond).all() else None,
        "time_of_max_s": float(t[np.nanargmax(np.where(np.isnan(cond), -np.inf, cond))]) if cond.size
        and not np.isnan(cond).all() else None,
        "damped_inverse_limit": float(max_condition_number),
        "logged_samples_damped": int(damped.sum()),
        "damped_time_s": float(damped.sum() * dt),
        "first_damped_s": float(t[damped][0]) if damped.any() else None,
    }


def bound_35(cfg) -> float:
    """``sqrt(eps1 / lambda_min(K))`` of (35), ``K`` the gains ``Kp, Kv, K1``."""
    return float(np.sqrt(cfg.robust_epsilon / min(min(cfg.Kp), min(cfg.Kv), min(cfg.K1))))


def bound_35_report(logs, cfg, steady_after=STEADY_AFTER) -> dict:
    """The ultimate bound (35), ``|e| <= sqrt(eps1 / lambda_min(K))`` with
    ``e = (ep, ev, e2)``, against the largest ``|e|`` measured after
    ``steady_after`` seconds."""
    m = window_mask(logs["t"], steady_after)
    e = np.hstack([logs["e1"], logs["e2"]])[m]
    norms = _finite(np.linalg.norm(e, axis=1)) if e.size else np.zeros(0)
    measured = float(norms.max()) if norms.size else None
    bound = bound_35(cfg)
    return {"bound": bound, "max_error_norm_after_s": steady_after, "max_error_norm": measured,
            "bound_over_measured": bound / measured if measured else None}


def reference_report(logs) -> dict:
    """Peak speed of the desired path, from the logged ``pd``."""
    t, pd = logs["t"], logs["pd"]
    if t.size < 2 or not np.isfinite(pd).all():
        return {"peak_speed_m_s": None}
    return {"peak_speed_m_s": float(np.linalg.norm(np.gradient(pd, t, axis=0), axis=1).max())}


def projection_report(logs, robot, scenario) -> dict:
    """How far the adaptive *states* went outside their sets: the exact
    solution of the projected laws never leaves them, an integration step that
    crosses a bound carries the state a little past it (the controller uses
    the states projected back, ``torque_controller``)."""
    out = {}
    if "phi_hat" in logs and logs["phi_hat"].size:
        phi = logs["phi_hat"][:, :robot.lower.size]  # (the chain's; an estimated sensor offset follows them)
        excursion = np.maximum(robot.lower - phi, phi - robot.upper)
        excursion = _finite(excursion)
        out["max_phi_hat_state_excursion_m"] = float(max(excursion.max(), 0.0)) if excursion.size else None
    cfg = scenario.controller
    if "Lw" in logs and logs["Lw"].size and hasattr(cfg, "network"):
        Lw = _finite(logs["Lw"][:, 0])
        out["max_Lw_state_excursion_relative"] = (float(max(Lw.max() / cfg.network.weight_bound - 1.0, 0.0))
                                                  if Lw.size else None)
    return out


#: After a pick-up: the peak error is taken over this long (s) ...
PICKUP_WINDOW = 2.0
#: ... and the error is back when the RMS over a window this long (s) ...
RECOVERY_WINDOW = 0.5
#: ... is within this factor of its RMS before the pick-up.
RECOVERY_FACTOR = 1.5


class Bench(NamedTuple):
    """What the bench report needs of a run: a ``ResolvedScenario`` has all
    four; :func:`bench_parts` makes them from a resolved copy and its arm."""

    scenario: object
    robot: object
    sensor: Optional[ResolvedSensor]
    actuators: Optional[ResolvedActuators]


def bench_parts(robot, scenario) -> Bench:
    """The bench of an already resolved ``scenario`` (``resolution.bench``,
    again: pure and cheap)."""
    return Bench(scenario, robot, resolve_sensor(scenario.robot.sensor),
                 resolve_actuators(scenario.robot.actuators, robot))


def _log_period(t) -> Optional[float]:
    return float(np.median(np.diff(t))) if len(t) > 1 else None


def _per_joint_peak(x):
    x = np.where(np.isfinite(x), np.abs(x), np.nan)
    return np.nanmax(x, axis=0) if x.size and np.isfinite(x).any() else None


def torque_rates(t, tau, sample_period=0.0):
    """``(rates, exact)``: ``|delta tau| / dt`` between log samples (n - 1
    rows).  With a signal held over ``sample_period`` (a fixed-rate
    controller's or a drive's) and a log period no longer than it, each log
    interval holds at most one of its samples, and ``|delta tau| /
    sample_period`` is the rate of each sample step (``exact``).  Otherwise
    (a continuous signal, or a coarser log) a log interval averages over
    several steps, and the largest rate is a LOWER bound of the true one."""
    t, tau = np.asarray(t, dtype=float), np.asarray(tau, dtype=float)
    if len(t) < 2:
        return np.zeros((0, tau.shape[1] if tau.ndim == 2 else 0)), False
    dt, dtau = np.diff(t), np.abs(np.diff(tau, axis=0))
    L = _log_period(t)
    if sample_period > 0 and L <= sample_period * (1.0 + 1e-9):
        return dtau / sample_period, True
    return dtau / np.where(dt > 0, dt, np.nan)[:, None], False


def _rate_note(exact, L, sample_period, what):
    if exact:
        return (f"each of the {what}'s sample steps over its period {sample_period * 1e3:.3g} ms (the log, every "
                f"{L * 1e3:.3g} ms, sees every step)")
    held = (f"the {what}'s samples are every {sample_period * 1e3:.3g} ms" if sample_period > 0
            else f"the {what} is continuous")
    return (f"a LOWER bound: finite differences at the log period {L * 1e3:.3g} ms ({held}), each averaging "
            f"the steps within it")


def _torque_entry(t, tau, limits, rate_limits, sample_period, what, step_period):
    peak = _per_joint_peak(tau)
    rates, exact = torque_rates(t, tau, sample_period)
    peak_rate = _per_joint_peak(rates)
    L = _log_period(t)
    # the command before t = 0 is zero: the first sample is a step, taken over one period
    first = np.abs(tau[0]) if len(t) and t[0] == 0.0 and np.all(np.isfinite(tau[0])) else None

    def over(values, lim):
        if values is None:
            return None, None
        ratio = np.where(np.isfinite(lim), values / lim, 0.0)
        return ratio.tolist(), [i + 1 for i in range(len(lim)) if ratio[i] > 1.0 + 1e-9]

    ratio, joints = over(peak, limits)
    rate_ratio, rate_joints = over(peak_rate, rate_limits)
    return {
        "peak_per_joint_Nm": None if peak is None else peak.tolist(),
        "peak_over_limit": ratio,
        "joints_over_limit": joints,
        "peak_rate_per_joint_Nm_s": None if peak_rate is None else peak_rate.tolist(),
        "peak_rate_over_limit": rate_ratio,
        "joints_over_rate_limit": rate_joints,
        "rate_is": None if L is None else ("exact" if exact else "lower bound"),
        "rate_note": None if L is None else _rate_note(exact, L, sample_period, what),
        "initial_step_per_joint_Nm": None if first is None else first.tolist(),
        "initial_step_rate_per_joint_Nm_s": None if first is None else (first / step_period).tolist(),
    }


def drives_report(logs, bench: Bench) -> Optional[dict]:
    """Per-joint peak commanded torque (``tau``) and torque rate against the
    drives' limits (``robot.actuators``), and the same for what the drives
    applied (``tau_applied``) and what the law asked (``tau_law``) when they
    are logged; None without ``robot.actuators``.  The command before t = 0
    is zero, so the first sample is a step (``initial_step_per_joint_Nm``),
    taken over one controller period (a continuous controller's: over one
    drive period, as the drives see it)."""
    act = bench.actuators
    if act is None or "tau" not in logs:
        return None
    t = logs["t"]
    c = bench.scenario.controller
    controller_period = 1.0 / c.sample_rate_hz if isinstance(c, AdaptiveNn) and c.sample_rate_hz > 0 else 0.0
    out = {"torque_limits_Nm": act.torque_limits.tolist(),
           "torque_rate_limits_Nm_s": act.torque_rate_limits.tolist(),
           "low_pass_hz": act.low_pass_hz, "drive_period_s": act.drive_period, "source": act.source,
           "commanded": _torque_entry(t, logs["tau"], act.torque_limits, act.torque_rate_limits,
                                      controller_period, "controller", controller_period or act.drive_period)}
    if "tau_applied" in logs:
        out["applied"] = _torque_entry(t, logs["tau_applied"], act.torque_limits, act.torque_rate_limits,
                                       act.drive_period, "drive", act.drive_period)
    if "tau_law" in logs:
        peak = _per_joint_peak(logs["tau_law"])
        out["law_peak_per_joint_Nm"] = None if peak is None else peak.tolist()
        out["law_peak_over_limit"] = None if peak is None else (peak / act.torque_limits).tolist()
    if "xi" in logs:
        peak = _per_joint_peak(logs["xi"])
        out["anti_windup_xi_peak_per_joint"] = None if peak is None else peak.tolist()
    return out


def saturation_report(logs) -> Optional[dict]:
    """Time the command limiter held each joint (``saturated``, 1 where
    limited), counted at the log's samples (each stands for one log period)."""
    if "saturated" not in logs:
        return None
    t, sat = logs["t"], np.asarray(logs["saturated"], dtype=float) > 0.5
    L = _log_period(t) or 0.0
    duration = float(t[-1] - t[0] + L) if len(t) else 0.0
    anyj = sat.any(axis=1) if sat.size else np.zeros(len(t), dtype=bool)
    return {
        "time_saturated_per_joint_s": (sat.sum(axis=0) * L).tolist(),
        "time_any_joint_saturated_s": float(anyj.sum() * L),
        "fraction_of_run_any_joint": float(anyj.sum() * L / duration) if duration > 0 else None,
        "first_saturated_s": float(t[anyj][0]) if anyj.any() else None,
        "last_saturated_s": float(t[anyj][-1]) if anyj.any() else None,
        "note": "counted at the log's samples: each stands for one log period",
    }


def _summary(x):
    x = _finite(x)
    if x.size == 0:
        return None
    return {"min": float(x.min()), "mean": float(x.mean()), "median": float(np.median(x)),
            "p99": float(np.percentile(x, 99)), "max": float(x.max())}


def sensor_report(logs, bench: Bench) -> Optional[dict]:
    """What the sensor delivered, from ``pose_stamp`` (the capture time of the
    sample held) and ``sensor_dropout``.

    Samples are taken at ``k / rate_hz``; a new stamp on the log is a
    delivery.  ``samples_taken`` counts those due (``k / rate_hz +
    latency``) before the last log sample; ``delivered`` the stamps of those
    seen on the log; ``dropped`` the difference.  A log coarser than the
    sensor's period can miss a delivery, so then ``delivered`` is a lower
    bound and ``dropped`` is None.  ``sample_age_s`` is ``t - pose_stamp`` at
    every log sample; ``latency_seen_s`` the age of each sample when the log
    first shows it (from the latency to the latency plus a log period)."""
    sensor = bench.sensor
    if sensor is None or "pose_stamp" not in logs or len(logs["t"]) == 0:
        return None
    t, stamp = logs["t"], logs["pose_stamp"][:, 0]
    period, latency = sensor.period, sensor.config.latency
    L = _log_period(t)
    ok = np.isfinite(stamp)
    k = np.full(len(t), np.iinfo(np.int64).min)
    k[ok] = np.round(stamp[ok] / period).astype(np.int64)
    new = np.zeros(len(t), dtype=bool)
    new[1:] = (k[1:] != k[:-1]) & ok[1:]
    new[0] = ok[0]
    # due strictly before the last log sample (one due at that instant may be logged before or after it)
    t_end = float(t[-1])
    taken = max(0, int(np.ceil((t_end - latency - 1e-9) / period)))
    first_seen = new & (k >= 0) & (k < taken)
    delivered = int(np.unique(k[first_seen]).size)
    resolves = L is None or L <= period * (1.0 + 1e-9)
    out = {
        "rate_hz": sensor.config.rate_hz, "latency_s": latency,
        "samples_taken": taken,
        "delivered": delivered,
        "dropped": max(taken - delivered, 0) if resolves else None,
        "dropped_fraction": (max(taken - delivered, 0) / taken if taken else None) if resolves else None,
        "log_sees_every_delivery": bool(resolves),
        "sample_age_s": _summary(t - stamp),
        "latency_seen_s": _summary((t - stamp)[first_seen]),
    }
    if not resolves:
        out["note"] = (f"the log (every {L * 1e3:.3g} ms) is coarser than the sensor ({period * 1e3:.3g} ms): "
                       f"deliveries between two log samples are not seen, 'delivered' is a lower bound")
    if "sensor_dropout" in logs:
        d = np.asarray(logs["sensor_dropout"][:, 0], dtype=float) > 0.5
        starts = np.flatnonzero(d[1:] & ~d[:-1]) + 1
        if d.size and d[0]:
            starts = np.concatenate([[0], starts])
        out["dropout_time_s"] = float(d.sum() * (L or 0.0))
        out["dropout_bursts_seen"] = int(starts.size)
        out["dropout_fraction_of_run"] = float(d.mean()) if d.size else None
    return out


def rotation_angle_between(qa, qb) -> np.ndarray:
    """Angle (rad) of ``R(qa)^T R(qb)`` per row (unit quaternions ``[w, x,
    y, z]``, normalised here): ``2 atan2(|v|, |w|)`` of ``conj(qa) qb``; NaN
    where a row is not finite or not normalisable."""
    qa, qb = np.atleast_2d(np.asarray(qa, dtype=float)), np.atleast_2d(np.asarray(qb, dtype=float))
    na, nb = np.linalg.norm(qa, axis=1), np.linalg.norm(qb, axis=1)
    good = np.isfinite(na) & np.isfinite(nb) & (na > 0.5) & (nb > 0.5)
    qa = np.where(good[:, None], qa / np.where(good, na, 1.0)[:, None], np.nan)
    qb = np.where(good[:, None], qb / np.where(good, nb, 1.0)[:, None], np.nan)
    wa, va, wb, vb = qa[:, 0], qa[:, 1:], qb[:, 0], qb[:, 1:]
    w = wa * wb + np.sum(va * vb, axis=1)
    v = wa[:, None] * vb - wb[:, None] * va - np.cross(va, vb)
    return 2.0 * np.arctan2(np.linalg.norm(v, axis=1), np.abs(w))


def _estimate_errors(t, pose, true, steady_after):
    ep = np.linalg.norm(np.asarray(pose[:, :3]) - np.asarray(true[:, :3]), axis=1)
    angle = np.degrees(rotation_angle_between(true[:, 3:], pose[:, 3:]))
    start, steady, _ = steady_window(t, steady_after)
    return {name: {"t_start": t0, "position_error_m": error_stats(ep[m]), "orientation_error_deg": error_stats(angle[m])}
            for name, m, t0 in (("whole_run", np.ones_like(t, dtype=bool), 0.0), ("steady", steady, start))}


def pose_estimate_report(logs, steady_after=STEADY_AFTER) -> Optional[dict]:
    """How far from the true ``X_SE`` (``true_pose``) the pose the kinematic
    loop used was: the predictor's (``predicted_pose``) and the latest sample
    held (``measured_pose``), both at the same instants; None without
    ``true_pose``."""
    if "true_pose" not in logs:
        return None
    t, true = logs["t"], logs["true_pose"]
    out = {}
    if "predicted_pose" in logs:
        out["predicted"] = _estimate_errors(t, logs["predicted_pose"], true, steady_after)
    if "measured_pose" in logs:
        out["held"] = _estimate_errors(t, logs["measured_pose"], true, steady_after)
    return out or None


def pickup_report(t, e, pickup_time, steady_after=STEADY_AFTER, window=PICKUP_WINDOW,
                  recovery_window=RECOVERY_WINDOW, factor=RECOVERY_FACTOR) -> dict:
    """The position error ``e`` (m, its norm, one per log sample) around a
    pick-up at ``pickup_time``.

    ``rms_before_m``: over ``steady_after < t <= pickup_time`` (None if that
    is empty); ``peak_after_m`` (and when): over ``pickup_time < t <=
    pickup_time + window``; ``recovery_s``: from the pick-up to the start
    ``t0 >= pickup_time`` of the first window ``[t0, t0 + recovery_window)``
    whose RMS is within ``factor`` times ``rms_before_m`` (0 when the
    pick-up did not raise it; None if no such window ends within the run);
    ``steady_rms_excluding_pickup_m``: over ``t > steady_after`` without the
    ``window`` after the pick-up."""
    t, e = np.asarray(t, dtype=float).ravel(), np.asarray(e, dtype=float).ravel()
    tp = float(pickup_time)
    before = (t > steady_after) & (t <= tp)
    after = (t > tp) & (t <= tp + window)
    eb = e[before]
    rms_before = float(np.sqrt(np.mean(eb ** 2))) if eb.size and np.all(np.isfinite(eb)) else None
    ea = e[after]
    peak_after = time_of_peak = None
    if ea.size and np.isfinite(ea).any():
        i = int(np.nanargmax(np.where(np.isfinite(ea), ea, -np.inf)))
        peak_after, time_of_peak = float(ea[i]), float(t[after][i])
    recovery = None
    if rms_before is not None and t.size:
        bad = ~np.isfinite(e)
        c2 = np.concatenate([[0.0], np.cumsum(np.where(bad, 0.0, e) ** 2)])
        cb = np.concatenate([[0], np.cumsum(bad)])
        starts = np.flatnonzero(t >= tp)
        ends = np.searchsorted(t, t[starts] + recovery_window - 1e-9, side="left")
        half = (_log_period(t) or 0.0) / 2
        full = (t[starts] + recovery_window <= t[-1] + half) & (ends > starts)
        starts, ends = starts[full], ends[full]
        count = ends - starts
        rms = np.sqrt((c2[ends] - c2[starts]) / np.maximum(count, 1))
        okw = (cb[ends] - cb[starts] == 0) & (rms <= factor * rms_before)
        if okw.any():
            recovery = float(t[starts[np.argmax(okw)]] - tp)
    rest = (t > steady_after) & ~after
    er = e[rest]
    return {
        "time_s": tp,
        "rms_before_m": rms_before,
        "rms_before_window_s": [float(steady_after), tp],
        "peak_after_m": peak_after,
        "time_of_peak_s": time_of_peak,
        "peak_window_s": float(window),
        "recovery_s": recovery,
        "recovery_rule": (f"the first {recovery_window:g} s window after the pick-up whose RMS is within "
                          f"{factor:g}x the RMS before it"),
        "steady_rms_excluding_pickup_m": (float(np.sqrt(np.mean(er ** 2))) if er.size and np.all(np.isfinite(er))
                                          else None),
    }


def world_tracking_report(logs, steady_after=STEADY_AFTER) -> Optional[dict]:
    """The world-frame error: the true ``X_WE`` (``world_pose``) against the
    reference taken as a pose in ``W`` (what one who ignored the sensor's
    frame ``S`` would see; it differs from the scored S-frame error by about
    the frame's offset ``X_WS``); :func:`tracking_metrics`'s form."""
    if "world_pose" not in logs:
        return None
    w = logs["world_pose"]
    ep, eq = pose_errors(logs["pd"], logs["qd"], w[:, :3], w[:, 3:])
    return errors_report(logs["t"], ep, eq, steady_after)


def bench_report(logs, resolved, steady_after=STEADY_AFTER) -> Optional[dict]:
    """The bench's part of the summary (docs/bench.md): each entry only when
    its signals are logged (or its section given); None when there is none
    (the ideal bench: the summary as it was).

    Args:
        logs: the run's logs (``ClosedLoop.logs``).
        resolved: the ``ResolvedScenario`` (or a :class:`Bench`).
        steady_after: start of the steady window (s).
    Returns:
        ``tracking_scored_from``, ``world_frame_tracking``, ``drives``,
        ``saturation``, ``sensor``, ``pose_estimate``, ``pickup`` (those
        that apply).
    """
    out = {}
    if "true_pose" in logs:
        out["tracking_scored_from"] = ("true_pose: the true X_SE = X_WS^-1 X_WE against the reference, both in "
                                       "the sensor's frame S")
    entries = (("world_frame_tracking", lambda: world_tracking_report(logs, steady_after)),
               ("drives", lambda: drives_report(logs, resolved)),
               ("saturation", lambda: saturation_report(logs)),
               ("sensor", lambda: sensor_report(logs, resolved)),
               ("pose_estimate", lambda: pose_estimate_report(logs, steady_after)))
    for name, make in entries:
        value = make()
        if value is not None:
            out[name] = value
    pickup = resolved.scenario.robot.pickup
    if pickup is not None and len(logs["t"]):
        e = np.linalg.norm(position_errors(logs), axis=1)
        out["pickup"] = {"mass_kg": pickup.mass, **pickup_report(logs["t"], e, pickup.time, steady_after)}
    return out or None


def summary_metrics(logs, robot, scenario, steady_after=STEADY_AFTER, resolved=None) -> dict:
    """Everything ``summary.json`` reports about a run's signals; sections a
    controller does not have (no ``phi_hat``, no network) are None.  On a
    bench (``robot.sensor``, ``actuators``, ``pickup``, or their signals
    logged) ``bench`` is :func:`bench_report` (from ``resolved``, or from
    ``scenario`` and ``robot`` when it is not given); without, it is absent."""
    tau = logs["tau"]
    t = logs["t"]
    _, steady, _ = steady_window(t, steady_after)
    cfg = scenario.controller

    def peaks(x):
        x = np.where(np.isfinite(x), np.abs(x), np.nan)
        return np.nanmax(x, axis=0).tolist() if x.size and np.isfinite(x).any() else None

    def rms(x):
        return np.sqrt(np.nanmean(np.where(np.isfinite(x), x, np.nan) ** 2, axis=0)).tolist() \
            if x.size and np.isfinite(x).any() else None

    out = {
        "tracking": tracking_metrics(logs, steady_after),
        "torque": {"peak_per_joint_Nm": peaks(tau), "rms_per_joint_Nm": rms(tau),
                   "peak_steady_per_joint_Nm": peaks(tau[steady])},
        "joint_range": joint_range_report(logs, robot),
        "reference": reference_report(logs),
        "bound_35": (bound_35_report(logs, cfg, steady_after)
                     if isinstance(cfg, AdaptiveNn) and {"e1", "e2"} <= set(logs) else None),
        "projections": projection_report(logs, robot, scenario),
        "kinematic_estimate": None,
        "network": None,
        "jacobian": None,
    }
    if "phi_hat" in logs and len(t):
        m = robot.lower.size  # the chain's parameters; an estimated sensor offset follows them
        phi_hat = np.clip(logs["phi_hat"][:, :m], robot.lower, robot.upper)
        true_phi = robot.true_phi
        out["kinematic_estimate"] = {
            "parameters": list(robot.parameter_names),
            "true_phi": true_phi.tolist(),
            "initial_phi_hat": phi_hat[0].tolist(),
            "final_phi_hat": phi_hat[-1].tolist(),
            "final_error_norm": float(np.linalg.norm(phi_hat[-1] - true_phi)),
            "initial_error_norm": float(np.linalg.norm(phi_hat[0] - true_phi)),
            "min_phi_hat": np.nanmin(phi_hat, axis=0).tolist() if np.isfinite(phi_hat).any() else None,
            "max_phi_hat": np.nanmax(phi_hat, axis=0).tolist() if np.isfinite(phi_hat).any() else None,
            "final_position_gain_eigenvalues": position_gain_eigenvalues(
                robot, logs["plant_state"][-1, :robot.n], phi_hat[-1]),
        }
        if logs["phi_hat"].shape[1] > m:
            out["sensor_offset_estimate"] = {"initial_d_hat": logs["phi_hat"][0, m:].tolist(),
                                             "final_d_hat": logs["phi_hat"][-1, m:].tolist()}
    if "Lw" in logs and len(t):
        Lw = _finite(logs["Lw"][:, 0])
        out["network"] = {"max_Lw": float(Lw.max()) if Lw.size else None,
                          "weight_bound_Wm": float(cfg.network.weight_bound),
                          "final_Lw": float(logs["Lw"][-1, 0])}
    if "jacobian_condition" in logs and len(t):
        out["jacobian"] = jacobian_report(logs, cfg.max_condition_number)
    bench = bench_report(logs, resolved if resolved is not None else bench_parts(robot, scenario), steady_after)
    if bench is not None:
        out["bench"] = bench
    return out
