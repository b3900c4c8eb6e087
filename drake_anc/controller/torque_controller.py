"""The torque controller: backstepping steps 1 and 2, eqs. (15), (6), (18), (21), (23).

One of the four controller blocks.  Per evaluation it makes one compiled call,
:func:`controller_terms`: the kinematic loop (15) (``kinematic_loop``), the RBF
basis ``S(Z1)`` (6) (``rbf``) and the torque (18); the two adaptation blocks
read what they integrate from its outputs (``regression_term`` and
``prediction_term`` for law (25), ``S`` and ``e2`` for law (26)).
"""

from __future__ import annotations

from typing import NamedTuple, Optional

import numpy as np
from pydrake.systems.framework import BasicVector, Diagram, DiagramBuilder, LeafSystem
from pydrake.systems.primitives import Demultiplexer

from ..core.chain import ChainConstants
from ..core.jit import jit
from ..resolution.sampling import KU
from ..core.layout import POSE_SIZE, REFERENCE_SIZE
from .estimator import clip_to_box
from .kinematic_loop import LoopGains, LoopLayout, kinematic_loop, loop_offsets, z1_size
from .pose_prediction import SensorModel, add_pose_side
from .rbf import RbfConstants, rbf_basis
from .weight_adaptation import onto_ball

@jit
def robust_term(e2, bound, epsilon):
    """Eq. (23): ``gamma1 = dM1 tanh(2 ku dM1 e2 / eps1)`` per joint (``dM1``
    one number or one per joint)."""
    return bound * np.tanh(2.0 * KU * bound * e2 / epsilon)


@jit
def adaptive_torque(S, W, e2, K1, bound, epsilon):
    """Eq. (18) with (21), (23): ``W^T S - K1 e2 - gamma1`` (``W`` is l x n)."""
    return S @ W - K1 * e2 - robust_term(e2, bound, epsilon)


class TorqueGains(NamedTuple):
    """The constants of step 2 (18), (23) and of the sets (27), (28), as
    :func:`controller_terms` reads them."""

    lower: np.ndarray  #: (m,) lower corner of the box of ``phi_hat`` (27)
    upper: np.ndarray  #: (m,) upper corner
    weight_gain: float  #: ``Gamma_w`` (``Lw = |W|^2 / weight_gain``)
    weight_bound: float  #: ``Wm`` of (28)
    K1: np.ndarray  #: (n,) the feedback gain of (18)
    robust_bound: np.ndarray  #: (n,) ``dM1`` of (23)


@jit
def controller_offsets(n, m, l):
    """Where ``S`` (l), ``tau`` (n), ``network_torque`` (n) and
    ``feedback_gain`` (n) start in :func:`controller_terms`' result, after
    the kinematic loop's signals (:func:`~.kinematic_loop.loop_offsets`), then its size."""
    S = loop_offsets(n, m)[-1]
    tau = S + l
    network = tau + n
    feedback = network + n
    return S, tau, network, feedback, feedback + n


