"""Gaussian radial-basis-function network, eq. (6)."""

import numpy as np

from . import kernels

# Layout of the network input Z1 (eq. 20): name, size.
Z1_LAYOUT = (("e1", 6), ("e2", 6), ("pd", 3), ("pd_dot", 3), ("pd_ddot", 3),
             ("q", 4), ("wd", 3), ("wd_dot", 3))
Z1_SIZE = sum(n for _, n in Z1_LAYOUT)  # 31


def latin_hypercube(num_points: int, dim: int, spread: float, seed: int) -> np.ndarray:
    """Seeded Latin-hypercube sample in [-spread, spread]^dim: each coordinate
    visits each of ``num_points`` strata once, so the centres cover every input
    direction evenly even with few nodes in a high-dimensional input."""
    rng = np.random.default_rng(seed)
    strata = np.argsort(rng.random((dim, num_points)), axis=1).T  # (l, dim) permutations
    u = (strata + rng.random((num_points, dim))) / num_points
    return spread * (2.0 * u - 1.0)


class RbfNetwork:
    """``S_i(Z) = exp(-|Z/scale - mu_i|^2 / sigma_i^2)`` (eq. 6) on the scaled
    input.  ``centers`` is (l, m), ``widths`` (l,), ``input_scale`` (m,)."""

    def __init__(self, centers, widths, input_scale):
        self.centers = np.ascontiguousarray(centers, dtype=float)
        self.num_nodes, self.input_size = self.centers.shape
        self.widths = np.broadcast_to(np.asarray(widths, dtype=float), (self.num_nodes,)).copy()
        self.input_scale = np.broadcast_to(np.asarray(input_scale, dtype=float), (self.input_size,)).copy()
        if np.any(self.widths <= 0) or np.any(self.input_scale <= 0):
            raise ValueError("RBF widths and input scales must be positive")
        self._inv_scale = 1.0 / self.input_scale
        self._inv_w2 = 1.0 / self.widths ** 2
        self._c2 = np.einsum("ij,ij->i", self.centers, self.centers)

    def basis(self, Z) -> np.ndarray:
        """S(Z), shape (l,).  |z - mu|^2 = |z|^2 - 2 mu.z + |mu|^2 as one
        matrix-vector product."""
        return kernels.rbf_basis(np.ascontiguousarray(Z, dtype=np.float64), *self.kernel_constants)

    @property
    def kernel_constants(self) -> tuple:
        """What ``kernels.rbf_basis`` needs after ``Z``: inverse input scales,
        centres, their squared norms and inverse squared widths."""
        return self._inv_scale, self.centers, self._c2, self._inv_w2


def network_from_config(cfg) -> RbfNetwork:
    """Builds the network a ``NetworkConfig`` describes."""
    scale = np.concatenate([np.full(size, getattr(cfg, f"input_scale_{name}"))
                            for name, size in Z1_LAYOUT])
    centers = latin_hypercube(cfg.num_nodes, Z1_SIZE, cfg.center_spread, cfg.seed)
    return RbfNetwork(centers, cfg.width, scale)
