"""The sampling rule of the fixed-rate controller: the held loop's stability
number ``h lambda_max(M^-1 (K1 + slope))`` at the start pose, its limits (with
the arm's drive in the loop, lower; with a protocol's tick of delay before it,
or several, lower still), and the rate-aware cap of the robust slope
(``docs/sampling.md`` derives them)."""

import functools
import math
import operator
from dataclasses import dataclass
from typing import Optional

import numpy as np

#: k_u of (23): the constant for which ``delta |e| - e delta tanh(delta e ku / eps) <= eps ku``.
KU = 0.2785


def robust_slope(bound, epsilon):
    """``d gamma1 / d e2`` at ``e2 = 0``: ``2 ku dM1^2 / eps1`` (what makes (23) stiff)."""
    return 2.0 * KU * bound * bound / epsilon


@dataclass(frozen=True)
class DriveLag:
    """The arm's drive in the held loop: its low-pass ``a`` per loop tick and
    the loop tick in controller periods, ``steps >= 1`` (``drive_lag``)."""

    a: float
    steps: float = 1.0


def drive_lag(low_pass_hz, drive_period, period) -> DriveLag:
    """The drive's first-order low-pass ``y <- y + a_d (u - y)``, ``a_d = w / (w
    + 1)``, ``w = 2 pi f h_d`` (libfranka's ``lowpassFilter``; ``f = 0``: ``a_d =
    1``, its tick of delay alone), applied the next tick, as the loop sees it.

    A controller as fast as the drive or slower (``h = N h_d``): the plant
    steps at ``h`` on ``y`` filtered over the ``N`` drive ticks of the held
    command, ``a = 1 - (1 - a_d)^N``, one tick of the loop being ``h``.  A
    faster one (``h_d = N h``): the drive samples the command every ``N``
    periods and holds ``y`` meanwhile, so the loop ticks at ``h_d``: ``a =
    a_d``, ``steps = N``.  Exact for an integer ``N``."""
    a_d = 1.0
    if low_pass_hz > 0.0:
        w = 2.0 * math.pi * low_pass_hz * drive_period
        a_d = w / (w + 1.0)
    if period >= drive_period:
        return DriveLag(a=1.0 - (1.0 - a_d) ** (period / drive_period))
    return DriveLag(a=a_d, steps=drive_period / period)


#: The fixed-rate weight step keeps ``h Gamma_w |S|^2 d_j <= STEP_MARGIN * G_j``
#: (``controller.weight_adaptation.step_normalisation``).
STEP_MARGIN = 0.5


def _delay(command_delay) -> int:
    """``command_delay`` as a whole number of samples >= 0 (ValueError otherwise)."""
    try:
        d = operator.index(command_delay)
    except TypeError:
        d = -1
    if d < 0:
        raise ValueError(f"command_delay must be a whole number of samples >= 0, got {command_delay!r}")
    return d


def _refuse_fast_controller(lag: Optional["DriveLag"], d: int) -> None:
    if d and lag is not None and lag.steps != 1.0:
        raise ValueError(f"a command delay with a controller faster than its drive ({lag.steps:g} samples per "
                         f"drive tick) is not modelled")


def _first_failure(ok, hi: float, low: float = 1e-6, points: int = 400, tol: float = 1e-12) -> float:
    """The first ``x`` in ``(0, hi]`` at which ``ok(x)`` (stacked over an
    array of ``x``) turns false: scanned on a geometric grid from ``low``,
    then bisected to ``tol`` relative; 0 if it fails at ``low``, ``hi`` if
    never."""
    grid = np.geomspace(low, hi, points)
    good = ok(grid)
    if not good[0]:
        return 0.0
    if good.all():
        return hi
    i = int(np.argmin(good))
    lo, up = grid[i - 1], grid[i]
    while up - lo > tol * up:
        mid = 0.5 * (lo + up)
        lo, up = (mid, up) if ok(np.array([mid]))[0] else (lo, mid)
    return float(lo)


