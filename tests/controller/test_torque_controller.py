"""The torque controller (``drake_anc.controller.torque_controller``) against
its equations at fixed inputs (Drake style: build the system,
``CreateDefaultContext``, ``FixValue`` the inputs, check the outputs): the
kinematic loop (15), the torque (18) with the robust term (23) and the basis
(6), the estimates projected onto their sets, the damped inverse (E14), the
robust term's properties (24), the layout of its result."""

import numpy as np
import pytest

from drake_anc.controller.kinematic_loop import LOOP_SIGNALS, LoopLayout, z1_layout
from drake_anc.controller.rbf import RbfNetwork, network_from_config
from drake_anc.controller.torque_controller import (AdaptiveNeuralTorqueController, ControllerLayout, controller_terms,
                                                    robust_term)
from drake_anc.core.chain import ChainStructure, SerialChain
from drake_anc.core.quaternion import rotation_from_wxyz
from drake_anc.resolution import puma560
from drake_anc.scenario import NetworkConfig


def random_unit_quaternion(rng):
    q = rng.normal(size=4)
    return q / np.linalg.norm(q)


# ------------------------------------------------------------------ the torque controller

KP, KV = np.array([2.0, 3.0, 4.0]), np.array([5.0, 6.0, 7.0])


def make_controller(puma, network=None, **kwargs):
    args = dict(Kp=KP, Kv=KV, K1=np.arange(1.0, 7.0), robust_bound=20.0, robust_epsilon=0.5,
                parameter_box=(puma.lower, puma.upper), weight_set=(4.0, 10.0))
    args.update(kwargs)
    if network is None:
        network = network_from_config(NetworkConfig(num_nodes=5), 6)
    return AdaptiveNeuralTorqueController(puma.chain, network, **args)


def fix_inputs(system, context, theta, thd, p, q, phi_hat, pd, pd_dot, qd, wd, W=None):
    system.GetInputPort("joint_state").FixValue(context, np.concatenate([theta, thd]))
    system.GetInputPort("measured_pose").FixValue(context, np.concatenate([p, q]))
    system.GetInputPort("phi_hat").FixValue(context, phi_hat)
    system.GetInputPort("reference").FixValue(context, np.concatenate(
        [pd, pd_dot, [0.1, 0.2, 0.3], qd, wd, [0.4, 0.5, 0.6]]))
    if system.HasInputPort("W_hat"):
        system.GetInputPort("W_hat").FixValue(context, np.zeros(system.l * 6) if W is None else W.ravel())


@pytest.fixture
def loop_case(rng):
    return dict(theta=np.array([0.3, 0.9, -0.4, 0.8, 0.7, -0.2]), thd=rng.normal(size=6),
                p=np.array([0.1, -0.2, 0.3]), q=random_unit_quaternion(rng), phi_hat=np.array([0.3, 0.05, 0.2, 0.35]),
                pd=np.array([0.12, -0.18, 0.33]), pd_dot=np.array([0.01, -0.02, 0.03]), qd=random_unit_quaternion(rng),
                wd=np.array([0.2, -0.1, 0.3]))


