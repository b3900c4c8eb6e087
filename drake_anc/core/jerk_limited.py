"""The compiled maths of the streamed-target generator (``!Streamed``,
``controller/target_filter.py``): an online jerk-limited tracker of a
sampled target pose, one discrete step at a time (:func:`filter_update`,
:func:`reference_at`; per axis :func:`axis_jerk`, toward the stopping point
:func:`stop_point` within the safe interval :func:`safe_interval`).

See docs/scenarios.md, "``trajectory: !Streamed``" ("The generator": the
method, its limits and its bounds)."""

from __future__ import annotations

import math

import numpy as np

from .jit import jit
from .layout import slices, total_size
from .rotations import quaternion_product

#: The generator's state: the reference position, velocity, acceleration and
#: the jerk held over the current step (world frame); its orientation (wxyz),
#: angular velocity, acceleration and angular jerk (world frame); the time of
#: the state; the target's first-order hold (from, to, start, duration) and
#: the stamp of the newest target taken.
STATE_LAYOUT = (("p", 3), ("v", 3), ("a", 3), ("j", 3), ("q", 4), ("w", 3), ("alpha", 3), ("jw", 3), ("t", 1),
                ("target_from", 7), ("target_to", 7), ("segment_start", 1), ("segment_duration", 1), ("stamp", 1))
STATE_SIZE = total_size(STATE_LAYOUT)  # 43
_S = slices(STATE_LAYOUT)
P, V, A, J = _S["p"], _S["v"], _S["a"], _S["j"]
Q, W, ALPHA, JW = _S["q"], _S["w"], _S["alpha"], _S["jw"]
T = _S["t"].start
FROM, TO = _S["target_from"], _S["target_to"]
SEGMENT_START, SEGMENT_DURATION, STAMP = _S["segment_start"].start, _S["segment_duration"].start, _S["stamp"].start

#: A target as the generator takes it: ``[p; q_wxyz; stamp]`` (the stamp in s
#: on the sender's clock; below 0: no target yet).
TARGET_SIZE = 8
#: The stamp of "no target" (the generator holds the start pose).
NO_STAMP = -1.0
#: The longest first-order hold between two targets (s): a longer gap in
#: the stream is bridged in this time.
MAX_INTERPOLATION = 0.25
#: The limits' order: ``[max_velocity, max_acceleration, max_jerk,
#: max_angular_velocity, max_angular_acceleration, max_angular_jerk]``.
LIMITS_SIZE = 6
#: Iterations of each bisection (the jerk interval halved to ``2^-60`` of its width).
BISECTIONS = 60
#: Relative slack on the limits for a state that rounding put just past them.
TOLERANCE = 1e-12
#: The stopping point is planned with ``(1 - PLAN_MARGIN)`` of the
#: acceleration limit: the step in which the braking reaches its
#: acceleration cannot follow the continuous plan's corner, and the margin
#: is what lets the next steps catch up without passing the target.
PLAN_MARGIN = 0.01
#: Below ``ORIENTATION_SWITCH * max_angular_jerk * h^3`` of orientation
#: error the orientation is tracked per world axis (the deadbeat landing);
#: above, in the frame of the error.
ORIENTATION_SWITCH = 3.0


# ---------------------------------------------------------------- one axis

@jit
def advance(x, v, a, j, tau):
    """``(x, v, a)`` after ``tau`` at constant jerk ``j`` (exact)."""
    return (x + tau * (v + tau * (0.5 * a + tau * j / 6.0)), v + tau * (a + 0.5 * tau * j), a + tau * j)


