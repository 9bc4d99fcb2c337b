"""Draw the mechanism at home with its nodes and the numbering of the elastic DOFs.

Usage: ``python -m fmu_build.generate.dof_figure [--elements 1,2,2,1] [--out FILE.png]``
(default output docs/figures/dof_numbering.png).
"""

from __future__ import annotations

import argparse
import pathlib

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from fmu_build.model.kinematics import home_q, joint_positions  # noqa: E402
from fmu_build.model.mesh import LINK_ENDS, make_mesh, parse_elements  # noqa: E402


def draw(elements: tuple[int, ...], out: pathlib.Path) -> None:
    """Write the DOF-numbering figure for ``elements`` to ``out`` (PNG)."""
    mesh = make_mesh(elements)
    pts = joint_positions(home_q())
    fig, ax = plt.subplots(figsize=(9, 6))
    colors = ["tab:blue", "tab:orange", "tab:green", "tab:red"]
    placed: dict[tuple[float, float], int] = {}
    for k, (a, b) in enumerate(LINK_ENDS):
        P0, P1 = pts[a], pts[b]
        ax.plot([P0[0], P1[0]], [P0[1], P1[1]], "-", color=colors[k], lw=3,
                label=f"link {k + 1} ({a}->{b}), {mesh.elements[k]} element(s)")
        d = (P1 - P0) / np.linalg.norm(P1 - P0)
        nrm = np.array([-d[1], d[0]])
        nrm = nrm if nrm[1] >= 0 else -nrm  # rotation labels above the link
        for j, dofs in enumerate(mesh.node_dofs[k]):
            P = P0 + (P1 - P0) * j / mesh.elements[k]
            ax.plot(*P, "ko", ms=5)
            key = (round(P[0], 6), round(P[1], 6))
            ix, iy, it = dofs
            if ix >= 0 and key not in placed:
                placed[key] = 1
                ax.annotate(f"u{ix + 1}, u{iy + 1} (x, y)", P, xytext=(6, -16),
                            textcoords="offset points", fontsize=8)
            if it >= 0:
                # the rotation DOF is drawn inside the link, near its node
                frac = 0.18 / mesh.elements[k]
                frac = frac if j == 0 else (-frac if j == mesh.elements[k] else 0.0)
                Q = P + (P1 - P0) * frac + 0.03 * nrm
                ax.annotate(f"u{it + 1} (rot.)", Q, fontsize=8, color=colors[k], ha="center")
    for name, P in pts.items():
        ax.annotate(name, P, xytext=(-14, 6), textcoords="offset points", fontsize=12,
                    weight="bold")
    for name in ("A", "E"):
        ax.plot(*pts[name], "ks", ms=10)
    q = home_q()
    ax.set_title(f"Elastic DOF numbering, mesh {mesh.elements} ({mesh.n_u} DOFs); home pose "
                 f"q = ({np.degrees(q[0]):.2f}, {np.degrees(q[1]):.2f}) deg")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_aspect("equal")
    ax.grid(alpha=0.3)
    ax.legend(loc="lower center", fontsize=8)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point."""
    ap = argparse.ArgumentParser(prog="python -m fmu_build.generate.dof_figure",
                                 description=__doc__)
    ap.add_argument("--elements", default="1,2,2,1")
    ap.add_argument("--out", type=pathlib.Path,
                    default=pathlib.Path("docs/figures/dof_numbering.png"))
    args = ap.parse_args(argv)
    draw(parse_elements(args.elements), args.out)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
