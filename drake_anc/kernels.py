"""Compiled (numba) kernels of the controller's hot path.

The readable, general implementations are ``kinematics.DhKinematics`` and
``quaternion``; the functions here compute the same equations in one compiled
call each, because the closed loop evaluates them about 4,000 times per
simulated second (the robust term (23) makes the loop stiff) and a Python
version costs some 150 small numpy calls per evaluation.  Every kernel is
checked against its readable counterpart in ``tests/test_kernels.py``.

Compiled code cannot call Drake, so the two rotation conversions the kernels
need are written out here: eq. (2) for quaternion -> matrix (normalised, as
Drake's ``RotationMatrix(Quaternion)``), and Drake's own branch-on-the-largest-
diagonal algorithm of ``RotationMatrix::ToQuaternion`` for matrix ->
quaternion, with the sign made canonical (``w >= 0``); the tests compare both
with Drake, including half-turns where the sign is delicate (erratum E9).

Numba caches the machine code next to this file (``cache=True``), so only the
first run after an install compiles (about 30 s for all kernels).  Numba's
cache notices an edit only to the file of the function it caches, so a
compiled function calls compiled functions of its own module only (other
modules' kernels are called from Python, as ``sampled_controller`` does).
"""

import os

import numpy as np
from numba import njit

_JIT = dict(cache=True, nogil=True)

#: Layout of the kinematic loop's result vector, (start, stop) of each part;
#: ``KinematicLoop``'s outputs are these slices.  After ``COND`` come the
#: regression term (m entries, from ``TERMS``) and the prediction term (m).
E1, EQ, THD_D, E2, Z1, COND = (0, 6), (6, 10), (10, 16), (16, 22), (22, 53), (53, 54)
TERMS = 54

#: Decorator for the plain numpy functions of the other modules that run once
#: per derivative evaluation (laws 25, 26, the robust term, friction, the
#: trajectory): the same source, compiled.
jit = njit(**_JIT)