@jit
def stop_point(x, v, a, amax, jmax):
    """Where ``(x, v, a)`` comes to rest (``v = a = 0``) in the least time
    with ``|a| <= amax``, ``|j| <= jmax`` (continuous time): the acceleration
    taken to ``-/+ a_p`` at full jerk, held, and brought back to 0 as the
    velocity reaches 0; an acceleration beyond ``amax`` is first brought back
    to it."""
    for _ in range(2):
        s = v + a * abs(a) / (2.0 * jmax)
        if s == 0.0:
            if a == 0.0:
                return x
            return advance(x, v, a, -jmax if a > 0.0 else jmax, abs(a) / jmax)[0]
        d = 1.0 if s > 0.0 else -1.0
        x, v, a = d * x, d * v, d * a  # now the velocity must fall
        if a < -amax:  # decelerating harder than the plan allows: back to -amax first
            x, v, a = advance(x, v, a, jmax, (-amax - a) / jmax)
            x, v, a = d * x, d * v, d * a
            continue
        ap = math.sqrt(max(jmax * v + 0.5 * a * a, 0.0))
        hold = 0.0
        if ap > amax:
            ap = amax
            hold = max((v + a * a / (2.0 * jmax) - amax * amax / jmax) / amax, 0.0)
        x, v, a = advance(x, v, a, -jmax, max((a + ap) / jmax, 0.0))
        x, v, a = advance(x, v, -ap, 0.0, hold)
        return d * advance(x, v, -ap, jmax, ap / jmax)[0]
    return x


@jit
def brake_velocity(v, a, jmax, h):
    """The velocity at which the sampled braking of ``a`` to 0 leaves
    ``(v, a)``: jerk ``-jmax sign(a)`` for whole steps, the rest in one step
    (the acceleration never changes sign within a step, so the velocity
    is monotone in between)."""
    if a == 0.0:
        return v
    m = math.floor(abs(a) / (jmax * h))
    r = abs(a) - m * jmax * h
    gain = h * (m * abs(a) - 0.5 * jmax * h * m * m + 0.5 * r)
    return v + gain if a > 0.0 else v - gain


@jit
def upper_excess(j, v, a, vmax, amax, jmax, h):
    """How far (relative) the step at jerk ``j`` takes the state past the
    upper limits: the next acceleration past ``amax``, the next state's
    braking velocity, or the velocity anywhere in the step, past ``vmax``.
    Nondecreasing in ``j``."""
    a1 = a + h * j
    v1 = v + h * a + 0.5 * h * h * j
    peak = max(v, v1)
    if a > 0.0 and a1 < 0.0:  # the velocity peaks inside the step
        peak = v + a * a / (-2.0 * j)
    return max((a1 - amax) / amax, max((brake_velocity(v1, a1, jmax, h) - vmax) / vmax, (peak - vmax) / vmax))


@jit
def _largest_jerk(v, a, vmax, amax, jmax, h, slack):
    """The largest jerk in ``[-jmax, jmax]`` whose step keeps
    ``upper_excess <= slack``, or -inf if none."""
    if upper_excess(jmax, v, a, vmax, amax, jmax, h) <= slack:
        return jmax
    if upper_excess(-jmax, v, a, vmax, amax, jmax, h) > slack:
        return -np.inf
    lo, hi = -jmax, jmax
    for _ in range(BISECTIONS):
        mid = 0.5 * (lo + hi)
        if upper_excess(mid, v, a, vmax, amax, jmax, h) <= slack:
            lo = mid
        else:
            hi = mid
    return lo


@jit
def safe_interval(v, a, vmax, amax, jmax, h):
    """``(j_lo, j_hi)``: the jerks whose step keeps the axis in the safe set
    ``|a| <= amax``, ``|v| <= vmax`` and the sampled braking velocity within
    ``+-vmax`` (so ``|v| <= vmax`` for ever after, within steps too).  From
    a state in the set the braking jerk is always inside, so the interval is
    never empty; a state rounding put just past a limit gets the jerks that
    keep it within :data:`TOLERANCE`."""
    hi = _largest_jerk(v, a, vmax, amax, jmax, h, 0.0)
    if hi == -np.inf:
        hi = _largest_jerk(v, a, vmax, amax, jmax, h, TOLERANCE)
        if hi == -np.inf:
            hi = -jmax
    lo = -_largest_jerk(-v, -a, vmax, amax, jmax, h, 0.0)
    if lo == np.inf:
        lo = -_largest_jerk(-v, -a, vmax, amax, jmax, h, TOLERANCE)
        if lo == np.inf:
            lo = jmax
    return lo, hi


