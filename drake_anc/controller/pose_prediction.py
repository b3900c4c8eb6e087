"""The pose the kinematic loop uses on a bench with a real pose sensor: the
latest sample (or, with a filter time, an anchor filtered over the samples)
carried to now by the encoders with the estimated kinematics, its freshness,
and the composite term time-aligned with the sample.

A block inside the torque controller (``torque_controller``), declared only
when the scenario has ``robot.sensor``; docs/blocks.md, "The pose predictor".
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem
from pydrake.systems.primitives import ConstantVectorSource, Demultiplexer, Multiplexer

from ..core import chain
from ..core.chain import ChainConstants
from ..core.jit import jit
from ..core.layout import P_WE, POSE_SIZE, Q_WE
from ..core.rotations import quaternion_from_rotation, quaternion_product, rotation_from_wxyz, transpose_times
from .estimator import clip_to_box

#: The box of the estimated sensor offset ``d_hat``: +-0.05 m per axis about 0.
OFFSET_BOUND = 0.05
#: The entries of ``d_hat`` (the sensor frame's translation) appended to ``phi_hat``.
OFFSET_SIZE = 3
#: A sample is fresh while its age ``t - stamp`` is at most ``latency + FRESH_PERIODS / rate``.
FRESH_PERIODS = 1.5
#: The encoder history covers ``latency + HISTORY_PERIODS / rate``.
HISTORY_PERIODS = 3.0
#: The history's period in continuous time (s).
CONTINUOUS_HISTORY_PERIOD = 1e-3
#: Slack (s) on the stamp comparisons (a stamp computed twice may differ in its last bit).
STAMP_TOLERANCE = 1e-9

#: The entries of the predictor's state before the history: the newest
#: history sample's time, the latched stamp, then ``theta(t_m)`` latched (n).
_NEWEST, _LATCHED_STAMP, _LATCHED_THETA = 0, 1, 2
#: The entries of the filter's state (a group of its own, only with a filter
#: time): 1 once anchored, the anchor ``p_a`` (3) and ``q_a`` (4, wxyz) at the
#: latched stamp, the position residual's rate ``b`` (3).
_ANCHORED, _ANCHOR_P, _ANCHOR_Q, _RESIDUAL_RATE = 0, 1, 4, 8
#: The size of the filter's state.
ANCHOR_SIZE = 11


class SensorModel(NamedTuple):
    """What the controller knows of its pose sensor and how it uses it."""

    mode: str  #: ``"encoders"`` (predict) or ``"hold"`` (the sample as it is)
    latency: float  #: the sensor's latency (s); the age of a sample just delivered
    rate_hz: float  #: its sample rate (Hz)
    history_period: float  #: the encoder history's period (s): the controller's, or 1 ms in continuous time
    estimate_offset: bool = False  #: ``phi_hat`` ends with ``d_hat`` (3)
    filter_time: float = 0.0  #: the anchor filter's time constant (s); 0: the latest sample itself

    @property
    def filtered(self) -> bool:
        """The anchor is filtered (``encoders`` with a filter time > 0)."""
        return self.mode == "encoders" and self.filter_time > 0

    @property
    def fresh_age(self) -> float:
        """The oldest age (s) of a fresh sample: ``latency + 1.5 / rate``."""
        return self.latency + FRESH_PERIODS / self.rate_hz

    @property
    def history_length(self) -> int:
        """Samples in the history: enough for ``latency + 3 / rate`` behind the newest, plus one."""
        return int(np.ceil((self.latency + HISTORY_PERIODS / self.rate_hz) / self.history_period - 1e-9)) + 2

    @property
    def offset_size(self) -> int:
        return OFFSET_SIZE if self.estimate_offset else 0


def sensor_model(sensor, mode, period, estimate_offset=False, filter_time=0.0) -> SensorModel:
    """The :class:`SensorModel` of a resolved sensor (``resolution.ResolvedSensor``).

    Args:
        sensor: the resolved ``robot.sensor``.
        mode: ``controller.pose_prediction``.
        period: the controller's period (0: continuous time, a 1 ms history).
        estimate_offset: ``controller.estimate_sensor_offset``.
        filter_time: ``controller.pose_filter_time`` (s).
    """
    c = sensor.config
    return SensorModel(mode, float(c.latency), float(c.rate_hz), float(period) if period > 0
                       else CONTINUOUS_HISTORY_PERIOD, bool(estimate_offset), float(filter_time))


def with_offset(initial_estimate, lower, upper, gain):
    """The estimator's ``(initial, lower, upper, gain)`` with ``d_hat``
    appended: 0 in the box ``+-OFFSET_BOUND``, each with the largest of the chain's gains."""
    pad = np.ones(OFFSET_SIZE)
    gain = np.asarray(gain, dtype=float)
    return (np.concatenate([initial_estimate, 0.0 * pad]), np.concatenate([lower, -OFFSET_BOUND * pad]),
            np.concatenate([upper, OFFSET_BOUND * pad]), np.concatenate([gain, gain.max() * pad]))


