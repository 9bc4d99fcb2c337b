"""Exact solver of the MPC's hard-bounded QP: a warm-started dual active-set method.

The problem, over the moves ``x`` (n,) with a positive definite Hessian ``P`` (n, n)::

    min 1/2 x' P x + q' x     subject to     A x + c <= b      (r one-sided rows)

is given by its unconstrained minimizer ``x_u = -P^-1 q`` and the rows' excess there,
``e = A x_u + c - b`` (r,). For an active set ``I`` (rows held at their bound) the
equality-constrained optimum is exact linear algebra::

    M = A P^-1 A',  G = P^-1 A'  (per Hessian),   M_II nu = e_I,
    x = x_u - G_I nu,   A x + c - b = e - M_I nu

and ``I`` is optimal (KKT) when ``nu >= 0`` and no other row is violated.

The method is Goldfarb and Idnani's dual active-set method, in this range-space form: it keeps
``nu >= 0`` (dual feasible) and adds the most violated row; raising that row's multiplier moves
the others along ``-M_II^-1 M_Ip``, and a multiplier that reaches 0 first leaves the set
(partial step). Rows are only added while independent of the set (Schur complement
``M_pp - M_pI M_II^-1 M_Ip > 0``), so ``M_II`` stays regular, and the cost rises strictly at
every full step: the method ends after finitely many steps, or reports infeasible rows.

It starts from the previous call's optimal set (an MPC's active set changes little from one
step to the next), less the rows whose multiplier turns negative for the new data. For each
set met, ``M_II^-1`` and the matrix ``[M_II^-1; M_I M_II^-1; G_I M_II^-1]`` are cached, so
a step whose set is the previous one costs one small matrix-vector product.

The result is exact up to rounding (no tolerance on optimality); ``tol`` only decides when a row
counts as violated.
"""

from __future__ import annotations

import numpy as np

from pycontroller.linear_model import Array
from pycontroller.per_owner import PerOwner