def weight_loop_matrix(g, r, a, command_delay: int = 0):
    """One controller period of a mode of law (26)'s fixed-rate step behind
    the drive, ``g = h lambda`` (stacked over ``g``), ``r`` the step (per
    ``G``), ``a`` the drive's low-pass per tick, ``d = command_delay``
    samples before the drive: the state ``[e, N, y, u_1 .. u_d]``,

        e+ = e + y,   N+ = N - g r e,   y+ = y + a (u_d - y),
        u_1+ = N - g e,   u_i+ = u_(i-1)

    (``d = 0``: ``y+ = y + a (N - g e - y)``)."""
    d = _delay(command_delay)
    g = np.asarray(g, dtype=float)
    A = np.zeros(g.shape + (3 + d, 3 + d))
    A[..., 0, 0] = A[..., 0, 2] = A[..., 1, 1] = 1.0
    A[..., 1, 0] = -g * r
    A[..., 2, 2] = 1.0 - a
    if d == 0:
        A[..., 2, 0], A[..., 2, 1] = -a * g, a
    else:
        A[..., 2, 2 + d] = a
        A[..., 3, 0], A[..., 3, 1] = -g, 1.0
        for i in range(4, 3 + d):
            A[..., i, i - 1] = 1.0
    return A


def weight_loop_limit(lag: "DriveLag", command_delay: int = 0, step_scale: float = 1.0) -> float:
    """The largest ``h lambda`` of a mode at which law (26)'s fixed-rate step,
    scaled for the drive (``STEP_MARGIN a / ((1 + a) steps)`` of ``G``,
    ``resolution.gains.weight_step_factor``), keeps the mode's sampled loop
    stable behind the drive (its low-pass ``a`` and tick of delay) and
    ``command_delay`` samples before it (1: the protocol's tick;
    docs/sampling.md, the weight step behind the drive).  Per controller
    period, ``g = h lambda``, ``r`` the step: ``e+ = e + y``, ``N+ = N - g r
    e``, ``y+ = y + a (u - y)`` with ``u = N - g e`` now or ``d`` ticks
    later (:func:`weight_loop_matrix`).  Below it for every mode the step's
    integral is stable; the slow modes' limit on ``r`` is ``a / (1 + a)``
    (the factor's; lower with the delay: 0.121 at 30 Hz and one tick, 0.081
    at five), the stiff ones' lower.  Found on the spectral radius of
    :func:`weight_loop_matrix`: for ``d = 0, 1`` by bisection from 2 (to
    1e-4); for ``d >= 2`` scanned from ``g = 1e-6`` and bisected (1e-12
    relative), 0 where the slow modes are unstable already (the delay past
    the step's margin).  For a controller ``steps`` times faster than the
    drive the limit shrinks by ``steps``, as the drive's own limits do
    (:func:`held_loop_limits`; with a delay not modelled).  ``step_scale``:
    the step scaled down further (:func:`delay_step_scale`).

    Raises:
        ValueError: a delay that is not a whole number of samples >= 0, or a
            delay with a controller faster than the drive."""
    d = _delay(command_delay)
    _refuse_fast_controller(lag, d)
    a = float(lag.a)
    r = STEP_MARGIN * a / (1.0 + a) * float(step_scale)

    def stable(g):
        return np.max(np.abs(np.linalg.eigvals(weight_loop_matrix(g, r, a, d))), axis=-1) < 1.0

    if d >= 2:
        return _first_failure(stable, 2.0) / float(lag.steps)
    lo, hi = 0.0, 2.0
    while hi - lo > 1e-4:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if stable(mid) else (lo, mid)
    return lo / float(lag.steps)


#: Under a delay budget of several ticks the weight step keeps the stiffest
#: mode's ``h lambda`` below this share of its loop's limit (:func:`delay_step_scale`),
#: or, where no step can, below the second.
DELAY_STEP_MARGIN = 0.8
DELAY_STEP_MARGIN_LEAST = 0.95


def delay_step_scale(report: "SamplingReport") -> float:
    """The factor on law (26)'s fixed-rate step (beyond the drive's,
    ``resolution.gains.weight_step_factor``) that keeps the stiffest mode's
    weight loop stable with the report's delay, ``command_delay >= 2`` ticks
    (a budget beyond the protocol's one tick, docs/sampling.md, "A delay of
    several ticks"): the largest in (0, 1] whose :func:`weight_loop_limit`
    is at least ``h lambda_max / DELAY_STEP_MARGIN`` (bisected to 1e-3), or,
    where no step reaches that margin (the held loop's own limit at that
    delay, which a step tending to 0 approaches, is below it), the largest
    whose limit is at least ``h lambda_max / DELAY_STEP_MARGIN_LEAST``.  A
    smaller step is a slower integral of the same law; the slow modes'
    limit on it only rises.  1 without a drive or with at most one tick of
    delay (the step as it was designed), and where no step is stable (the
    held loop unstable, which the sampling rule refuses).  From the start
    pose's ``h lambda_max``, uncapped, also where ``K1``'s modes are capped
    along the path (docs/sampling.md, "Along the path": the smaller step is
    what held the start over LCM with answers several ticks late)."""
    if report.lag is None or report.command_delay < 2:
        return 1.0
    # cached: the controller's start asks for it three times (its note, the
    # weight-loop warning, the block's step); each is a few bisections
    return _delay_step_scale(float(report.lag.a), float(report.lag.steps), int(report.command_delay),
                             float(report.h_lambda))