@jit
def controller_terms(x, pose, reference, phi_state, W_state, epsilon, stiffness, kinematics, loop_gains, network,
                     gains):
    """Everything the block outputs, in one vector (:class:`ControllerLayout`).

    Args:
        x, pose, reference: as :func:`~.kinematic_loop.kinematic_loop`.
        phi_state: the estimator's state (clipped here to the box, 27).
        W_state: the weight state, row-major l x n (scaled here onto
            ``Lw <= Wm``, 28).
        epsilon: ``eps1`` of (23) (an argument of its own: the fixed-rate
            controller holds it as a discrete state).
        stiffness: ``[K1_eff - K1 (n x n row-major); rho]`` of the
            fixed-rate controller's stiffness cap
            (``slope_schedule.capped_stiffness``, a discrete state), or
            empty: ``K1`` as it is.  The feedback gain (law 26's step's
            normalisation) is then ``rho K1 + d gamma1/d e2 (0)``.
        kinematics: the chain's :class:`~drake_anc.core.chain.ChainConstants`.
        loop_gains: the :class:`~.kinematic_loop.LoopGains` of step 1.
        network: the :class:`~.rbf.RbfConstants` of ``S`` (6).
        gains: the :class:`TorqueGains`.

        The last four may be plain tuples of the same fields (as
        :func:`~.kinematic_loop.kinematic_loop`'s), which is what the block passes.

    Returns:
        The kinematic loop's signals at ``phi_hat = clip(phi_state)`` (27),
        then ``S(Z1)`` (6), ``tau = W_hat^T S - K1 e2 - gamma1`` (18), (23)
        with ``W_hat`` the state scaled onto ``Lw <= Wm`` (28), ``W_hat^T S``
        and the feedback gain ``K1 + d gamma1/d e2 (0)`` per joint (for the
        fixed-rate weight step).
    """
    kinematics, network, g = ChainConstants(*kinematics), RbfConstants(*network), TorqueGains(*gains)
    n = kinematics.axes.shape[0]
    l = network.centers.shape[0]
    phi_hat = clip_to_box(phi_state, g.lower, g.upper)
    loop = kinematic_loop(x, pose, phi_hat, reference, kinematics, loop_gains)
    _, _, _, e2_at, z1_at, z1_end, _, _, _ = loop_offsets(n, phi_hat.size)
    e2 = loop[e2_at:z1_at]
    S = rbf_basis(loop[z1_at:z1_end], network.inv_scale, network.centers, network.centers_sq, network.inv_width_sq)
    W = onto_ball(W_state, g.weight_gain, g.weight_bound)[0].reshape(l, n)
    torque = S @ W
    S_at, tau_at, network_at, feedback_at, size = controller_offsets(n, phi_hat.size, l)
    out = np.empty(size)
    out[:S_at] = loop
    out[S_at:tau_at] = S
    out[tau_at:network_at] = torque - g.K1 * e2 - robust_term(e2, g.robust_bound, epsilon)
    out[network_at:feedback_at] = torque
    out[feedback_at:] = g.K1 + 2.0 * KU * g.robust_bound * g.robust_bound / epsilon
    if stiffness.size:  # K1_eff = K1 + dK: tau -= dK e2; the step normalised to rho K1
        dK = stiffness[:n * n].reshape(n, n)
        out[tau_at:network_at] -= dK @ e2
        out[feedback_at:] -= (1.0 - stiffness[n * n]) * g.K1
    return out


class ControllerLayout(LoopLayout):
    """``LoopLayout`` plus ``S`` (l), ``tau`` (n), ``network_torque`` (n),
    ``feedback_gain`` (n) (:func:`controller_offsets`).

    Args:
        n: the number of joints.
        m: the number of uncertain parameters.
        l: the number of RBF nodes.
    """

    def __init__(self, n, m, l):
        super().__init__(n, m)
        offsets = controller_offsets(self.n, self.m, int(l))
        for name, start, stop in zip(("S", "tau", "network_torque", "feedback_gain"), offsets, offsets[1:]):
            self.slices[name] = slice(start, stop)
        self.size = int(offsets[-1])