class PredictorSettings(NamedTuple):
    """The constants of :func:`predict_pose`, after the chain's."""

    lower: np.ndarray  #: (m + k,) the box of ``phi_hat`` (with ``d_hat``'s)
    upper: np.ndarray  #: (m + k,)
    encoders: bool  #: predict (True) or hold the sample (False)
    fresh_age: float  #: ``latency + 1.5 / rate`` (s)
    period: float  #: the history's period (s)
    offset: bool  #: ``phi_hat`` ends with ``d_hat`` (3)
    filter_time: float  #: the anchor filter's time constant (s); 0: none


@jit
def product3(A, B):
    """``A B`` of two 3 x 3 arrays, written out."""
    out = np.empty((3, 3))
    for r in range(3):
        for c in range(3):
            out[r, c] = A[r, 0] * B[0, c] + A[r, 1] * B[1, c] + A[r, 2] * B[2, c]
    return out


@jit
def encoder_angles_at(stamp, t, theta, state, period):
    """``theta(stamp)`` from the history in ``state`` (newest first, at
    ``state[0] - i period``) and the encoders now (``theta`` at ``t``),
    interpolated linearly; held at the oldest sample beyond the history."""
    n = theta.size
    start = _LATCHED_THETA + n
    rows = (state.size - start) // n
    newest = state[_NEWEST]
    out = np.empty(n)
    if stamp >= t:
        out[:] = theta
        return out
    if stamp >= newest:  # between the newest sample and now (t > stamp >= newest)
        w = (stamp - newest) / (t - newest)
        for j in range(n):
            out[j] = state[start + j] + w * (theta[j] - state[start + j])
        return out
    s = (newest - stamp) / period
    i = int(np.floor(s))
    if i >= rows - 1:
        out[:] = state[start + (rows - 1) * n:]
        return out
    f = s - i
    a, b = start + i * n, start + (i + 1) * n
    for j in range(n):
        out[j] = (1.0 - f) * state[a + j] + f * state[b + j]
    return out


@jit
def latched_angles(stamp, t, theta, state, period):
    """``theta(t_m)`` of the sample stamped ``stamp``: the latched value when
    the stamp is the latched one, else from the history."""
    n = theta.size
    if abs(stamp - state[_LATCHED_STAMP]) <= STAMP_TOLERANCE:
        return state[_LATCHED_THETA:_LATCHED_THETA + n].copy()
    return encoder_angles_at(stamp, t, theta, state, period)


@jit
def history_step(t, theta, stamp, state, period):
    """The predictor's update at ``t``: ``theta(t_m)`` of the current sample
    latched, ``theta(t)`` pushed onto the history (the oldest dropped).  When
    ``t`` is ``m > 1`` periods after the newest row (samples not run: a
    controller over LCM that skipped missed statuses), the ``m - 1`` rows
    between are filled by linear interpolation, so that row ``i`` stays at
    ``t - i period``."""
    n = theta.size
    start = _LATCHED_THETA + n
    rows = (state.size - start) // n
    out = np.empty(state.size)
    out[_NEWEST] = t
    out[_LATCHED_STAMP] = stamp
    out[_LATCHED_THETA:start] = latched_angles(stamp, t, theta, state, period)
    m = min(max(1, int(np.round((t - state[_NEWEST]) / period))), rows)
    out[start:start + n] = theta
    for i in range(1, m):
        w = i / m  # of the way back from theta(t) to the old newest row, at t - m period
        for j in range(n):
            out[start + i * n + j] = (1.0 - w) * theta[j] + w * state[start + j]
    out[start + m * n:] = state[start:state.size - m * n]
    return out