@functools.lru_cache(maxsize=64)
def _delay_step_scale(a: float, steps: float, d: int, h_lambda: float) -> float:
    lag = DriveLag(a=a, steps=steps)

    def largest(margin):
        need = h_lambda / margin

        def enough(scale):
            return weight_loop_limit(lag, d, scale) >= need

        if enough(1.0):
            return 1.0
        if not enough(1e-3):
            return None
        lo, hi = 1e-3, 1.0
        while hi - lo > 1e-3:
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if enough(mid) else (lo, mid)
        return lo

    for margin in (DELAY_STEP_MARGIN, DELAY_STEP_MARGIN_LEAST):
        scale = largest(margin)
        if scale is not None:
            return scale
    return 1.0


def _where_words(report) -> str:
    """`` on the path at t = ... s`` where the path's value is the larger, else ``""``."""
    if report.path_h_lambda is None or report.worst_h_lambda != report.path_h_lambda:
        return ""
    return f" on the path at t = {report.path_time:.2f} s"


def _delay_words(d: int) -> str:
    return "the protocol's tick of delay" if d == 1 else f"{d} ticks of delay"


def weight_loop_warning(report: "SamplingReport") -> Optional[str]:
    """The line to warn with when the report's ``h lambda_max`` reaches
    :func:`weight_loop_limit` (a drive in the loop; None otherwise)."""
    if report.lag is None:
        return None
    limit = weight_loop_limit(report.lag, report.command_delay, delay_step_scale(report))
    if report.worst_h_lambda < limit:
        return None
    d = report.command_delay
    behind = "the drive's lag" + ("" if not d else " and the protocol's tick" if d == 1 else f" and {d} ticks of delay")
    if limit == 0.0:  # the delay alone takes the slow modes past the step's margin
        return (f"controller.network: law (26)'s fixed-rate step behind {behind} is unstable on every mode, whatever "
                f"h * lambda_max (here {report.worst_h_lambda:.3g}; docs/sampling.md, a delay of several ticks): set "
                f"controller.network.enabled: false")
    return (f"controller.network: h * lambda_max = {report.worst_h_lambda:.3g}{_where_words(report)} reaches {limit:.3g}, where law (26)'s "
            f"fixed-rate step behind {behind} leaves its stiffest mode unstable (docs/sampling.md, the weight step "
            f"behind the drive): lower K1 or the robust slope, or set controller.network.enabled: false")


def held_loop_matrix(c, a: Optional[float] = None, command_delay: int = 0):
    """One loop tick of one eigen-mode of the held loop, ``c = h lambda``
    (stacked over ``c``), the command acting ``d = command_delay`` samples
    late.  Without a drive (``a`` None) the state ``[x, x_1 .. x_d]`` (``x_i
    = x[k-i]``), ``x+ = x - c x_d``: ``z^d (z - 1) + c``.  Behind the drive
    ``[x, y, u_1 .. u_d]``, ``x+ = x - c y``, ``y+ = y + a (u_d - y)`` (``d =
    0``: ``u_d = x``), ``u_1+ = x``, ``u_i+ = u_(i-1)``: ``z^d (z - 1)(z - 1 +
    a) + a c``."""
    d = _delay(command_delay)
    c = np.asarray(c, dtype=float)
    if a is None:
        A = np.zeros(c.shape + (1 + d, 1 + d))
        A[..., 0, 0] = 1.0
        A[..., 0, d] -= c
        for i in range(1, 1 + d):
            A[..., i, i - 1] = 1.0
        return A
    A = np.zeros(c.shape + (2 + d, 2 + d))
    A[..., 0, 0], A[..., 0, 1] = 1.0, -c
    A[..., 1, 1] = 1.0 - a
    A[..., 1, 0 if d == 0 else 1 + d] += a
    if d:
        A[..., 2, 0] = 1.0
        for i in range(3, 2 + d):
            A[..., i, i - 1] = 1.0
    return A