@jit
def deadbeat(e, v, a, h):
    """The three jerks that bring ``(e, v, a)`` to rest at 0 in three steps
    (the triple integrator's deadbeat sequence)."""
    x, y, z = e / (h * h * h), v / (h * h), a / h
    return (-(x + 2.0 * y + 11.0 / 6.0 * z), 2.0 * x + 3.0 * y + 7.0 / 6.0 * z, -(x + y + z / 3.0))


@jit
def axis_jerk(e, v, a, vmax, amax, jmax, h, resolution):
    """The jerk of one axis over the next step, ``e`` the position minus the
    target (an error within ``resolution`` counts as none): the deadbeat
    landing when it is within the jerk limit and the safe interval, else the
    jerk of the safe interval that puts the stopping point (planned with
    ``(1 - PLAN_MARGIN) amax``) of the next state on the target."""
    lo, hi = safe_interval(v, a, vmax, amax, jmax, h)
    if lo > hi:  # past the limits (not reached from within them): the middle
        return 0.5 * (lo + hi)
    if abs(e) <= resolution:
        e = 0.0
    j0, j1, j2 = deadbeat(e, v, a, h)
    if abs(j0) <= jmax and abs(j1) <= jmax and abs(j2) <= jmax and lo <= j0 <= hi:
        return j0
    plan = amax * (1.0 - PLAN_MARGIN)
    c3, c2 = h * h * h / 6.0, 0.5 * h * h
    e1, v1 = e + h * v + c2 * a, v + h * a
    if stop_point(e1 + c3 * lo, v1 + c2 * lo, a + h * lo, plan, jmax) >= 0.0:
        return lo
    if stop_point(e1 + c3 * hi, v1 + c2 * hi, a + h * hi, plan, jmax) <= 0.0:
        return hi
    for _ in range(BISECTIONS):
        mid = 0.5 * (lo + hi)
        if stop_point(e1 + c3 * mid, v1 + c2 * mid, a + h * mid, plan, jmax) <= 0.0:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


# ---------------------------------------------------------------- rotations

@jit
def conjugate(q):
    return np.array([q[0], -q[1], -q[2], -q[3]])


@jit
def quaternion_exp(r):
    """The unit quaternion of the rotation vector ``r``."""
    angle = math.sqrt(r[0] * r[0] + r[1] * r[1] + r[2] * r[2])
    if angle < 1e-8:
        s, c = 0.5 - angle * angle / 48.0, 1.0 - angle * angle / 8.0
    else:
        s, c = math.sin(0.5 * angle) / angle, math.cos(0.5 * angle)
    return np.array([c, s * r[0], s * r[1], s * r[2]])


@jit
def quaternion_log(q):
    """The rotation vector (angle at most pi) of the unit quaternion ``q``."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    n = math.sqrt(x * x + y * y + z * z)
    k = 2.0 * math.atan2(n, w) / n if n > 1e-12 else 2.0 / max(w, 1e-300)
    return np.array([k * x, k * y, k * z])


@jit
def _cross(a, b):
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


@jit
def rotation_after(q, w, alpha, jw, tau):
    """``q`` (world frame, wxyz) after ``tau`` with the angular velocity
    ``w + alpha s + jw s^2 / 2``: the Magnus expansion of ``R_dot = [w]x R``
    to its second term (the third is ``O(tau^4 |w|^2 |alpha|)``)."""
    turn = tau * (w + tau * (0.5 * alpha + tau * jw / 6.0))
    turn -= (tau ** 3 / 12.0) * _cross(w, alpha) + (tau ** 4 / 24.0) * _cross(w, jw) \
        + (tau ** 5 / 120.0) * _cross(alpha, jw)
    out = quaternion_product(quaternion_exp(turn), q)
    return out / math.sqrt(out @ out)


@jit
def slerp(q0, q1, s):
    """The shorter-way interpolation from ``q0`` (``s = 0``) to ``q1`` (``s = 1``)."""
    if q0 @ q1 < 0.0:
        q1 = -q1
    out = quaternion_product(quaternion_exp(s * quaternion_log(quaternion_product(q1, conjugate(q0)))), q0)
    return out / math.sqrt(out @ out)


@jit
def _error_frame(e):
    """An orthonormal frame (columns) whose first axis is ``e / |e|``."""
    u = e / math.sqrt(e @ e)
    k = 0
    if abs(u[1]) < abs(u[k]):
        k = 1
    if abs(u[2]) < abs(u[k]):
        k = 2
    b = np.zeros(3)
    b[k] = 1.0
    b -= (b @ u) * u
    b /= math.sqrt(b @ b)
    R = np.empty((3, 3))
    R[:, 0] = u
    R[:, 1] = b
    R[:, 2] = _cross(u, b)
    return R


# ---------------------------------------------------------------- the generator

@jit
def initial_state(pose):
    """The generator at rest at ``pose = [p; q_wxyz]``, holding it (no target yet)."""
    s = np.zeros(STATE_SIZE)
    q = pose[3:7] / math.sqrt(pose[3:7] @ pose[3:7])
    s[P] = pose[0:3]
    s[Q] = q
    for at in (FROM.start, TO.start):
        s[at:at + 3] = pose[0:3]
        s[at + 3:at + 7] = q
    s[STAMP] = NO_STAMP
    return s


@jit
def target_at(state, t):
    """``(p, q)`` of the target's first-order hold at ``t``."""
    duration = state[SEGMENT_DURATION]
    s = 1.0 if duration <= 0.0 else min(max((t - state[SEGMENT_START]) / duration, 0.0), 1.0)
    f, g = state[FROM], state[TO]
    return f[0:3] + s * (g[0:3] - f[0:3]), slerp(f[3:7], g[3:7], s)