def test_torque_controller_kinematic_loop_is_eq_15_with_the_estimated_jacobian(puma, loop_case):
    """Step 1 inside the torque controller, against the standard-DH oracle."""
    c = loop_case
    system = make_controller(puma)
    context = system.CreateDefaultContext()
    fix_inputs(system, context, **c)
    kin = puma560.dh_kinematics()
    e1 = system.GetOutputPort("e1").Eval(context)
    ep = c["pd"] - c["p"]  # E1
    np.testing.assert_allclose(e1[:3], ep, atol=1e-15)
    Rd, R = rotation_from_wxyz(c["qd"]), rotation_from_wxyz(c["q"])
    eq = system.GetOutputPort("eq").Eval(context)
    assert eq[0] >= 0
    np.testing.assert_allclose(rotation_from_wxyz(eq), Rd.T @ R, atol=1e-12)  # E9
    np.testing.assert_allclose(e1[3:], eq[1:], atol=1e-15)

    thd_d = system.GetOutputPort("thd_d").Eval(context)
    J_hat = kin.jacobian(c["theta"], c["phi_hat"])
    np.testing.assert_allclose(J_hat[:3] @ thd_d, c["pd_dot"] + KP * ep, atol=1e-12)
    np.testing.assert_allclose(Rd.T @ (J_hat[3:] @ thd_d), Rd.T @ c["wd"] - KV * eq[1:], atol=1e-12)
    np.testing.assert_allclose(system.GetOutputPort("e2").Eval(context), c["thd"] - thd_d, atol=1e-15)

    Z1 = system.GetOutputPort("Z1").Eval(context)
    q_in = c["q"] if c["q"] @ c["qd"] >= 0 else -c["q"]
    np.testing.assert_allclose(Z1, np.concatenate(
        [e1, c["thd"] - thd_d, c["pd"], c["pd_dot"], [0.1, 0.2, 0.3], q_in, c["wd"], [0.4, 0.5, 0.6]]), atol=1e-15)
    assert Z1.size == 31

    # Law (25)'s input: Y_J(theta, thd_d)^T Lambda^T e1 = -Y_p^T ep, and
    # Y_p phi = Jp(phi) v for any phi (Property 3).
    term = system.GetOutputPort("regression_term").Eval(context)
    Yp = kin.position_regressor(c["theta"], thd_d)
    np.testing.assert_allclose(term, -Yp.T @ ep, atol=1e-14)
    np.testing.assert_allclose(Yp @ c["phi_hat"], J_hat[:3] @ thd_d, atol=1e-12)
    Lam = np.block([[-np.eye(3), np.zeros((3, 3))], [np.zeros((3, 3)), Rd.T]])
    YJ = np.vstack([Yp, np.zeros((3, 4))])
    np.testing.assert_allclose(term, YJ.T @ Lam.T @ e1, atol=1e-14)
    # The composite term F^T (F phi_hat - p).
    F, p_known = kin.position_basis(c["theta"])
    np.testing.assert_allclose(system.GetOutputPort("prediction_term").Eval(context),
                               F.T @ (F @ c["phi_hat"] + p_known - c["p"]), atol=1e-14)
    cond = system.GetOutputPort("jacobian_condition").Eval(context)[0]
    np.testing.assert_allclose(cond, np.linalg.cond(Lam @ J_hat), rtol=1e-10)


def test_torque_is_eq_18_with_robust_term_23_and_basis_eq_6(puma, loop_case, rng):
    c = loop_case
    l = 5
    centers, widths, scale = rng.uniform(-1, 1, (l, 31)), rng.uniform(0.5, 2, l), rng.uniform(0.5, 2, 31)
    net = RbfNetwork(centers, widths, scale)
    system = make_controller(puma, network=net, weight_set=(4.0, 1e6))
    context = system.CreateDefaultContext()
    W = rng.normal(size=(l, 6))
    fix_inputs(system, context, W=W, **c)
    Z = system.GetOutputPort("Z1").Eval(context)
    S_expected = np.exp(-np.sum((Z / scale - centers) ** 2, axis=1) / widths ** 2)  # eq. (6)
    S = system.GetOutputPort("S").Eval(context)
    np.testing.assert_allclose(S, S_expected, rtol=1e-12)
    e2 = system.GetOutputPort("e2").Eval(context)
    gamma1 = 20.0 * np.tanh(2 * 0.2785 * 20.0 * e2 / 0.5)
    K1 = np.arange(1.0, 7.0)
    np.testing.assert_allclose(system.GetOutputPort("tau").Eval(context), W.T @ S - K1 * e2 - gamma1, atol=1e-12)
    np.testing.assert_allclose(system.GetOutputPort("network_torque").Eval(context), W.T @ S, atol=1e-13)
    x, pose = np.concatenate([c["theta"], c["thd"]]), np.concatenate([c["p"], c["q"]])
    reference = system.GetInputPort("reference").Eval(context)
    terms = system.GetOutputPort("terms").Eval(context)
    np.testing.assert_array_equal(terms, system.compute(x, pose, reference, c["phi_hat"], W))
    # The kernel on the block's named constants (the block passes plain tuples of their fields).
    np.testing.assert_array_equal(terms, controller_terms(x, pose, reference, c["phi_hat"], W.ravel(), 0.5, np.zeros(0),
                                                          *system.terms.kernel_constants))