def numeric_held_loop_limits(lag: Optional["DriveLag"] = None, command_delay: int = 0):
    """:func:`held_loop_limits` found numerically, for any delay, from the
    eigenvalues of :func:`held_loop_matrix`: the stable limit the first ``c``
    at which the spectral radius reaches 1, the smooth one the first at which
    the dominant root (the largest modulus) is not real and positive (scanned
    on a grid from ``c = 1e-6``, then bisected to 1e-12 relative; the limits
    shrink by ``steps``, as the analytic ones do).

    Raises:
        ValueError: as :func:`held_loop_limits`."""
    d = _delay(command_delay)
    _refuse_fast_controller(lag, d)
    if lag is None:
        return _numeric_limits(None, d)
    smooth, stable = _numeric_limits(float(lag.a), d)
    return smooth / lag.steps, stable / lag.steps


@functools.lru_cache(maxsize=256)
def _numeric_limits(a: Optional[float], d: int):
    def roots(c):
        return np.linalg.eigvals(held_loop_matrix(c, a, d))

    def stable(c):
        return np.max(np.abs(roots(c)), axis=-1) < 1.0

    def smooth(c):
        z = roots(c)
        top = np.take_along_axis(z, np.argmax(np.abs(z), axis=-1)[..., None], axis=-1)[..., 0]
        return (top.imag == 0.0) & (top.real > 0.0)

    return _first_failure(smooth, 2.5), _first_failure(stable, 2.5)


def held_loop_limits(lag: Optional[DriveLag] = None, command_delay: int = 0):
    """``(smooth, stable)`` limits of ``h lambda`` for one eigen-mode of the
    held loop (docs/sampling.md derives them).

    Without a drive (``lag`` None), ``x+ = (1 - h lambda) x``: smooth (a real,
    non-negative eigenvalue) up to 1, stable below 2.  With the drive's state
    ``y`` in the loop, per loop tick ``T = steps h``: ``x+ = x - T lambda y``,
    ``y+ = y + a (x - y)``, whose characteristic polynomial ``z^2 - (2 - a) z +
    1 - a + a T lambda`` has real roots up to ``T lambda = a / 4`` (where the
    slowest one, ``1 - a/2``, is the smallest it can be) and complex ones of
    modulus ``sqrt(1 - a (1 - T lambda))`` beyond: stable below ``T lambda =
    1``, whatever ``a``.

    ``command_delay = 1``: the command computed from sample k reaches the
    loop one sample later (drake-franka-driver: the answer to tick k's status
    is applied at tick k+1, docs/hardware.md).  Without a drive, ``x+ = x - h
    lambda x_prev``: ``z^2 - z + h lambda``, real roots up to 1/4, stable
    below 1 (the modulus ``sqrt(h lambda)``): the delay moves the bound from 2
    to 1.  With the drive (``steps`` 1): ``y+ = y + a (x_prev - y)``, so
    ``z (z - 1)(z - 1 + a) + a c = 0`` (``c = h lambda``), stable (Jury) below
    ``c* = (sqrt(4 + a^2) - (2 - a)) / (2 a)`` (0.618 at a = 1, the two ticks
    of delay alone; 0.520 at libfranka's 30 Hz and 1 kHz; 1/2 as a -> 0) and
    its two slow roots real up to their double root ``z* = (2 - a + sqrt(1 -
    a + a^2)) / 3``, ``c = -z* (z* - 1)(z* - 1 + a) / a`` (4/27 at a = 1,
    0.0366 at 30 Hz and 1 kHz; the third root is real and negative, small).

    ``command_delay = d >= 2`` (the answer acting ``d`` samples after its
    status: a controller whose answers reach the driver late,
    docs/sampling.md, "A delay of several ticks"): ``z^d (z - 1) + c`` without
    a drive, ``z^d (z - 1)(z - 1 + a) + a c`` behind it
    (:func:`held_loop_matrix`), their limits found numerically
    (:func:`numeric_held_loop_limits`): at 30 Hz and 1 kHz stable below
    0.356, 0.273, 0.223, 0.189 for d = 2..5 (without a drive ``2 sin(pi /
    (2 (2 d + 1)))``, smooth below ``d^d / (d + 1)^(d + 1)``).

    Raises:
        ValueError: a delay that is not a whole number of samples >= 0, or
            one with a controller faster than the drive (``steps > 1``: the
            delay is not a whole loop tick).
    """
    d = _delay(command_delay)
    if not d:
        if lag is None:
            return 1.0, 2.0
        return 0.25 * lag.a / lag.steps, 1.0 / lag.steps
    if d == 1 and lag is None:
        return 0.25, 1.0
    _refuse_fast_controller(lag, d)
    if d >= 2:
        return numeric_held_loop_limits(lag, d)
    a = lag.a
    stable = (math.sqrt(4.0 + a * a) - (2.0 - a)) / (2.0 * a)
    z = (2.0 - a + math.sqrt(1.0 - a + a * a)) / 3.0
    return -z * (z - 1.0) * (z - 1.0 + a) / a, stable