@jit
def take_target(state, t, target):
    """A target with a new stamp (``>= 0``, finite, a non-zero quaternion)
    starts a first-order hold at ``t`` from where the hold is now to it,
    lasting the interval between the two stamps (at most
    :data:`MAX_INTERPOLATION`; the first target: none)."""
    stamp = target[7]
    if not stamp >= 0.0 or stamp == state[STAMP]:
        return
    for i in range(7):
        if not math.isfinite(target[i]):
            return
    n = math.sqrt(target[3:7] @ target[3:7])
    if not n > 0.0:
        return
    p, q = target_at(state, t)
    state[FROM.start:FROM.start + 3] = p
    state[FROM.start + 3:FROM.stop] = q
    state[TO.start:TO.start + 3] = target[0:3]
    state[TO.start + 3:TO.stop] = target[3:7] / n
    previous = state[STAMP]
    state[SEGMENT_START] = t
    state[SEGMENT_DURATION] = min(max(stamp - previous, 0.0), MAX_INTERPOLATION) if previous >= 0.0 else 0.0
    state[STAMP] = stamp


@jit
def integrate(state, h):
    """The state advanced by one step at its held jerks (in place)."""
    for i in range(3):
        x, v, a = advance(state[P.start + i], state[V.start + i], state[A.start + i], state[J.start + i], h)
        state[P.start + i], state[V.start + i], state[A.start + i] = x, v, a
    w, alpha, jw = state[W].copy(), state[ALPHA].copy(), state[JW].copy()
    state[Q] = rotation_after(state[Q], w, alpha, jw, h)
    state[W] = w + h * (alpha + 0.5 * h * jw)
    state[ALPHA] = alpha + h * jw