class ActiveSetQp:
    """The QP of the module docstring for a fixed constraint matrix ``A`` (r, n).

    Args:
        A: (r, n) constraint rows.
        max_iter: active sets tried per start (two starts per solve).
        tol: a row is violated when its excess exceeds ``tol`` (units of ``b``).
        cache_size: active sets kept per Hessian (the cache is cleared beyond it).
    """

    def __init__(self, A: Array, max_iter: int = 60, tol: float = 1e-11,
                 cache_size: int = 1024,
                 shift: tuple[Array, Array] | None = None) -> None:
        self.A = np.ascontiguousarray(A, dtype=float)
        self.r, self.n = self.A.shape
        self.max_iter = int(max_iter)
        self.tol = float(tol)
        self.cache_size = int(cache_size)
        self._G = np.zeros((self.n, self.r))
        self._M = np.zeros((self.r, self.r))
        self._cache: dict[bytes, tuple[Array, Array, Array, int]] = {}
        self._final_cache: dict[bytes, tuple[Array, Array, int]] = {}
        self._hessians: PerOwner[tuple[Array, Array, dict, dict]] = PerOwner()
        self._owner: object = None
        self._warm = np.zeros(self.r, dtype=bool)
        self._mask = np.zeros(self.r, dtype=bool)
        self._en = np.empty(self.r)
        self._nu = np.zeros(self.r)
        self._empty = np.zeros(0)
        self._shift = shift
        self._pad = np.zeros(self.r + 1, dtype=bool)
        self.iterations = 0
        self.nu = np.zeros(0)
        self.active = np.zeros(0, dtype=np.intp)

    def set_hessian_inverse(self, Pinv: Array, owner: object = None) -> None:
        """Install ``P^-1`` (n, n): ``G`` and ``M`` are formed, with an empty per-set cache.

        With ``owner`` (the object the Hessian belongs to, e.g. an MPC law), the data and
        the cache are kept for that object (up to 64 owners), and :meth:`use` switches back
        to them without recomputing."""
        G = Pinv @ self.A.T
        self._G, self._M, self._cache, self._final_cache = G, self.A @ G, {}, {}
        self._owner = owner
        if owner is not None:
            self._hessians.put(owner, (self._G, self._M, self._cache, self._final_cache))

    def use(self, owner: object) -> bool:
        """Switch to the data installed for ``owner``; False if there are none."""
        if owner is self._owner:
            return True
        ent = self._hessians.get(owner)
        if ent is None:
            return False
        self._owner = owner
        self._G, self._M, self._cache, self._final_cache = ent
        return True

    def reset_warm_start(self) -> None:
        """Start the next solve from the violated rows (no previous active set)."""
        self._warm[:] = False

    def _entry(self, mask: Array) -> tuple[Array, Array, Array, int]:
        """``(rows, M_II^-1, M_I, k)`` of the set ``mask``, cached.

        Raises:
            numpy.linalg.LinAlgError: the rows of the set are dependent (the dual steps only
                add independent rows, and a warm set is a previous optimal one).
        """
        key = mask.tobytes()
        ent = self._cache.get(key)
        if ent is None:
            idx = np.flatnonzero(mask)
            k = idx.size
            MI = self._M[:, idx]
            if k:
                Mii = MI[idx]
                Minv = np.linalg.inv(Mii)
            else:
                Minv = np.zeros((0, 0))
            if len(self._cache) >= self.cache_size:
                self._cache.clear()
            ent = (idx, Minv, MI, k)
            self._cache[key] = ent
        return ent

    def _final(self, mask: Array) -> tuple[Array, Array, int]:
        """``(rows, [M_II^-1; M_I M_II^-1; G_I M_II^-1], k)`` of ``mask`` (cached): one
        product with ``e_I`` gives the multipliers, the excess and the step of the set's
        optimum."""
        key = mask.tobytes()
        ent = self._final_cache.get(key)
        if ent is None:
            idx, Minv, MI, k = self._entry(mask)
            K = np.vstack([Minv, MI @ Minv, self._G[:, idx] @ Minv])
            if len(self._final_cache) >= self.cache_size:
                self._final_cache.clear()
            ent = (idx, K, k)
            self._final_cache[key] = ent
        return ent

    def solve(self, x_u: Array, e: Array) -> Array | None:
        """Optimal ``x`` (n,) for the unconstrained minimizer ``x_u`` (n,) and the excess
        ``e`` (r,) of the rows there, or None if the rows are infeasible or no optimum was
        found within ``max_iter`` additions. After a solve, :attr:`active` holds the active
        rows, :attr:`nu` (len(active),) their multipliers (>= 0) and :attr:`iterations` the
        steps taken (0: the previous active set was optimal)."""
        M, tol = self._M, self.tol
        mask = self._mask
        if self._shift is None:
            mask[:] = self._warm
        else:
            pad = self._pad
            pad[:self.r] = self._warm
            np.logical_or(pad[self._shift[0]], pad[self._shift[1]], out=mask)
        self.iterations = 0
        # warm start: the previous optimal set, less the rows whose multiplier turns negative
        while True:
            try:
                idx, K, k = self._final(mask)
            except np.linalg.LinAlgError:
                mask[:] = False
                continue
            y = K @ e[idx]
            nu_i = y[:k]
            if k == 0 or nu_i.min() >= 0.0:
                break
            mask[idx[nu_i < 0.0]] = False
        ec = self._en
        np.subtract(e, y[k:k + self.r], out=ec)
        if ec.max() <= tol:  # the warm set is optimal: the common case
            self._warm[:] = mask
            self.nu = nu_i
            self.active = idx
            return x_u - y[k + self.r:]
        nu = self._nu
        nu[:] = 0.0
        nu[idx] = nu_i
        y0 = y
        # dual active-set steps (Goldfarb-Idnani): add the most violated row
        for _ in range(self.max_iter):
            p = int(ec.argmax())
            if ec[p] <= tol:
                break
            self.iterations += 1
            mask[p] = False
            while True:  # partial steps drop rows until p can be made active
                idx, Minv, MI, k = self._entry(mask)
                Mp = M[:, p]
                if k:
                    rr = Minv @ Mp[idx]
                    direction = Mp - MI @ rr
                else:
                    rr = self._empty
                    direction = Mp
                schur = direction[p]
                t_p = ec[p] / schur if schur > 1e-10 * M[p, p] else np.inf
                t_d, block = np.inf, -1
                if k:
                    nu_i = nu[idx]
                    pos = rr > 0.0
                    if pos.any():
                        ratios = nu_i[pos] / rr[pos]
                        j = int(ratios.argmin())
                        t_d, block = float(ratios[j]), int(idx[pos][j])
                t = min(t_p, t_d)
                if not np.isfinite(t):
                    self._warm[:] = False
                    return None  # infeasible (p depends on the active rows and cannot move)
                if k:
                    nu[idx] = nu_i - t * rr
                nu[p] += t
                ec -= t * direction
                if t_p <= t_d:
                    mask[p] = True
                    break
                nu[block] = 0.0
                mask[block] = False
        else:
            self._warm[:] = False
            return None
        # the optimum of the final set, in one exact solve
        if self.iterations:
            idx, K, k = self._final(mask)
            y = K @ e[idx]
        else:
            y = y0
        self._warm[:] = mask
        self.nu = y[:k]
        self.active = idx
        return x_u - y[k + self.r:]