def minimum_rate(max_eigenvalue: float, low_pass_hz: float = 0.0, drive: bool = False, command_delay: int = 0,
                 smooth: bool = False) -> float:
    """The lowest rate (Hz) at which a held loop of ``lambda_max`` =
    ``max_eigenvalue`` (1/s) is stable (``smooth``: smooth), the drive (if
    any, its low-pass at ``low_pass_hz``) ticking at the loop's rate; inf
    where no rate is (a smooth loop behind a low-pass: ``h lambda < a/4``
    needs ``lambda < pi f / 2`` whatever ``h``), ``command_delay`` samples
    of delay before the command acts (any, :func:`held_loop_limits`).  The
    limit is a function of the rate through ``a``; bisection on the period."""
    def margin(h):
        lag = drive_lag(low_pass_hz, h, h) if drive else None
        return held_loop_limits(lag, command_delay)[0 if smooth else 1] - h * max_eigenvalue

    lo, hi = 1e-9, 1.0  # periods: ``lo`` meets the limit, ``hi`` does not (else inf / the slow end)
    if margin(lo) <= 0.0:
        return math.inf
    if margin(hi) > 0.0:
        return 1.0 / hi
    for _ in range(200):
        mid = math.sqrt(lo * hi)
        lo, hi = (mid, hi) if margin(mid) > 0.0 else (lo, mid)
    return 1.0 / lo


@dataclass
class SamplingReport:
    period: float
    robust_slope: float  # d gamma1 / d e2 at 0 (N m s/rad)
    max_eigenvalue: float  # lambda_max(M^-1 (K1 + slope)) at the initial pose (1/s)
    h_lambda: float  # period * max_eigenvalue: < smooth_limit no oscillation, < stable_limit stable
    effective_epsilon: float  # eps1 the rate-aware term uses (= eps1 if no cap)
    lag: Optional[DriveLag] = None  # the drive in the loop (drive_lag), None without one
    command_delay: int = 0  # samples between a sample and its command's effect (1: drake-franka-driver's tick)
    path_h_lambda: Optional[float] = None  # its largest value along the path (resolution.joint_path), if checked
    path_time: Optional[float] = None  # when along the path (s)
    stiffness_cap: Optional[float] = None  # K1's modes capped at this h lambda at every sample (slope_schedule)

    @property
    def worst_h_lambda(self) -> float:
        """``h_lambda``, or its value along the path where that is larger;
        with ``K1``'s modes capped and no robust slope, at most the cap
        (with a slope the cap is not counted: it holds ``K1`` alone)."""
        worst = self.h_lambda if self.path_h_lambda is None else max(self.h_lambda, self.path_h_lambda)
        if self.stiffness_cap is not None and self.robust_slope == 0.0:
            worst = min(worst, self.stiffness_cap)
        return worst

    @property
    def smooth_limit(self) -> float:
        return held_loop_limits(self.lag, self.command_delay)[0]

    @property
    def stable_limit(self) -> float:
        return held_loop_limits(self.lag, self.command_delay)[1]

    @property
    def stable(self) -> bool:
        return self.worst_h_lambda < self.stable_limit

    @property
    def chatters(self) -> bool:
        return self.h_lambda >= self.smooth_limit

    def message(self) -> str:
        number = (f"sampled at {1 / self.period:g} Hz: h * lambda_max(M^-1 (K1 + 2 ku dM1^2/eps1)) = "
                  f"{self.period:g} s * {self.max_eigenvalue:.4g} 1/s = {self.h_lambda:.3g}"
                  + ("" if self.path_h_lambda is None else
                     f" at the start, {self.path_h_lambda:.3g} at most along the path (t = {self.path_time:.2f} s)")
                  + f" (robust slope {self.robust_slope:.4g} N m s/rad, eps1 {self.effective_epsilon:.3g}); "
                  + ("" if self.stiffness_cap is None else
                     f"K1's modes capped at h * lambda = {self.stiffness_cap:.3g} at every sample; "))
        smooth, stable = self.smooth_limit, self.stable_limit
        if self.lag is None and not self.command_delay:
            return number + ("below 1 the held loop is smooth, "
                             "1 to 2 it oscillates, above 2 it is unstable and the robust term chatters")
        d = self.command_delay
        if self.lag is None:
            where = f"with {_delay_words(d)} in the loop"
        else:
            where = ((f"with {_delay_words(d)} and " if d else "with ")
                     + f"the drive's low-pass and tick of delay in the loop (a = {self.lag.a:.3g} per "
                     f"{self.lag.steps * self.period:g} s tick)")
        return number + (f"{where}, below {smooth:.3g} the held loop is smooth, "
                         f"{smooth:.3g} to {stable:.3g} it oscillates, above {stable:.3g} it is unstable")