@jit
def geodesic_step(q_from, q_to, fraction):
    """``q_from (q_from^* q_to)^fraction``: the rotation ``fraction`` of the way
    from ``q_from`` to ``q_to`` along the shortest arc (``Exp(fraction
    Log(R_from^T R_to))``, slerp), canonical (``w >= 0``)."""
    d = quaternion_product(np.array([q_from[0], -q_from[1], -q_from[2], -q_from[3]]), q_to)
    if d[0] < 0.0:
        d = -d
    sine = np.sqrt(d[1] * d[1] + d[2] * d[2] + d[3] * d[3])
    out = q_from.copy()
    if sine > 0.0:
        half = fraction * np.arctan2(sine, d[0])
        c, k = np.cos(half), np.sin(half) / sine
        out = quaternion_product(q_from, np.array([c, k * d[1], k * d[2], k * d[3]]))
    norm = np.sqrt(out[0] * out[0] + out[1] * out[1] + out[2] * out[2] + out[3] * out[3])
    if out[0] < 0.0:
        norm = -norm
    return out / norm


@jit
def model_position(R, lengths, base_position):
    """``p_hat``: the base origin plus the chain's terms ``R_{W,K_i} t_i``."""
    terms = chain.position_terms(R, lengths)
    p = base_position.copy()
    for i in range(terms.shape[0]):
        p += terms[i]
    return p


@jit
def filtered_anchor(t, theta, sample, stamp, phi_state, state, anchor, kinematics, settings):
    """The anchor filter's state after the sample ``[p_m; q_m]`` stamped ``stamp``.

    The state is ``[anchored; p_a; q_a; b]``: the filtered pose at the latched
    stamp ``t_a`` (angles ``theta_a``) and the position residual's rate.  The
    same sample (the latched stamp) leaves it as it is; before any anchor (or
    for a stamp not after ``t_a``) the anchor is the sample, ``b = 0``.  A new
    sample at ``theta_k = theta(stamp)``, ``dt = stamp - t_a``, ``xi = exp(-dt
    / filter_time)``: the prior ``p^- = p_a + p_hat(theta_k) - p_hat(theta_a)
    + b dt``, ``R^- = R_a R_hat(theta_a)^T R_hat(theta_k)`` (the estimated
    chain, ``phi_hat`` clipped to its box), then ``p_a = p^- + (1 - xi^2)
    (p_m - p^-)``, ``b += (1 - xi)^2 / dt (p_m - p^-)`` (the fading-memory
    line of the position residual ``p_m - p_hat``) and ``R_a = R^- Exp((1 -
    xi) Log(R^-T R_m))`` (the first-order filter of the orientation residual
    ``R_m R_hat^T``, on SO(3)).
    """
    kin, s = ChainConstants(*kinematics), PredictorSettings(*settings)
    n = theta.size
    latched = state[_LATCHED_STAMP]
    if anchor[_ANCHORED] != 0.0 and abs(stamp - latched) <= STAMP_TOLERANCE:
        return anchor.copy()
    out = np.zeros(ANCHOR_SIZE)
    out[_ANCHORED] = 1.0
    if anchor[_ANCHORED] == 0.0 or not stamp - latched > STAMP_TOLERANCE:
        out[_ANCHOR_P:_ANCHOR_Q] = sample[P_WE]
        out[_ANCHOR_Q:_RESIDUAL_RATE] = sample[Q_WE]
        return out
    m = kin.uncertain.size
    phi = clip_to_box(phi_state, s.lower, s.upper)
    lengths = kin.lengths.copy()
    for j in range(m):
        lengths[kin.uncertain[j]] = phi[j]
    theta_k = encoder_angles_at(stamp, t, theta, state, s.period)
    R_k, _ = chain.frames(theta_k, kin.base_rotation, kin.fixed_rotations, kin.axes)
    R_a, _ = chain.frames(state[_LATCHED_THETA:_LATCHED_THETA + n], kin.base_rotation, kin.fixed_rotations,
                          kin.axes)
    dt = stamp - latched
    b = anchor[_RESIDUAL_RATE:]
    prior = (anchor[_ANCHOR_P:_ANCHOR_Q] + model_position(R_k, lengths, kin.base_position)
             - model_position(R_a, lengths, kin.base_position) + b * dt)
    turn = transpose_times(product3(R_a[n], kin.tool_rotation), product3(R_k[n], kin.tool_rotation))
    prior_q = quaternion_from_rotation(product3(rotation_from_wxyz(anchor[_ANCHOR_Q:_RESIDUAL_RATE]), turn))
    xi = np.exp(-dt / s.filter_time)
    innovation = sample[P_WE] - prior
    out[_ANCHOR_P:_ANCHOR_Q] = prior + (1.0 - xi * xi) * innovation
    out[_RESIDUAL_RATE:] = b + (1.0 - xi) * (1.0 - xi) / dt * innovation
    out[_ANCHOR_Q:_RESIDUAL_RATE] = geodesic_step(prior_q, sample[Q_WE], 1.0 - xi)
    return out