@njit(**_JIT)
def rotation_from_wxyz(q):
    """Eq. (2) on the normalised quaternion: ``R = (qo^2 - qv.qv) I + 2 qv qv^T + 2 qo A(qv)``."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    s = 2.0 / (w * w + x * x + y * y + z * z)
    R = np.empty((3, 3))
    R[0, 0] = 1.0 - s * (y * y + z * z)
    R[0, 1] = s * (x * y - w * z)
    R[0, 2] = s * (x * z + w * y)
    R[1, 0] = s * (x * y + w * z)
    R[1, 1] = 1.0 - s * (x * x + z * z)
    R[1, 2] = s * (y * z - w * x)
    R[2, 0] = s * (x * z - w * y)
    R[2, 1] = s * (y * z + w * x)
    R[2, 2] = 1.0 - s * (x * x + y * y)
    return R


@njit(**_JIT)
def quaternion_from_rotation(M):
    """``[w, x, y, z]`` of a rotation matrix, ``w >= 0`` (as
    ``quaternion.quaternion_from_rotation``)."""
    trace = M[0, 0] + M[1, 1] + M[2, 2]
    q = np.empty(4)
    if trace >= M[0, 0] and trace >= M[1, 1] and trace >= M[2, 2]:
        q[0] = 1.0 + trace
        q[1] = M[2, 1] - M[1, 2]
        q[2] = M[0, 2] - M[2, 0]
        q[3] = M[1, 0] - M[0, 1]
    elif M[0, 0] >= M[1, 1] and M[0, 0] >= M[2, 2]:
        q[0] = M[2, 1] - M[1, 2]
        q[1] = 1.0 - (trace - 2.0 * M[0, 0])
        q[2] = M[0, 1] + M[1, 0]
        q[3] = M[0, 2] + M[2, 0]
    elif M[1, 1] >= M[2, 2]:
        q[0] = M[0, 2] - M[2, 0]
        q[1] = M[0, 1] + M[1, 0]
        q[2] = 1.0 - (trace - 2.0 * M[1, 1])
        q[3] = M[1, 2] + M[2, 1]
    else:
        q[0] = M[1, 0] - M[0, 1]
        q[1] = M[0, 2] + M[2, 0]
        q[2] = M[1, 2] + M[2, 1]
        q[3] = 1.0 - (trace - 2.0 * M[2, 2])
    norm = np.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    if q[0] < 0.0:
        norm = -norm
    for i in range(4):
        q[i] /= norm
    return q


@njit(**_JIT)
def dh_frames(theta, cos_alpha, sin_alpha):
    """World axes ``x_i, z_i`` of DH frames ``0..n`` (rows) and the end-effector
    rotation, ``A_i = Rz(theta_i) Rx(alpha_i)`` chained (``DhKinematics.frames``)."""
    n = theta.size
    x = np.zeros((n + 1, 3))
    y = np.zeros(3)
    z = np.zeros((n + 1, 3))
    x[0, 0] = 1.0
    y[1] = 1.0
    z[0, 2] = 1.0
    for i in range(n):
        ct, st = np.cos(theta[i]), np.sin(theta[i])
        ca, sa = cos_alpha[i], sin_alpha[i]
        for k in range(3):
            xi, yi, zi = x[i, k], y[k], z[i, k]
            x[i + 1, k] = ct * xi + st * yi
            y[k] = ca * (-st * xi + ct * yi) + sa * zi
            z[i + 1, k] = sa * (st * xi - ct * yi) + ca * zi
    R = np.empty((3, 3))
    for k in range(3):
        R[k, 0], R[k, 1], R[k, 2] = x[n, k], y[k], z[n, k]
    return x, z, R


@njit(**_JIT)
def _cross(a, b):
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


@njit(**_JIT)
def length_basis(x, z):
    """Direction of each length term, ``[x_1..x_n, z_0..z_{n-1}]`` (2n, 3)."""
    n = x.shape[0] - 1
    B = np.empty((2 * n, 3))
    B[:n] = x[1:]
    B[n:] = z[:n]
    return B


@njit(**_JIT)
def jacobian(x, z, lengths):
    """Geometric Jacobian ``[Jp; Jw]`` (6 x n) at the full length vector
    ``[a_1..a_n, d_1..d_n]`` (eq. 4, ``DhKinematics.jacobian``)."""
    n = x.shape[0] - 1
    J = np.empty((6, n))
    lever = np.zeros(3)  # p - o_{j-1}: the length terms joint j moves
    for j in range(n - 1, -1, -1):
        for k in range(3):
            lever[k] += lengths[j] * x[j + 1, k] + lengths[n + j] * z[j, k]
        c = _cross(z[j], lever)
        for k in range(3):
            J[k, j] = c[k]
            J[3 + k, j] = z[j, k]
    return J


@njit(**_JIT)
def kinematic_loop(x, pose, phi_hat, reference,
                   cos_alpha, sin_alpha, nominal_lengths, uncertain_index, link_of_uncertain,
                   Kp, Kv, null_space, use_null_space, max_condition_number, sign, measured_q):
    """``KinematicLoop.compute`` (eqs. 9, 11, 15, 20, 25 and E14) in one call:
    ``x = [theta; thd]``, ``pose = [p; q]``, ``reference = [pd; pd_dot; pd_ddot;
    qd; wd; wd_dot]``; returns the loop's result vector (layout in
    ``kinematic_loop``)."""
    n = cos_alpha.size
    m = phi_hat.size
    theta, thd = x[:n], x[n:]
    p, q = pose[:3], pose[3:7]
    pd, pd_dot, pd_ddot = reference[0:3], reference[3:6], reference[6:9]
    qd, wd, wd_dot = reference[9:13], reference[13:16], reference[16:19]
    out = np.empty(TERMS + 2 * m)
    ep = sign * (pd - p)
    Rd = rotation_from_wxyz(qd)
    eq = quaternion_from_rotation(Rd.T @ rotation_from_wxyz(q))
    ev = eq[1:]
    fx, fz, _ = dh_frames(theta, cos_alpha, sin_alpha)
    lengths = nominal_lengths.copy()
    for k in range(m):
        lengths[uncertain_index[k]] = phi_hat[k]
    J = jacobian(fx, fz, lengths)
    # Lambda J_hat with Lambda = [[-I, 0], [0, Rd^T]] (eq. 15).
    LJ = np.empty((6, n))
    LJ[:3] = -J[:3]
    LJ[3:] = Rd.T @ J[3:]
    rhs = np.empty(6)
    rhs[:3] = pd_dot + Kp * ep
    rhs[3:] = -(Rd.T @ wd) + Kv * ev
    # Fast path: the squared singular values from the 6 x 6 Gram matrix (half the
    # cost of an SVD); sigma_min^2 from it is accurate to eps * cond^2 relative, so
    # it is trusted only well inside the limit (cond <= max_condition_number / 4,
    # where LJ is square and invertible and A^+ = A^-1); everything else, and the
    # null-space term, goes through the SVD.
    fast = False
    if not use_null_space and LJ.shape[0] == LJ.shape[1]:
        lam = np.linalg.eigvalsh(LJ.T @ LJ)  # ascending
        limit = 0.25 * max_condition_number
        if lam[0] > 0.0 and lam[-1] <= limit * limit * lam[0]:
            fast = True
            cond = np.sqrt(lam[-1] / lam[0])
            thd_d = -np.linalg.solve(LJ, rhs)
    if not fast:
        U, s, Vt = np.linalg.svd(LJ)
        cond = s[0] / s[-1] if s[-1] > 0.0 else np.inf
        # E14: below sigma_thr the inverse is damped with mu^2 = (1 - (s_min/s_thr)^2) s_thr^2,
        # zero at the threshold, so thd_d is continuous in phi_hat.
        s_thr = s[0] / max_condition_number
        if s[-1] >= s_thr:
            s_inv = 1.0 / s
        else:
            mu2 = (1.0 - (s[-1] / s_thr) ** 2) * s_thr * s_thr
            s_inv = s / (s * s + mu2)
        thd_d = -(Vt.T @ (s_inv * (U.T @ rhs)))
        if use_null_space:  # (I - A^+ A) lam: the directions A does not see
            thd_d += null_space - Vt.T @ ((s * s_inv) * (Vt @ null_space))
    e2 = thd - thd_d
    if measured_q:
        q_in = q.copy() if q @ qd >= 0.0 else -q
    else:
        q_in = qd.copy()
    out[E1[0]:E1[0] + 3], out[E1[0] + 3:E1[1]] = ep, ev
    out[EQ[0]:EQ[1]] = eq
    out[THD_D[0]:THD_D[1]] = thd_d
    out[E2[0]:E2[1]] = e2
    z = Z1[0]  # Z1 = [ep, ev, e2, pd, pd_dot, pd_ddot, q, wd, wd_dot] (eq. 20)
    out[z:z + 3], out[z + 3:z + 6], out[z + 6:z + 12] = ep, ev, e2
    out[z + 12:z + 15], out[z + 15:z + 18], out[z + 18:z + 21] = pd, pd_dot, pd_ddot
    out[z + 21:z + 25], out[z + 25:z + 28], out[z + 28:Z1[1]] = q_in, wd, wd_dot
    out[COND[0]] = cond
    # Regression term Y_p(theta, thd_d)^T ep, negated (law 25, E7, E10): column k of
    # Y_p is omega_i x f_k, omega_i = sum_{j<=i} thd_d_j z_{j-1} of the link that carries f_k.
    omega = np.empty((n, 3))
    acc = np.zeros(3)
    for i in range(n):
        acc += thd_d[i] * fz[i]
        omega[i] = acc
    B = length_basis(fx, fz)
    p_model = -p.copy()  # F phi_hat + p_known - p
    for i in range(2 * n):
        p_model += lengths[i] * B[i]
    for k in range(m):
        f = B[uncertain_index[k]]
        out[TERMS + k] = -(_cross(omega[link_of_uncertain[k]], f) @ ep)
        out[TERMS + m + k] = f @ p_model  # F^T (F phi_hat - p): the prediction term
    return out


@njit(**_JIT)
def rbf_basis(Z, inv_scale, centers, centers_sq, inv_width_sq):
    """``S(Z)`` of eq. (6) (``RbfNetwork.basis``)."""
    z = Z * inv_scale
    d2 = z @ z - 2.0 * (centers @ z) + centers_sq
    return np.exp(-np.maximum(d2, 0.0) * inv_width_sq)


def compiled_cache_present() -> bool:
    """Whether numba's cache already holds the kinematic loop (so a run most
    likely starts without compiling: a cache made stale by an edit still
    counts); False when it cannot tell."""
    try:
        return os.path.exists(kinematic_loop._cache._cache_file._index_path)
    except AttributeError:  # numba internals moved
        return False