def _h_lambda(M, K1, slope, period) -> float:
    """``h lambda_max(M^-1 (K1 + slope))``: the held loop's stability number
    (infinite for an infinite slope: a huge bound or a tiny ``eps1``)."""
    gains = np.asarray(K1 + slope, dtype=float)
    if not np.all(np.isfinite(gains)) or np.max(np.abs(gains)) > 1e250:
        return math.inf
    return period * float(np.max(np.linalg.eigvals(np.linalg.solve(M, np.diag(K1 + slope))).real))


def sampling_report(M, K1, bound, epsilon, period, rate_aware=False, target=None, lag=None,
                    command_delay=0) -> SamplingReport:
    """The held loop's stability number of the paper's controller at
    ``period``.

    Args:
        M: the design model's mass matrix at the start pose (what a
            controller designer has).
        K1, bound: per-joint ``K1`` and ``delta_M1`` of (18), (23).
        epsilon: ``eps1`` of (23).
        rate_aware: cap the robust slope (``rate_aware_slope``) at ``target``
            (None: the held loop's smooth limit, ``held_loop_limits``).
        lag: the arm's drive in the loop (``drive_lag``), or None (the
            command applied as it is).
        command_delay: samples of delay before the command acts (0; 1 for
            drake-franka-driver's protocol; more for answers that reach its
            driver late, ``held_loop_limits``).
    Returns:
        A :class:`SamplingReport`; its ``robust_slope`` is the largest joint's.
    """
    K1 = np.asarray(K1, dtype=float)
    bound = np.asarray(bound, dtype=float)
    with np.errstate(over="ignore"):  # an overflowing slope is inf: refused as unstable below
        slope, eps = robust_slope(bound, epsilon), epsilon
    if rate_aware and np.any(bound > 0):
        slope, eps = rate_aware_slope(M, K1, bound, epsilon, period,
                                      held_loop_limits(lag, command_delay)[0] if target is None else target)
    h_lambda = _h_lambda(M, K1, slope, period)
    return SamplingReport(period=period, robust_slope=float(np.max(slope)), max_eigenvalue=h_lambda / period,
                          h_lambda=h_lambda, effective_epsilon=eps, lag=lag, command_delay=command_delay)


def rate_aware_slope(M, K1, bound, epsilon, period, target=1.0):
    """The robust slopes ``c 2 ku dM1^2 / eps1`` with the largest ``c <= 1``
    for which ``h lambda_max(M^-1 (K1 + slopes)) <= target`` (bisection), and
    the ``eps1 / c`` that gives them (one ``eps1`` for all joints)."""
    with np.errstate(over="ignore"):
        nominal = robust_slope(np.asarray(bound, dtype=float), epsilon)
    if not np.all(np.isfinite(nominal)) or _h_lambda(M, K1, nominal, period) <= target:
        return nominal, epsilon
    if _h_lambda(M, K1, 0.0 * nominal, period) > target:
        return 0.0 * nominal, float("inf")  # K1 alone is already too stiff for this period
    lo, hi = 0.0, 1.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _h_lambda(M, K1, mid * nominal, period) <= target else (lo, mid)
    return lo * nominal, epsilon / lo