class TorqueControllerTerms(LeafSystem):
    """The torque controller's computation: every signal of ``layout`` from
    one compiled call (:func:`controller_terms`) per evaluation.  Use it
    through :class:`AdaptiveNeuralTorqueController`, which names the parts.

    .. pydrake_system::

        name: TorqueControllerTerms
        input_ports:
        - joint_state
        - measured_pose
        - reference
        - phi_hat
        - W_hat (absent with the network off)
        output_ports:
        - terms

    Args:
        kinematics: the controller's model of the arm, a
            :class:`~drake_anc.core.chain.SerialChain` (structure and known
            translations; the uncertain ones come in as ``phi_hat``).
        network: the :class:`~drake_anc.controller.rbf.RbfNetwork` (``25 + n`` inputs).
        Kp, Kv: the gains of (15), one for all axes or three each.
        K1: the feedback gain of (18), one for all joints or n.
        robust_bound, robust_epsilon: ``dM1`` (one or n) and ``eps1`` of (23).
        parameter_box: ``(lower, upper)`` of ``phi_hat`` (27).
        weight_set: ``(gain, Wm)`` of (28), or None with the network off (``W_hat = 0``).
        max_condition_number: above it ``(Lambda J_hat)^+`` is damped (E14).
        position_error: ``"pd_minus_p"`` (E1) or ``"p_minus_pd"`` (eq. 9 as printed).
        quaternion_input: ``"measured"`` or ``"desired"`` q in ``Z1`` (E13).
        null_space_gain, joint_center, joint_half_range: the secondary
            objective of a redundant arm (``kinematic_loop.secondary_objective_rate``).
        slope_schedule: the fixed-rate controller's sampling rule held along
            the run (``sampled.ScheduledRobustSlope``), or None: ``eps1``
            becomes a discrete state, refreshed from ``M(theta)`` every
            ``refresh_every`` samples by the block's own update, after the
            sample's torque (off its critical path).
    """

    def __init__(self, kinematics, network, *, Kp, Kv, K1, robust_bound, robust_epsilon, parameter_box,
                 weight_set=None, max_condition_number=1e3, position_error="pd_minus_p",
                 quaternion_input="measured", null_space_gain=0.0, joint_center=None, joint_half_range=None,
                 slope_schedule=None):
        super().__init__()
        n, m, l = kinematics.n, kinematics.num_parameters, network.num_nodes
        if n < 6:
            raise ValueError(f"the task is 6-D (position and orientation): an arm of {n} joints cannot track it")
        if network.input_size != z1_size(n):
            raise ValueError(f"the network takes {network.input_size} inputs; Z1 has {z1_size(n)} for {n} joints")
        self.n, self.m, self.l = n, m, l
        self.layout = ControllerLayout(n, m, l)
        self.network_on = weight_set is not None
        gain, Wm = weight_set if weight_set is not None else (1.0, np.inf)
        half = per_entry(1.0 if joint_half_range is None else joint_half_range, n)
        #: The named constants of :func:`controller_terms`, after ``epsilon``.
        self.kernel_constants = (
            kinematics.kernel_constants(),
            LoopGains(per_entry(Kp, 3), per_entry(Kv, 3), float(null_space_gain),
                      per_entry(0.0 if joint_center is None else joint_center, n), 1.0 / half ** 2,
                      float(max_condition_number), {"pd_minus_p": 1.0, "p_minus_pd": -1.0}[position_error],
                      {"measured": True, "desired": False}[quaternion_input]),
            network.kernel_constants,
            TorqueGains(per_entry(parameter_box[0], m), per_entry(parameter_box[1], m), float(gain), float(Wm),
                        per_entry(K1, n), per_entry(robust_bound, n)))
        self._kernel_arguments = tuple(tuple(group) for group in self.kernel_constants)  # plain: typed in C
        #: ``eps1`` of (23) (without a slope schedule; with one, the discrete state holds it).
        self.robust_epsilon = float(robust_epsilon)
        #: The sampling rule held along the run, or None.
        self.slope_schedule = slope_schedule
        self._zero_weights = np.zeros(l * n)
        self._no_stiffness = np.zeros(0)
        capped = slope_schedule is not None and slope_schedule.stiffness_target is not None
        self._state = self.DeclareVectorInputPort("joint_state", 2 * n)
        self._pose = self.DeclareVectorInputPort("measured_pose", POSE_SIZE)
        self._reference = self.DeclareVectorInputPort("reference", REFERENCE_SIZE)
        self._phi_hat = self.DeclareVectorInputPort("phi_hat", m)
        self._W = self.DeclareVectorInputPort("W_hat", l * n) if self.network_on else None
        tickets = {self.all_input_ports_ticket()}
        self._stiffness = None
        if slope_schedule is not None:
            self._epsilon = self.DeclareDiscreteState(BasicVector([slope_schedule.initial_epsilon()]))
            if capped:  # [K1_eff - K1; rho], refreshed with eps1 (zeros and 1 where no mode is above the cap)
                self._stiffness = self.DeclareDiscreteState(BasicVector(slope_schedule.initial_stiffness()))
            self.DeclarePeriodicDiscreteUpdateEvent(slope_schedule.period, 0.0, self._refresh_epsilon)
            tickets.add(self.xd_ticket())
        self.DeclareVectorOutputPort("terms", self.layout.size, self._calc_terms, prerequisites_of_calc=tickets)

    def compute(self, x, pose, reference, phi_hat, W_hat=None):
        """The output vector as a plain function.

        Args:
            x, pose, reference, phi_hat, W_hat: the inputs' values (``W_hat``
                None: zero weights).

        Returns:
            The ``terms`` vector (sliced by ``layout``); with a slope
            schedule, at its cap at ``x`` (what the state holds after a refresh there).
        """
        W = self._zero_weights if W_hat is None else np.ascontiguousarray(W_hat, dtype=float).ravel()
        x = np.ascontiguousarray(x, dtype=float)
        epsilon, stiffness = self.robust_epsilon, self._no_stiffness
        if self.slope_schedule is not None:
            epsilon, stiffness = self.slope_schedule.caps(x[:self.n])
        return controller_terms(x, *(np.ascontiguousarray(a, dtype=float) for a in (pose, reference, phi_hat)),
                                W, epsilon, stiffness, *self._kernel_arguments)

    def _calc_terms(self, context, output):
        W = self._W.Eval(context) if self.network_on else self._zero_weights
        epsilon = (self.robust_epsilon if self.slope_schedule is None
                   else context.get_discrete_state(self._epsilon).GetAtIndex(0))
        stiffness = (self._no_stiffness if self._stiffness is None
                     else context.get_discrete_state(self._stiffness).get_value())
        output.SetFromVector(controller_terms(self._state.Eval(context), self._pose.Eval(context),
                                              self._reference.Eval(context), self._phi_hat.Eval(context), W,
                                              epsilon, stiffness, *self._kernel_arguments))

    def _refresh_epsilon(self, context, discrete_state):
        schedule = self.slope_schedule
        k = int(round(context.get_time() / schedule.period))
        if k % schedule.refresh_every == 0:  # otherwise the state keeps its value
            theta = self._state.Eval(context)[:self.n]
            epsilon, stiffness = schedule.caps(theta)
            discrete_state.get_mutable_vector(self._epsilon).SetAtIndex(0, epsilon)
            if self._stiffness is not None:
                discrete_state.get_mutable_vector(self._stiffness).SetFromVector(stiffness)