def test_controller_uses_the_estimates_projected_onto_their_sets(puma, loop_case, rng):
    """(27), (28): a state an integration step put past its set is used
    projected: phi_hat clipped to the box, W_hat scaled onto Lw <= Wm."""
    c = loop_case
    system = make_controller(puma, weight_set=(4.0, 10.0))
    context = system.CreateDefaultContext()
    W = rng.normal(size=(5, 6))
    W *= np.sqrt(1.5 * 10.0 * 4.0 / np.sum(W * W))  # Lw = 1.5 Wm
    outside = c["phi_hat"] + np.array([0.0, -0.2, 0.0, 0.3])  # a3 below 0, d4 above 0.5
    fix_inputs(system, context, W=W, **{**c, "phi_hat": outside})
    projected = make_controller(puma, weight_set=(4.0, 10.0))
    pc = projected.CreateDefaultContext()
    fix_inputs(projected, pc, W=W / np.sqrt(1.5), **{**c, "phi_hat": np.clip(outside, puma.lower, puma.upper)})
    np.testing.assert_allclose(system.GetOutputPort("tau").Eval(context), projected.GetOutputPort("tau").Eval(pc),
                               atol=1e-12)
    np.testing.assert_allclose(system.GetOutputPort("thd_d").Eval(context),
                               projected.GetOutputPort("thd_d").Eval(pc), atol=1e-12)


def test_network_off_is_w_hat_zero(puma, loop_case):
    c = loop_case
    system = make_controller(puma, weight_set=None)
    assert not system.HasInputPort("W_hat")
    context = system.CreateDefaultContext()
    fix_inputs(system, context, **c)
    np.testing.assert_array_equal(system.GetOutputPort("network_torque").Eval(context), 0.0)


def test_eq_9_as_printed_flips_the_error(puma):
    system = make_controller(puma, position_error="p_minus_pd")
    context = system.CreateDefaultContext()
    p, pd = np.array([0.1, -0.2, 0.3]), np.array([0.12, -0.18, 0.33])
    fix_inputs(system, context, np.full(6, 0.7), np.zeros(6), p, np.array([1.0, 0, 0, 0]), puma560.PHI, pd,
               np.zeros(3), np.array([1.0, 0, 0, 0]), np.zeros(3))
    np.testing.assert_allclose(system.GetOutputPort("e1").Eval(context)[:3], p - pd)


def test_singular_estimated_jacobian_is_damped(puma):
    """E14: phi_hat = 0 (inside the paper's bounds) makes J_hat singular; the
    loop must still return a finite, bounded command and report the condition."""
    system = make_controller(puma, max_condition_number=100.0)
    context = system.CreateDefaultContext()
    fix_inputs(system, context, np.full(6, 0.7), np.zeros(6), np.array([0.1, 0.1, 0.1]), np.array([1.0, 0, 0, 0]),
               np.zeros(4), np.array([0.2, 0.1, 0.1]), np.zeros(3), np.array([1.0, 0, 0, 0]), np.zeros(3))
    assert system.GetOutputPort("jacobian_condition").Eval(context)[0] > 1e12
    thd_d = system.GetOutputPort("thd_d").Eval(context)
    assert np.all(np.isfinite(thd_d))
    # |ep| = 0.1 m, Kp <= 4: the damped command stays of the order of the
    # undamped command far from the singularity (~2.5 rad/s here), not 1/sigma_min.
    assert np.linalg.norm(thd_d) < 10.0