@jit
def predict_pose(t, x, sample, stamp, phi_state, state, anchor, kinematics, settings):
    """``[predicted_pose (7); pose_fresh (1); prediction_term (m + k)]``.

    Args:
        t: now (s).
        x: ``[theta; thd]`` now (the encoders).
        sample: the latest delivered sample ``[p_m; q_m]`` (7), taken at ``stamp``.
        phi_state: the estimator's state (clipped here to the box, 27), ``d_hat`` last when estimated.
        state: the predictor's discrete state (newest time, latched stamp
            and angles, history).
        anchor: the filter's state (:func:`filtered_anchor`; unused without a filter time).
        kinematics: the chain's :class:`~drake_anc.core.chain.ChainConstants` (a plain tuple).
        settings: the :class:`PredictorSettings` (a plain tuple).

    Returns:
        ``encoders``: ``R = R_m R_hat(theta_m)^T R_hat(theta)``, ``p = p_m +
        p_hat(theta) - p_hat(theta_m)`` with ``theta_m = theta(stamp)``
        (``hold``: the sample); with a filter time ``R_a`` and ``p_a + b
        min(t - stamp, fresh_age)`` in place of ``R_m``, ``p_m`` (the anchor
        after the sample; the residual's trend held once the sample is
        stale); 1 while ``t - stamp <= fresh_age``, else 0;
        ``[F(theta_m)^T r; r]``, ``r = p_hat(theta_m) + d_hat - p_m`` (the
        composite term at the sample's time; ``r`` only with ``d_hat``),
        zero when not fresh.
    """
    kin, s = ChainConstants(*kinematics), PredictorSettings(*settings)
    n = kin.axes.shape[0]
    m = kin.uncertain.size
    k = phi_state.size - m
    theta = x[:n]
    theta_m = latched_angles(stamp, t, theta, state, s.period)
    phi = clip_to_box(phi_state, s.lower, s.upper)
    lengths = kin.lengths.copy()
    for j in range(m):
        lengths[kin.uncertain[j]] = phi[j]
    R_m, _ = chain.frames(theta_m, kin.base_rotation, kin.fixed_rotations, kin.axes)
    terms_m = chain.position_terms(R_m, lengths)
    p_hat_m = kin.base_position.copy()
    for i in range(terms_m.shape[0]):
        p_hat_m += terms_m[i]
    p_m = sample[P_WE]
    out = np.zeros(POSE_SIZE + 1 + m + k)
    if s.encoders and s.filter_time > 0.0:
        a = filtered_anchor(t, theta, sample, stamp, phi, state, anchor, kinematics, settings)
        R, _ = chain.frames(theta, kin.base_rotation, kin.fixed_rotations, kin.axes)
        trend = min(t - stamp, s.fresh_age)
        out[:3] = (a[_ANCHOR_P:_ANCHOR_Q] + a[_RESIDUAL_RATE:] * trend + model_position(R, lengths, kin.base_position)
                   - p_hat_m)
        turn = transpose_times(product3(R_m[n], kin.tool_rotation), product3(R[n], kin.tool_rotation))
        out[3:POSE_SIZE] = quaternion_from_rotation(product3(rotation_from_wxyz(a[_ANCHOR_Q:_RESIDUAL_RATE]), turn))
    elif s.encoders:
        R, _ = chain.frames(theta, kin.base_rotation, kin.fixed_rotations, kin.axes)
        terms = chain.position_terms(R, lengths)
        p = p_m - p_hat_m
        for i in range(terms.shape[0]):
            p += terms[i]
        # R_m R_hat(theta_m)^T R_hat(theta), R_hat = R_{W,K_n} R_tool (no phi in it: E10)
        turn = transpose_times(product3(R_m[n], kin.tool_rotation), product3(R[n], kin.tool_rotation))
        out[:3] = p
        out[3:POSE_SIZE] = quaternion_from_rotation(product3(rotation_from_wxyz(sample[Q_WE]), turn))
    else:
        out[:POSE_SIZE] = sample
    if t - stamp <= s.fresh_age + STAMP_TOLERANCE:
        out[POSE_SIZE] = 1.0
        r = p_hat_m - p_m
        if s.offset:
            r += phi[m:m + 3]
        F = chain.position_basis(R_m, kin.uncertain)
        at = POSE_SIZE + 1
        for j in range(m):
            out[at + j] = F[0, j] * r[0] + F[1, j] * r[1] + F[2, j] * r[2]
        if s.offset:
            out[at + m:at + m + 3] = r
    return out


