"""Exponential Rosenbrock methods on the impulse test: can one step per millisecond be accurate?

The FMU's Rosenbrock methods need several substeps per 1 ms communication step, because the
torque held over the step excites the plant's 0.4-8 kHz elastic modes. An exponential integrator
takes the linearized dynamics exactly over the step (for a held input, the zero-order hold is
exact for the linear part), so it is the natural candidate for one substep per millisecond. This
module measures that on the same equations as the FMU (``fmu_build.model.plant.Plant``, the same
generated code), in numpy, against the Radau reference of :mod:`fmu_build.reference`.

Methods (Hochbruck, Ostermann and Schweitzer, SIAM J. Numer. Anal. 47, 2009), for x' = F(x)
with J = F'(x_n) at the start of each step and g(y) = F(y) - J y:

- ``exprb2`` (exponential Rosenbrock-Euler, order 2):
  x+ = x + h phi1(hJ) F(x);
- ``exprb32`` (order 3): U = x + h phi1(hJ) F(x), D = g(U) - g(x),
  x+ = U + 2 h phi3(hJ) D;
- ``exprb43`` (order 4): U2 = x + h/2 phi1(hJ/2) F(x), D2 = g(U2) - g(x),
  U3 = x + h phi1(hJ) (F(x) + D2), D3 = g(U3) - g(x),
  x+ = x + h phi1(hJ) F(x) + h (16 phi3 - 48 phi4)(hJ) D2 + h (-2 phi3 + 12 phi4)(hJ) D3.

phi_k are the entire functions phi_0(z) = e^z, phi_{k+1}(z) = (phi_k(z) - 1/k!) / z, taken from
one matrix exponential of a block matrix (:func:`phi_functions`). This is a measuring tool, not
a fast implementation: a 40-state step costs milliseconds in numpy.

``python -m fmu_build.exponential`` prints the impulse-test errors against the accuracy bar for
each method and number of substeps per millisecond.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable, Sequence

import numpy as np
import scipy.linalg as sla

from fmu_build import reference as ref_mod
from fmu_build.numerics import one_blas_thread

#: Methods: name -> (order, highest phi function used).
METHODS: dict[str, tuple[int, int]] = {"exprb2": (2, 1), "exprb32": (3, 3), "exprb43": (4, 4)}

Vector = np.ndarray
Rhs = Callable[[Vector], Vector]


def phi_functions(A: np.ndarray, k: int) -> list[np.ndarray]:
    """phi_0(A) .. phi_k(A) for a square matrix A, shape (n, n) each.

    The exponential of the block matrix [[A, I, 0, ..], [0, 0, I, ..], .., [0, .., 0]]
    ((k + 1) n square) has phi_j(A) in its first block row, j-th block.
    """
    n = A.shape[0]
    if A.shape != (n, n):
        raise ValueError(f"A must be square, got shape {A.shape}")
    if k < 0:
        raise ValueError(f"k must be >= 0, got {k}")
    big = np.zeros((n * (k + 1), n * (k + 1)))
    big[:n, :n] = A
    for j in range(k):
        big[n * j:n * (j + 1), n * (j + 1):n * (j + 2)] = np.eye(n)
    e = sla.expm(big)
    return [e[:n, n * j:n * (j + 1)] for j in range(k + 1)]


def step(method: str, rhs: Rhs, jac: Callable[[Vector], np.ndarray], x: Vector,
         h: float) -> Vector:
    """One step of ``method`` (a key of :data:`METHODS`) of size h [s] from x, shape (n,),
    for x' = rhs(x) with Jacobian jac(x), shape (n, n). Returns the new state, shape (n,)."""
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}; known: {', '.join(METHODS)}")
    if not h > 0.0:
        raise ValueError(f"step size must be > 0, got {h}")
    f = rhs(x)
    J = jac(x)
    phi = phi_functions(h * J, METHODS[method][1])
    base = x + h * (phi[1] @ f)
    if method == "exprb2":
        return base

    def g(y: Vector) -> Vector:
        return rhs(y) - J @ y

    gx = g(x)
    if method == "exprb32":
        d = g(base) - gx
        return base + 2.0 * h * (phi[3] @ d)
    half = phi_functions(0.5 * h * J, 1)
    d2 = g(x + 0.5 * h * (half[1] @ f)) - gx
    d3 = g(base + h * (phi[1] @ d2)) - gx
    return (base + h * ((16.0 * phi[3] - 48.0 * phi[4]) @ d2)
            + h * ((-2.0 * phi[3] + 12.0 * phi[4]) @ d3))


def impulse_errors(method: str, substeps: int, elements: tuple[int, ...] = (1, 2, 2, 1),
                   formulation: str = "erls") -> dict[str, float]:
    """Errors of ``method`` with ``substeps`` equal steps per 1 ms on the impulse test against
    the Radau reference, in the units of :data:`fmu_build.reference.BAR`."""
    from fmu_build.model.plant import Plant

    if substeps < 1:
        raise ValueError(f"substeps must be >= 1, got {substeps}")
    plant = Plant(elements, formulation, compiled=True)
    ref = ref_mod.cached_reference(elements, formulation)
    n = len(ref.t) - 1
    h = ref_mod.DT / substeps
    x = plant.state()
    xs = np.empty((n + 1, plant.n_x))
    xs[0] = x
    for k in range(n):
        tau = np.array(ref_mod.impulse_torque((k + 0.5) * ref_mod.DT))
        for _ in range(substeps):
            x = step(method, lambda y, tau=tau: plant.rhs(y, tau),
                     lambda y, tau=tau: plant.jacobian(y, tau), x, h)
        xs[k + 1] = x
    lay = plant.layout
    C = np.array([plant.end_effector(xi) for xi in xs])
    return ref_mod.compare(ref, xs[:, lay.q], xs[:, lay.u][:, 0], xs[:, lay.u][:, -1], C)


@one_blas_thread()
def main(argv: Sequence[str] | None = None) -> int:
    """Print the impulse-test errors of each method and number of substeps per millisecond."""
    ap = argparse.ArgumentParser(prog="python -m fmu_build.exponential", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--methods", nargs="+", default=list(METHODS), choices=list(METHODS))
    ap.add_argument("--substeps", nargs="+", type=int, default=[1, 2],
                    help="equal substeps per 1 ms communication step (default: 1 2)")
    args = ap.parse_args(argv)
    if any(s < 1 for s in args.substeps):
        ap.error("--substeps must be >= 1")
    bar = ref_mod.BAR
    print(f"impulse test, 1 s in 1 ms steps, against Radau rtol 1e-10; bar: |dq| <= "
          f"{bar['dq']:.0e} rad, |du| <= {100 * bar['du1_rel']:.0f} % of peak, |dC| <= "
          f"{1e6 * bar['dC']:.0f} um")
    print(f"{'method':<8s} {'substeps':>8s} {'max|dq| rad':>12s} {'du1 %':>8s} {'dutip %':>8s} "
          f"{'dC um':>8s} {'bar':>4s} {'seconds':>8s}")
    for method in args.methods:
        for sub in args.substeps:
            t0 = time.perf_counter()
            e = impulse_errors(method, sub)
            ok = all(e[k] <= bar[k] for k in bar)
            print(f"{method:<8s} {sub:8d} {e['dq']:12.2e} {100 * e['du1_rel']:8.3f} "
                  f"{100 * e['dutip_rel']:8.3f} {1e6 * e['dC']:8.2f} {'yes' if ok else 'no':>4s} "
                  f"{time.perf_counter() - t0:8.1f}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
