"""The compiled kernels against their readable counterparts and Drake."""

import numpy as np
import pytest
from pydrake.common.eigen_geometry import AngleAxis, Quaternion
from pydrake.math import RotationMatrix

from drake_anc import kernels, puma560
from drake_anc.kinematic_loop import _COND, _E1, _E2, _EQ, _THD_D, _Z1, KinematicLoop
from drake_anc.quaternion import orientation_error, rotation_from_wxyz

RNG = np.random.default_rng(7)


def random_quaternion(rng):
    q = rng.normal(size=4)
    return q / np.linalg.norm(q)


def half_turns():
    """Rotations by pi (w = 0, where the quaternion's sign is delicate, E9),
    about the axes and random directions."""
    axes = [np.eye(3)[i] for i in range(3)] + [a / np.linalg.norm(a) for a in RNG.normal(size=(5, 3))]
    return [RotationMatrix(AngleAxis(np.pi, a)).matrix() for a in axes]


def test_rotation_conversions_match_drake():
    for _ in range(300):
        q = random_quaternion(RNG)
        np.testing.assert_allclose(kernels.rotation_from_wxyz(q), RotationMatrix(Quaternion(q)).matrix(),
                                   atol=1e-15)
        # The kernel applies eq. (2) to q / |q| (pydrake refuses a non-unit one).
        np.testing.assert_allclose(kernels.rotation_from_wxyz(2.5 * q), RotationMatrix(Quaternion(q)).matrix(),
                                   atol=1e-15)
    for R in [rotation_from_wxyz(random_quaternion(RNG)) for _ in range(300)] + half_turns():
        expected = RotationMatrix(R).ToQuaternion().wxyz()
        expected = -expected if expected[0] < 0 else expected
        got = kernels.quaternion_from_rotation(R)
        assert got[0] >= 0
        np.testing.assert_allclose(got, expected, atol=1e-15)


def test_dh_frames_and_jacobian_match_the_readable_model():
    kin = puma560.kinematics()
    ca, sa, nominal, index, _ = kin.kernel_constants()
    for _ in range(100):
        theta = RNG.uniform(-np.pi, np.pi, 6)
        phi = RNG.uniform(0.0, 0.5, 4)
        frames = kin.frames(theta)
        x, z, R = kernels.dh_frames(theta, ca, sa)
        np.testing.assert_allclose(x, frames.x, atol=1e-15)
        np.testing.assert_allclose(z, frames.z, atol=1e-15)
        np.testing.assert_allclose(R, frames.R, atol=1e-15)
        lengths = nominal.copy()
        lengths[index] = phi
        np.testing.assert_allclose(kernels.jacobian(x, z, lengths), kin.jacobian(theta, phi), atol=1e-15)


def numpy_loop(self, x, p, q, phi_hat, pd, pd_dot, pd_ddot, qd, wd, wd_dot):
    """``KinematicLoop.compute`` in readable numpy on ``DhKinematics`` and
    Drake's rotations (``self`` is the loop, for its gains and model)."""
    n = self._kin.n
    theta, thd = x[:n], x[n:]
    ep = self._sign * (pd - p)
    Rd = rotation_from_wxyz(qd)
    eq = orientation_error(Rd, rotation_from_wxyz(q))
    ev = eq[1:]
    frames = self._kin.frames(theta)
    J = self._kin.jacobian(theta, phi_hat, frames)
    # Lambda J_hat with Lambda = [[-I, 0], [0, Rd^T]].
    LJ = np.vstack([-J[:3], Rd.T @ J[3:]])
    rhs = np.concatenate([pd_dot + self._Kp * ep, -Rd.T @ wd + self._Kv * ev])
    s = np.linalg.svd(LJ, compute_uv=False)
    cond = s[0] / s[-1] if s[-1] > 0 else np.inf
    # E14: below sigma_thr = sigma_max / max_condition_number the inverse is
    # damped, mu^2 = (1 - (sigma_min / sigma_thr)^2) sigma_thr^2, which is
    # zero at the threshold, so the command is continuous in phi_hat.
    s_thr = s[0] / self._max_cond
    if s[-1] >= s_thr and not self._use_null_space:
        thd_d = -np.linalg.solve(LJ, rhs)  # well conditioned and square: A^+ = A^-1
    else:
        U, s, Vt = np.linalg.svd(LJ)
        if s[-1] >= s_thr:
            s_inv = 1.0 / s
        else:
            mu2 = (1.0 - (s[-1] / s_thr) ** 2) * s_thr * s_thr
            s_inv = s / (s * s + mu2)
        thd_d = -(Vt.T * s_inv) @ (U.T @ rhs)
        if self._use_null_space:  # (I - A^+ A) lam from the SVD: the directions A does not see
            thd_d += self._lam - Vt.T @ ((s * s_inv) * (Vt @ self._lam))
    e2 = thd - thd_d
    q_in = (q if q @ qd >= 0 else -q) if self._measured_q else qd
    out = np.empty(self._size)
    out[_E1] = np.concatenate([ep, ev])
    out[_EQ] = eq
    out[_THD_D] = thd_d
    out[_E2] = e2
    out[_Z1] = np.concatenate([ep, ev, e2, pd, pd_dot, pd_ddot, q_in, wd, wd_dot])
    out[_COND] = cond
    out[self.regression_slice] = -(self._kin.position_regressor(theta, thd_d, frames).T @ ep)
    F, p_known = self._kin.position_basis(frames=frames)
    out[self.prediction_slice] = F.T @ (F @ phi_hat + p_known - p)
    return out


