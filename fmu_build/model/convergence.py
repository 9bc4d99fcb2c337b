"""Mesh-convergence report: elastic natural frequencies at home for refined meshes.

Usage: ``python -m fmu_build.model.convergence [--meshes 1,2,2,1 2,2,2,2 4,4,4,4 8,8,8,8]
[--modes 6]``.
Prints, per mesh, the first elastic natural frequencies (cranks driven, i.e. eig(K_lin, M_lin)
without the two rigid modes) and the largest |eigenvalue| of F_lin (the stiffness the FMU's
integrator must cope with).
"""

from __future__ import annotations

import argparse

import numpy as np

from fmu_build.model.mesh import parse_elements
from fmu_build.model.plant import Plant

DEFAULT_MESHES = ((1, 2, 2, 1), (2, 2, 2, 2), (4, 4, 4, 4), (8, 8, 8, 8))


def convergence_table(meshes: tuple[tuple[int, ...], ...] = DEFAULT_MESHES,
                      n_modes: int = 6) -> list[dict]:
    """For each mesh: n_u, first ``n_modes`` elastic frequencies [Hz], max |eig(F_lin)| [1/s]."""
    rows = []
    for mesh in meshes:
        plant = Plant(mesh)
        lin = plant.linearize()
        freqs = plant.natural_frequencies()
        rows.append({
            "elements": tuple(mesh), "n_u": plant.n_u, "freqs_hz": freqs[:n_modes],
            "max_abs_eig": float(np.abs(np.linalg.eigvals(lin.F)).max()),
        })
    return rows


def main(argv: list[str] | None = None) -> int:
    """Print the mesh-convergence table."""
    ap = argparse.ArgumentParser(prog="python -m fmu_build.model.convergence", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--meshes", nargs="+", default=[",".join(map(str, m)) for m in DEFAULT_MESHES])
    ap.add_argument("--modes", type=int, default=6)
    args = ap.parse_args(argv)
    meshes = tuple(parse_elements(m) for m in args.meshes)
    rows = convergence_table(meshes, args.modes)
    head = f"{'mesh':>10} {'n_u':>4} " + " ".join(f"{'f' + str(i + 1) + ' [Hz]':>10}"
                                                   for i in range(args.modes))
    print("Elastic natural frequencies at home (cranks driven, rigid modes removed)")
    print(head + f" {'max|eig F_lin| [1/s]':>21}")
    for r in rows:
        mesh = ",".join(map(str, r["elements"]))
        print(f"{mesh:>10} {r['n_u']:>4} " + " ".join(f"{f:10.3f}" for f in r["freqs_hz"])
              + f" {r['max_abs_eig']:21.1f}")
    last, prev = rows[-1]["freqs_hz"], rows[-2]["freqs_hz"]
    print("relative change between the last two meshes: "
          + " ".join(f"{d:.2e}" for d in np.abs(prev / last - 1)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