def test_damped_inverse_is_continuous_and_off_below_the_limit(puma):
    """Shrinking phi_hat towards 0 raises cond(Lambda J_hat) through the limit:
    below it thd_d solves (15) exactly, across it thd_d does not jump."""
    limit = 50.0
    system = make_controller(puma, max_condition_number=limit)
    L = system.layout
    theta = np.array([0.3, 0.9, -0.4, 0.8, 0.7, -0.2])
    x = np.concatenate([theta, np.zeros(6)])
    p, q = np.array([0.1, -0.2, 0.3]), np.array([1.0, 0, 0, 0])
    pd, pd_dot, z = np.array([0.12, -0.18, 0.33]), np.array([0.01, -0.02, 0.03]), np.zeros(3)
    reference = np.concatenate([pd, pd_dot, z, q, z, z])

    def out(alpha):
        return system.compute(x, np.concatenate([p, q]), reference, alpha * puma560.PHI)

    def cond(alpha):
        return out(alpha)[L["jacobian_condition"]][0]

    lo, hi = 1e-3, 1.0
    assert cond(lo) > limit > cond(hi)
    for _ in range(60):  # bisect for the alpha where cond crosses the limit
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if cond(mid) > limit else (lo, mid)
    a_star = hi
    inside = out(a_star * 1.01)[L["thd_d"]]
    J = puma560.dh_kinematics().jacobian(theta, a_star * 1.01 * puma560.PHI)
    np.testing.assert_allclose(J[:3] @ inside, pd_dot + KP * (pd - p), atol=1e-10)
    assert cond(a_star * 0.99) > limit  # damped there
    for d in (1e-4, 1e-6):
        jump = np.linalg.norm(out(a_star * (1 + d))[L["thd_d"]] - out(a_star * (1 - d))[L["thd_d"]])
        assert jump < 100 * d * np.linalg.norm(inside), (d, jump)


def test_the_torque_controller_refuses_an_arm_with_fewer_than_six_joints(puma):
    s = puma.chain.structure
    five = ChainStructure(s.base_position, s.base_rotation, s.fixed_rotations[:5], s.axes[:5], s.tool_rotation)
    chain = SerialChain(five, np.zeros(18), [3])
    with pytest.raises(ValueError, match="6-D"):
        AdaptiveNeuralTorqueController(chain, network_from_config(NetworkConfig(num_nodes=3), 5), Kp=KP, Kv=KV,
                                       K1=np.ones(5), robust_bound=1.0, robust_epsilon=1.0,
                                       parameter_box=(np.zeros(1), np.ones(1)))


# ------------------------------------------------------------------ the robust term

def test_robust_term_properties_24():
    """(24a) e2^T gamma1 >= 0 and (24b) dM1 |e2| - e2 gamma1 <= eps1 per
    joint; the constant k_u = 0.2785 is what makes (24b) hold: 0.27 fails it."""
    e = np.linspace(-2, 2, 20001)
    g = robust_term(e, 20.0, 0.5)
    assert np.all(e * g >= 0)
    # |x| - x tanh(x / a) <= ku a with x = dM1 e, a = eps1 / (2 ku): eps1 / 2 per joint.
    gap = 20.0 * np.abs(e) - e * g
    assert np.max(gap) <= 0.5 / 2.0 + 1e-12
    assert np.max(gap) > 0.5 / 2.0 * 0.99  # and the bound is tight
    x = np.linspace(0, 5, 50001)
    assert np.max(x - x * np.tanh(x)) <= 0.2785 + 1e-12  # the lemma behind ku
    assert np.max(x - x * np.tanh(x)) > 0.27


# ------------------------------------------------------------------ the layout of its result

def test_layouts_are_the_named_signals_back_to_back():
    """The offsets the kernels compute (``loop_offsets``, ``controller_offsets``)
    tile the result in the documented order and sizes, and ``Z1`` is eq. (20)."""
    for n, m, l in ((6, 4, 64), (7, 5, 3)):
        layout = ControllerLayout(n, m, l)
        sizes = layout.sizes()
        assert tuple(sizes)[:len(LOOP_SIGNALS)] == LOOP_SIGNALS
        assert sizes == {"e1": 6, "eq": 4, "thd_d": n, "e2": n, "Z1": 25 + n, "jacobian_condition": 1,
                         "regression_term": m, "prediction_term": m, "S": l, "tau": n, "network_torque": n,
                         "feedback_gain": n}
        stops = [s.stop for s in layout.slices.values()]
        assert [s.start for s in layout.slices.values()] == [0] + stops[:-1] and layout.size == stops[-1]
        assert LoopLayout(n, m).size == layout["S"].start
        assert [name for name, _ in z1_layout(n)] == ["e1", "e2", "pd", "pd_dot", "pd_ddot", "q", "wd", "wd_dot"]
        assert sum(size for _, size in z1_layout(n)) == sizes["Z1"]