def per_entry(value, size) -> np.ndarray:
    """``value`` (one number or ``size``) as a contiguous float array of ``size`` entries."""
    return np.ascontiguousarray(np.broadcast_to(np.asarray(value, dtype=float), (size,)))


class PoseGatedTerms(TorqueControllerTerms):
    """:class:`TorqueControllerTerms` on a bench sensor: input ``pose_fresh``
    (1, the pose predictor's flag); while it is 0 (a dropout) the regression
    term of law (25) is 0, which holds the kinematic law (docs/blocks.md).

    .. pydrake_system::

        name: PoseGatedTerms
        input_ports:
        - joint_state
        - measured_pose
        - reference
        - phi_hat
        - W_hat (absent with the network off)
        - pose_fresh
        output_ports:
        - terms
    """

    def __init__(self, kinematics, network, **kwargs):
        super().__init__(kinematics, network, **kwargs)
        self._fresh = self.DeclareVectorInputPort("pose_fresh", 1)
        self._regression = self.layout["regression_term"]

    def _calc_terms(self, context, output):
        super()._calc_terms(context, output)
        if self._fresh.Eval(context)[0] < 0.5:
            output.get_mutable_value()[self._regression] = 0.0


#: The named outputs of the torque controller, in the order of ``ControllerLayout``.
OUTPUTS = ("e1", "eq", "thd_d", "e2", "Z1", "jacobian_condition", "regression_term", "prediction_term", "S",
           "tau", "network_torque", "feedback_gain")