class PosePredictor(LeafSystem):
    """The pose the kinematic loop uses, from a real sensor's latest sample
    and the encoders, with the *estimated* kinematics (``phi_hat``).

    .. pydrake_system::

        name: PosePredictor
        input_ports:
        - joint_state
        - measured_pose
        - pose_stamp
        - phi_hat
        output_ports:
        - prediction

    Inputs: ``joint_state`` ``[theta; thd]`` (2n, the encoders now),
    ``measured_pose`` the latest delivered sample ``[p_m; q_m]`` (7, in the
    sensor's frame, which the controller takes for the world), ``pose_stamp``
    its capture time ``t_m`` (1), ``phi_hat`` the estimator's state (m, or
    m + 3 with ``d_hat`` last).  Output ``prediction`` =
    ``[predicted_pose (7); pose_fresh (1); prediction_term (m + k)]``
    (:func:`predict_pose`), one compiled call per evaluation; the torque
    controller names the parts.

    State: ``theta`` every ``history_period`` (``history_length`` samples,
    covering ``latency + 3 / rate``, the newest first), and ``theta(t_m)`` of
    the current sample, latched at the first update that sees it, so the
    prediction continues through a dropout of any length.  At initialization
    the history is filled with the angles then (the arm at rest before
    t = 0) and the current sample's angles latched.

    With a filter time (``encoders`` only) a second state group holds the
    anchor (:func:`filtered_anchor`): the pose at the latched stamp filtered
    over the samples, updated with the latch; at initialization the current
    sample, its residual's rate 0.  Without one nothing of it is declared.

    Args:
        kinematics: the controller's :class:`~drake_anc.core.chain.SerialChain`.
        sensor: the :class:`SensorModel`.
        parameter_box: ``(lower, upper)`` of the chain's parameters (27)
            (``d_hat``'s ``+-OFFSET_BOUND`` is appended here).
        initial_positions: ``theta`` of the default state's history (zeros if None).
    """

    def __init__(self, kinematics, sensor: SensorModel, parameter_box, initial_positions=None):
        super().__init__()
        if sensor.mode not in ("encoders", "hold"):
            raise ValueError(f"mode must be 'encoders' or 'hold', got {sensor.mode!r}")
        n, m, k = kinematics.n, kinematics.num_parameters, sensor.offset_size
        self.n, self.m, self.sensor = n, m, sensor
        self.size = POSE_SIZE + 1 + m + k
        lower, upper = (np.ascontiguousarray(np.broadcast_to(np.asarray(b, dtype=float), (m,))) for b in parameter_box)
        if k:
            lower, upper = np.concatenate([lower, -OFFSET_BOUND * np.ones(k)]), np.concatenate(
                [upper, OFFSET_BOUND * np.ones(k)])
        self._arguments = (tuple(kinematics.kernel_constants()),
                           tuple(PredictorSettings(lower, upper, sensor.mode == "encoders", sensor.fresh_age,
                                                   sensor.history_period, bool(k),
                                                   sensor.filter_time if sensor.filtered else 0.0)))
        theta0 = np.zeros(n) if initial_positions is None else np.asarray(initial_positions, dtype=float)
        self._rows = sensor.history_length
        self._x = self.DeclareVectorInputPort("joint_state", 2 * n)
        self._sample = self.DeclareVectorInputPort("measured_pose", POSE_SIZE)
        self._stamp = self.DeclareVectorInputPort("pose_stamp", 1)
        self._phi = self.DeclareVectorInputPort("phi_hat", m + k)
        self._index = self.DeclareDiscreteState(BasicVector(self.filled_state(0.0, -np.inf, theta0)))
        self._anchor = self.DeclareDiscreteState(ANCHOR_SIZE) if sensor.filtered else None
        self._no_anchor = np.zeros(0)
        self.DeclareInitializationDiscreteUpdateEvent(self._initialize)
        self.DeclarePeriodicDiscreteUpdateEvent(sensor.history_period, 0.0, self._update)
        self.DeclareVectorOutputPort("prediction", self.size, self._calc, prerequisites_of_calc={
            self.time_ticket(), self.all_input_ports_ticket(), self.xd_ticket()})

    def filled_state(self, t, stamp, theta) -> np.ndarray:
        """The state with every history sample ``theta`` (newest at ``t``) and
        ``theta`` latched for ``stamp``."""
        theta = np.asarray(theta, dtype=float)
        return np.concatenate([[t, stamp], theta, np.tile(theta, self._rows)])

    def _initialize(self, context, discrete_state):
        discrete_state.get_mutable_vector(self._index).SetFromVector(self.filled_state(
            context.get_time(), self._stamp.Eval(context)[0], self._x.Eval(context)[:self.n]))
        if self._anchor is not None:
            discrete_state.get_mutable_vector(self._anchor).SetFromVector(
                np.concatenate([[1.0], self._sample.Eval(context), np.zeros(3)]))

    def _anchor_value(self, context):
        return self._no_anchor if self._anchor is None else context.get_discrete_state(self._anchor).get_value()

    def _update(self, context, discrete_state):
        t, theta, stamp = context.get_time(), self._x.Eval(context)[:self.n], self._stamp.Eval(context)[0]
        state = context.get_discrete_state(self._index).get_value()
        anchor = self._anchor_value(context)
        if self._anchor is not None and (anchor[_ANCHORED] == 0.0 or abs(stamp - state[_LATCHED_STAMP])
                                         > STAMP_TOLERANCE):  # a new sample: from the state before the latch
            discrete_state.get_mutable_vector(self._anchor).SetFromVector(filtered_anchor(
                t, theta, self._sample.Eval(context), stamp, self._phi.Eval(context), state, anchor,
                *self._arguments))
        discrete_state.get_mutable_vector(self._index).SetFromVector(history_step(
            t, theta, stamp, state, self.sensor.history_period))

    def _calc(self, context, output):
        output.SetFromVector(predict_pose(
            context.get_time(), self._x.Eval(context), self._sample.Eval(context), self._stamp.Eval(context)[0],
            self._phi.Eval(context), context.get_discrete_state(self._index).get_value(),
            self._anchor_value(context), *self._arguments))


