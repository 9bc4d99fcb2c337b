"""Controllability and observability checks for discrete models.

Krylov matrices ``[B, AB, ..., A^(n-1) B]`` of a 40-state model sampled at 1 ms are numerically
rank deficient whatever the truth, so the rank decision here uses the PBH (Popov-Belevitch-
Hautus) test: the pair ``(A, B)`` is controllable iff ``[A - lam I, B]`` has full row rank for
every eigenvalue ``lam`` of ``A`` (dually ``[A - lam I; C]`` full column rank for observability).
Each eigenvalue's margin is the smallest singular value of that matrix, relative to
``max(||A||, ||B||)``, computed after a diagonal balancing of ``A`` (the states' units span many
decades) and normalizing the columns of ``B``; the rank is declared full if every margin exceeds
``tol``. Modes that decay within a sample or two (``|lam|`` ~ 1e-13 for the overdamped
high-frequency modes at 1 ms) are numerically lost by sampling; they are stable, so the report
also states stabilizability / detectability: every mode failing the test has ``|lam| < 1``.

As a quantitative companion the report gives the finite-horizon Gramian (``N`` steps) condition
number; with rigid-body modes (eigenvalue 1) the infinite-horizon Gramian does not exist.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from pycontroller.linear_model import Array

PBH_TOL = 1.0e-10
"""Default relative tolerance of the PBH margin (below it a mode counts as lost)."""


@dataclass(frozen=True)
class StructureReport:
    """Result of a PBH controllability or observability test.

    Attributes:
        kind: ``"controllability"`` or ``"observability"``.
        full_rank: True iff every eigenvalue's PBH margin exceeds ``tol``.
        rank: number of eigenvalues (with multiplicity) passing the test, out of ``n``.
        n: state dimension.
        eigenvalues: (n,) eigenvalues of ``A`` (complex).
        margins: (n,) relative PBH margins, one per eigenvalue.
        weakest: indices of the five smallest margins (ascending).
        gramian_cond: condition number of the ``horizon``-step Gramian.
        gramian_min_sv: smallest singular value of that Gramian.
        horizon: number of steps of the Gramian.
        tol: tolerance used.
        stable_if_lost: True iff every mode failing the test has ``|lam| < 1`` (the pair is
            stabilizable resp. detectable).
        max_lost_modulus: largest ``|lam|`` among the failing modes (0 if none).
    """

    kind: str
    full_rank: bool
    rank: int
    n: int
    eigenvalues: Array
    margins: Array
    weakest: Array
    gramian_cond: float
    gramian_min_sv: float
    horizon: int
    tol: float
    stable_if_lost: bool
    max_lost_modulus: float

    def summary(self, Ts: float | None = None) -> str:
        """A few human-readable lines; with ``Ts`` the weakest modes are given in Hz."""
        lines = [
            f"{self.kind}: {'full rank' if self.full_rank else 'RANK DEFICIENT'} "
            f"(PBH rank {self.rank}/{self.n}, tol {self.tol:.1e}); "
            f"{self.horizon}-step Gramian cond {self.gramian_cond:.3e}, "
            f"min sv {self.gramian_min_sv:.3e}",
            f"  modes failing: {self.n - self.rank}, largest |lambda| among them "
            f"{self.max_lost_modulus:.3e} -> "
            + ("stabilizable" if self.kind == "controllability" else "detectable")
            + (": yes" if self.stable_if_lost else ": NO"),
        ]
        for i in self.weakest:
            lam = self.eigenvalues[i]
            where = f"|lambda| = {abs(lam):.3e}"
            if Ts is not None and lam != 0:
                s = np.log(lam) / Ts
                where += f", s = log(lambda)/Ts = {s.real:+.3e} {s.imag:+.3e}j 1/s"
            lines.append(f"  weakest mode {where}: margin {self.margins[i]:.3e}")
        if Ts is not None:
            lines.append("  (s aliases above 1/(2 Ts); its angle is meaningless for |lambda| ~ 0)")
        return "\n".join(lines)


def _gramian(A: Array, B: Array, horizon: int) -> Array:
    """``sum_{k<horizon} A^k B B^T A^kT`` by doubling (``horizon`` rounded up to 2^j)."""
    W = B @ B.T
    Ak = A.copy()
    steps = 1
    while steps < horizon:
        W = W + Ak @ W @ Ak.T
        Ak = Ak @ Ak
        steps *= 2
    return W


def _balanced(A: Array, B: Array) -> tuple[Array, Array]:
    """Diagonal similarity ``T`` balancing ``A`` (states in m, rad and their rates span many
    decades at 1 ms); ``B`` in the new coordinates with unit-norm columns (input scaling does
    not change the rank)."""
    Ab, (scale, _) = sla.matrix_balance(A, permute=False, separate=True)
    Bb = B / scale[:, None]
    norms = np.linalg.norm(Bb, axis=0)
    return Ab, Bb / np.where(norms > 0, norms, 1.0)


def _pbh(A: Array, B: Array, kind: str, tol: float, horizon: int) -> StructureReport:
    n = A.shape[0]
    W = _gramian(A, B, horizon)
    A, B = _balanced(A, B)
    lam = sla.eigvals(A)
    # Eigenvalue 1 (rigid-body motion, integrators) is defective; its computed copies scatter
    # by ~eps^(1/k). Evaluate the test at exactly 1 for them (no elastic mode sampled at 1 ms
    # comes within 1e-4 of 1).
    lam = np.where(np.abs(lam - 1.0) < 1.0e-4, 1.0 + 0.0j, lam)
    scale = max(np.linalg.norm(A, 2), np.linalg.norm(B, 2))
    margins = np.empty(n)
    eye = np.eye(n)
    for i, li in enumerate(lam):
        Mi = np.hstack([A - li * eye, B])
        margins[i] = sla.svdvals(Mi)[-1] / scale
    sv = sla.svdvals(W)
    cond = float(sv[0] / sv[-1]) if sv[-1] > 0 else float("inf")
    order = np.argsort(margins)
    lost = np.abs(lam[margins <= tol])
    max_lost = float(lost.max()) if lost.size else 0.0
    return StructureReport(
        kind=kind, full_rank=bool(np.all(margins > tol)), rank=int(np.sum(margins > tol)),
        n=n, eigenvalues=lam, margins=margins, weakest=order[: min(5, n)],
        gramian_cond=cond, gramian_min_sv=float(sv[-1]), horizon=horizon, tol=tol,
        stable_if_lost=bool(max_lost < 1.0 - 1.0e-9), max_lost_modulus=max_lost,
    )


def controllability(A: Array, B: Array, tol: float = PBH_TOL,
                    horizon: int = 1000) -> StructureReport:
    """PBH controllability test of ``(A, B)``: (n, n), (n, m)."""
    return _pbh(A, B, "controllability", tol, horizon)


def observability(A: Array, C: Array, tol: float = PBH_TOL,
                  horizon: int = 1000) -> StructureReport:
    """PBH observability test of ``(A, C)``: (n, n), (p, n) (controllability of the dual)."""
    return _pbh(A.T, C.T, "observability", tol, horizon)


def unobservable_at(A: Array, C: Array, lam: complex, tol: float = PBH_TOL) -> bool:
    """True iff the mode(s) of ``A`` at eigenvalue ``lam`` are unobservable from ``C``."""
    n = A.shape[0]
    A, Ct = _balanced(A.T, C.T)
    scale = max(np.linalg.norm(A, 2), np.linalg.norm(Ct, 2))
    Mi = np.hstack([A - lam * np.eye(n), Ct])
    return bool(sla.svdvals(Mi)[-1] / scale <= tol)


def report(A: Array, B: Array, C: Array, Ts: float | None = None) -> str:
    """Controllability (from the torques) and observability (from the outputs) summaries of
    ``(A, B, C)``, e.g. ``report(dm.A, dm.B, dm.C, dm.Ts)`` for a :class:`DiscreteModel`."""
    return controllability(A, B).summary(Ts) + "\n" + observability(A, C).summary(Ts)


def main() -> None:
    """Print the report for the project's plant linearized at home (needs fmu_build)."""
    from pycontroller.linear_model import plant_model
    from pycontroller.prediction import discretize

    dm = discretize(plant_model())
    print("linearization at home, Ts = 1 ms, y = [u1, u18, q1, q2]")
    print(report(dm.A, dm.B, dm.C, dm.Ts))