class AdaptiveNeuralTorqueController(Diagram):
    """``tau = W_hat^T S(Z1) - K1 e2 - gamma1`` (18), (23) with ``e2 = thd -
    thd_d`` and ``thd_d`` of (15), from measurements and the *estimated*
    kinematics.

    .. pydrake_system::

        name: AdaptiveNeuralTorqueController
        input_ports:
        - joint_state
        - measured_pose
        - reference
        - phi_hat
        - W_hat (absent with the network off)
        - pose_stamp (with a sensor only)
        output_ports:
        - e1
        - eq
        - thd_d
        - e2
        - Z1
        - jacobian_condition
        - regression_term
        - prediction_term
        - S
        - tau
        - network_torque
        - feedback_gain
        - terms
        - predicted_pose (with a sensor only)
        - pose_fresh (with a sensor only)
        - tau_law (with a command limiter)
        - xi (with a command limiter)
        - saturated (with a command limiter)
        - adaptation_error (with a command limiter)

    Inputs: ``joint_state`` ``[theta; thd]`` (2n, the encoders),
    ``measured_pose`` ``[p_WE; q_WE]`` (7, the end-effector sensor),
    ``reference`` (19, the trajectory, ``core.layout.REFERENCE_LAYOUT``),
    ``phi_hat`` (m, the estimator's state) and ``W_hat`` (l n, the weight
    state, row-major; absent when the network is off, the ablation ``W_hat = 0``).

    Outputs: ``tau``; for the laws ``regression_term`` (``Y_J^T Lambda^T
    e1``, law 25), ``prediction_term`` (``F^T (F phi_hat - p)``), ``S`` and
    ``e2`` (law 26) and ``feedback_gain`` (``K1 + d gamma1/d e2 (0)``, the
    fixed-rate weight step); for the logs ``e1``, ``eq``, ``thd_d``, ``Z1``,
    ``jacobian_condition`` (of ``Lambda J_hat``; above
    ``max_condition_number`` the inverse is damped, E14) and
    ``network_torque`` (``W_hat^T S``); and ``terms``, all of them stacked
    (``layout``).

    Inside, one LeafSystem (:class:`TorqueControllerTerms`) computes
    everything in one Python callback per evaluation and Drake's
    ``Demultiplexer`` names the parts in C++ (docs/blocks.md).

    With a bench sensor (``pose_sensor``), a
    :class:`~drake_anc.controller.pose_prediction.PosePredictor` comes before
    the computation: ``measured_pose`` is then the sensor's latest sample and
    ``pose_stamp`` its capture time, the loop runs on ``predicted_pose``;
    ``pose_fresh`` is 0 in a dropout, when ``regression_term`` and
    ``prediction_term`` are 0; ``prediction_term`` is the predictor's, at
    the sample's time (``terms`` keeps the kernel's own, at ``predicted_pose``);
    with ``d_hat`` estimated ``phi_hat`` has 3 more entries and both terms 3
    more rows (``regression_term``'s zero).

    With a ``command_limiter`` (:class:`~.command_limits.CommandLimiter`),
    the torque of (18) leaves as ``tau_law`` and ``tau`` is the limited
    command; ``xi`` and ``saturated`` are the limiter's, and
    ``adaptation_error`` (``e2 - xi``) is what law (26) reads
    (``weight_error`` names the port the weight adaptation reads either way).

    Args:
        kinematics: the controller's model of the arm, a
            :class:`~drake_anc.core.chain.SerialChain`.
        network: the :class:`~drake_anc.controller.rbf.RbfNetwork`.
        pose_sensor: a :class:`~drake_anc.controller.pose_prediction.SensorModel`,
            or None (the ideal sensor: nothing of the above is declared).
        command_limiter: a :class:`~.command_limits.CommandLimiter`, or None.
        **kwargs: the keyword arguments of :class:`TorqueControllerTerms`
            (gains, ``parameter_box``, ``weight_set``, options).
    """

    def __init__(self, kinematics, network, pose_sensor: Optional[SensorModel] = None, command_limiter=None,
                 **kwargs):
        super().__init__()
        builder = DiagramBuilder()
        terms = builder.AddNamedSystem("terms", (TorqueControllerTerms if pose_sensor is None else PoseGatedTerms)(
            kinematics, network, **kwargs))
        layout = terms.layout
        split = builder.AddNamedSystem("outputs", Demultiplexer(
            [layout[name].stop - layout[name].start for name in OUTPUTS]))
        builder.Connect(terms.get_output_port(), split.get_input_port())
        outputs = {name: split.get_output_port(i) for i, name in enumerate(OUTPUTS)}
        outputs["terms"] = terms.get_output_port()
        #: The pose predictor (with a bench sensor), or None.
        self.predictor = None if pose_sensor is None else add_pose_side(
            builder, terms, kinematics, pose_sensor, kwargs["parameter_box"], outputs)
        for i in range(terms.num_input_ports()):
            port = terms.get_input_port(i)
            if not builder.IsConnectedOrExported(port):
                builder.ExportInput(port, port.get_name())
        #: The output port law (26) reads: ``e2``, or ``e2 - xi`` with a command limiter.
        self.weight_error = "e2"
        if command_limiter is not None:
            limiter = builder.AddNamedSystem("command_limiter", command_limiter)
            builder.Connect(outputs["tau"], limiter.GetInputPort("tau_law"))
            builder.Connect(outputs["e2"], limiter.GetInputPort("e2"))
            outputs["tau_law"] = outputs["tau"]
            for name in ("tau", "xi", "saturated", "adaptation_error"):
                outputs[name] = limiter.GetOutputPort(name)
            self.weight_error = "adaptation_error"
        for name, port in outputs.items():
            builder.ExportOutput(port, name)
        builder.BuildInto(self)
        self.terms = terms
        self.layout = layout
        self.n, self.m, self.l = terms.n, terms.m, terms.l

    def compute(self, x, pose, reference, phi_hat, W_hat=None):
        """The stacked outputs as a plain function (:meth:`TorqueControllerTerms.compute`)."""
        return self.terms.compute(x, pose, reference, phi_hat, W_hat)