def add_pose_side(builder, terms, kinematics, sensor: SensorModel, parameter_box, outputs):
    """Adds a :class:`PosePredictor` before the torque controller's ``terms``
    inside the controller's builder: exports ``joint_state``,
    ``measured_pose``, ``pose_stamp``, ``phi_hat`` (to both), feeds the
    prediction to ``terms``' ``measured_pose`` and the flag to its
    ``pose_fresh``, and sets ``outputs``' ``prediction_term`` (the predictor's),
    ``predicted_pose`` and ``pose_fresh``; with ``d_hat``, ``regression_term``
    gets its 3 zero rows.

    Returns:
        The predictor.
    """
    m, k = terms.m, sensor.offset_size
    predictor = builder.AddNamedSystem("pose_predictor", PosePredictor(kinematics, sensor, parameter_box))
    builder.ExportInput(terms.GetInputPort("joint_state"), "joint_state")
    builder.ConnectInput("joint_state", predictor.GetInputPort("joint_state"))
    for name in ("measured_pose", "pose_stamp", "phi_hat"):
        builder.ExportInput(predictor.GetInputPort(name), name)
    if k:
        chain_part = builder.AddNamedSystem("phi_hat_parts", Demultiplexer([m, k]))
        builder.ConnectInput("phi_hat", chain_part.get_input_port())
        builder.Connect(chain_part.get_output_port(0), terms.GetInputPort("phi_hat"))
        zeros = builder.AddNamedSystem("offset_regression", ConstantVectorSource(np.zeros(k)))
        padded = builder.AddNamedSystem("regression_with_offset", Multiplexer([m, k]))
        builder.Connect(outputs["regression_term"], padded.get_input_port(0))
        builder.Connect(zeros.get_output_port(), padded.get_input_port(1))
        outputs["regression_term"] = padded.get_output_port()
    else:
        builder.ConnectInput("phi_hat", terms.GetInputPort("phi_hat"))
    parts = builder.AddNamedSystem("prediction_parts", Demultiplexer([POSE_SIZE, 1, m + k]))
    builder.Connect(predictor.get_output_port(), parts.get_input_port())
    builder.Connect(parts.get_output_port(0), terms.GetInputPort("measured_pose"))
    builder.Connect(parts.get_output_port(1), terms.GetInputPort("pose_fresh"))
    outputs["prediction_term"] = parts.get_output_port(2)
    outputs["predicted_pose"] = parts.get_output_port(0)
    outputs["pose_fresh"] = parts.get_output_port(1)
    return predictor