def random_inputs(rng, singular=False):
    x = np.concatenate([rng.uniform(-np.pi, np.pi, 6), rng.normal(size=6)])
    phi = np.zeros(4) if singular else rng.uniform(0.02, 0.5, 4)
    return (x, rng.normal(scale=0.3, size=3), random_quaternion(rng), phi, rng.normal(scale=0.3, size=3),
            rng.normal(size=3), rng.normal(size=3), random_quaternion(rng), rng.normal(size=3),
            rng.normal(size=3))


@pytest.mark.parametrize("options", [
    {},
    {"null_space": [0.3, -0.2, 0.1, 0.5, -0.4, 0.2]},
    {"position_error": "p_minus_pd", "quaternion_input": "desired"},
    {"max_condition_number": 30.0},
])
def test_kinematic_loop_kernel_matches_the_readable_loop(options):
    """Every entry of the loop's vector (errors, eq. 15 with the E14 damping
    and the null-space term, Z1, the regression and prediction terms) at
    random states, including the singular phi_hat = 0, through both of the
    kernel's paths (Gram matrix + LU well inside the limit, SVD elsewhere)."""
    args = dict(Kp=[2, 3, 4], Kv=[5, 6, 7], null_space=np.zeros(6))
    args.update(options)
    loop = KinematicLoop(puma560.kinematics(), **args)
    damped = fast = 0
    for i in range(200):
        inputs = random_inputs(RNG, singular=(i % 40 == 0))
        got, expected = loop.compute(*inputs), numpy_loop(loop, *inputs)
        cond = expected[_COND][0]
        damped += cond > loop._max_cond
        fast += cond <= loop._max_cond / 4 and not loop._use_null_space  # the kernel's Gram-matrix path
        scale = 1.0 + np.abs(expected).max()
        if cond < 1e8:  # the condition number itself is noise at a singular phi_hat
            np.testing.assert_allclose(got[_COND], expected[_COND], rtol=1e-9)
        rest = np.r_[np.arange(0, 53), np.arange(54, got.size)]
        np.testing.assert_allclose(got[rest], expected[rest], atol=1e-10 * scale * max(1.0, min(cond, 1e6)))
    assert damped > 0  # the damped branch was exercised
    assert fast > 0 or loop._use_null_space  # and the fast path, where the kernel has one


def test_rbf_kernel_is_eq_6():
    from drake_anc.rbf import RbfNetwork
    centers = RNG.normal(size=(16, 5))
    net = RbfNetwork(centers, RNG.uniform(1, 2, 16), RNG.uniform(0.5, 2, 5))
    Z = RNG.normal(size=5)
    expected = np.exp(-np.sum((Z / net.input_scale - centers) ** 2, axis=1) / net.widths ** 2)
    np.testing.assert_allclose(net.basis(Z), expected, rtol=1e-12)