@jit
def choose_jerks(state, limits, h):
    """The jerks held over the next step (in place), toward the target's hold
    at the step's end: per position axis; the orientation in the frame of
    its error (the first axis along ``E = log(q_free q_target^*)``, the
    error at the step's end at zero jerk, its limits scaled so that the world
    components stay within theirs; the other two bring their angular
    velocity to rest), each world component then kept in its own safe
    interval; per world axis below :data:`ORIENTATION_SWITCH`."""
    vmax, amax, jmax, wmax, alpha_max, jw_max = limits[0], limits[1], limits[2], limits[3], limits[4], limits[5]
    rp, rq = target_at(state, state[T] + h)
    for i in range(3):
        x, r = state[P.start + i], rp[i]
        state[J.start + i] = axis_jerk(x - r, state[V.start + i], state[A.start + i], vmax, amax, jmax, h,
                                       1e-15 * max(abs(x), abs(r)))
    w, alpha = state[W].copy(), state[ALPHA].copy()
    E = quaternion_log(quaternion_product(rotation_after(state[Q], w, alpha, np.zeros(3), h), conjugate(rq)))
    angle = math.sqrt(E @ E)
    if angle <= ORIENTATION_SWITCH * jw_max * h * h * h:
        for i in range(3):
            e = E[i] - h * w[i] - 0.5 * h * h * alpha[i]
            state[JW.start + i] = axis_jerk(e, w[i], alpha[i], wmax, alpha_max, jw_max, h, 1e-15)
        return
    R = _error_frame(E)
    wf, af = R.T @ w, R.T @ alpha
    scale = 1.0 / max(abs(R[0, 0]), max(abs(R[1, 0]), abs(R[2, 0])))
    jf = np.empty(3)
    jf[0] = axis_jerk(angle - h * wf[0] - 0.5 * h * h * af[0], wf[0], af[0], scale * wmax, scale * alpha_max,
                      scale * jw_max, h, 1e-15)
    for k in (1, 2):
        jf[k] = axis_jerk(-h * wf[k] - 0.5 * h * h * af[k], wf[k], af[k], wmax, alpha_max, jw_max, h, 1e-15)
    jw = R @ jf
    for i in range(3):
        lo, hi = safe_interval(w[i], alpha[i], wmax, alpha_max, jw_max, h)
        state[JW.start + i] = 0.5 * (lo + hi) if lo > hi else min(max(jw[i], lo), hi)


@jit
def filter_update(state, t, target, limits, h):
    """The state after the generator's update at ``t`` (a multiple of ``h``
    after the state's time): the steps up to ``t`` (more than one when
    updates were skipped, each choosing its jerks), then the ``target``
    (``TARGET_SIZE``) taken and the jerks of the next step chosen."""
    s = state.copy()
    n = int(round((t - s[T]) / h))
    for i in range(n):
        integrate(s, h)
        s[T] += h
        if i < n - 1:
            choose_jerks(s, limits, h)
    s[T] = t
    take_target(s, t, target)
    choose_jerks(s, limits, h)
    return s


@jit
def reference_at(state, t, h):
    """The 19-wide reference ``[pd; pd_dot; pd_ddot; qd; wd; wd_dot]`` at
    ``t`` within the state's step (held at its end past it): the held jerks
    integrated exactly, the orientation by :func:`rotation_after`."""
    tau = min(max(t - state[T], 0.0), h)
    out = np.zeros(19)
    for i in range(3):
        x, v, a = advance(state[P.start + i], state[V.start + i], state[A.start + i], state[J.start + i], tau)
        out[i], out[3 + i], out[6 + i] = x, v, a
    w, alpha, jw = state[W], state[ALPHA], state[JW]
    out[9:13] = rotation_after(state[Q], w, alpha, jw, tau)
    out[13:16] = w + tau * (alpha + 0.5 * tau * jw)
    out[16:19] = alpha + tau * jw
    return out


@jit
def scheduled_target(times, offsets, start, t):
    """The newest of a list of targets given relative to ``start`` (``times``
    increasing; ``offsets[i] = [d; q_i]``: the position ``p_start + d``, the
    orientation ``q_start q_i``) whose time has come at ``t``, as a target
    (``TARGET_SIZE``, its time the stamp), or no target."""
    out = np.zeros(TARGET_SIZE)
    out[3] = 1.0
    out[7] = NO_STAMP
    k = -1
    for i in range(times.size):
        if times[i] <= t + 1e-9:
            k = i
    if k >= 0:
        out[0:3] = start[0:3] + offsets[k, 0:3]
        q = quaternion_product(start[3:7], offsets[k, 3:7])
        out[3:7] = q / math.sqrt(q @ q)
        out[7] = times[k]
    return out


@jit
def run_schedule(state, k, t_end, times, offsets, start, limits, h):
    """The generator fed a list of targets (:func:`scheduled_target`) at its
    updates ``k h, (k + 1) h, ...`` up to ``t_end``; returns the state and
    the index of the next update."""
    s = state
    while k * h <= t_end + 1e-12:
        t = k * h
        s = filter_update(s, t, scheduled_target(times, offsets, start, t), limits, h)
        k += 1
    return s, k
