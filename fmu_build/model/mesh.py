"""Finite-element mesh of the five-bar and the numbering of the elastic DOFs.

Free elastic vector ``u`` (1-based names u1..un), ordered along the chain A->B->C->D, link 4 last
(docs/model.md, "DOF numbering")::

    theta_B(1), [link-1 interior nodes (x, y, theta) A->B], x_B, y_B, theta_B(2),
    [link-2 interior], theta_C(2), x_C, y_C, theta_C(3), [link-3 interior], theta_D(3),
    x_D, y_D, [link-4 interior nodes E->D], theta_D(4)

Translations at the joints B, C, D are shared by the two links that meet there; each link keeps
its own rotation (revolute joints). The ground pins A, E fix the translations and the cranks are
clamped to the motor shafts, so the elastic rotations at A and E are zero as well: those six
coordinates are not in ``u``. All displacements are in the global frame.
"""

from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction

DEFAULT_ELEMENTS: tuple[int, int, int, int] = (1, 2, 2, 1)
#: Most beam elements per link of a mesh, for the FMU builder and the co-simulation alike: every
#: mesh up to 8,8,8,8 (96 elastic DOFs) meets the FMU's accuracy bar with its defaults, which
#: the tests check on 8,8,8,8 and 8,1,1,8 (docs/fmu.md, "Refined meshes"); a fresh 8,8,8,8
#: build takes about 4 min of CPU.
MAX_ELEMENTS = 8
#: Start point and end point name of each link (link frames run A->B, B->C, C->D, E->D).
LINK_ENDS: tuple[tuple[str, str], ...] = (("A", "B"), ("B", "C"), ("C", "D"), ("E", "D"))
CONSTRAINED = -1


@dataclass(frozen=True)
class Mesh:
    """DOF numbering for a given number of beam elements per link.

    Attributes:
        elements: elements per link (n1, n2, n3, n4).
        labels: label of each free elastic DOF, index 0 is u1.
        node_dofs: per link, per node j = 0..n_k (from the link's start point), the indices
            (x, y, theta) into ``u`` (0-based), or :data:`CONSTRAINED` for a zero coordinate.
    """

    elements: tuple[int, int, int, int]
    labels: tuple[str, ...]
    node_dofs: tuple[tuple[tuple[int, int, int], ...], ...]

    @property
    def n_u(self) -> int:
        """Number of free elastic DOFs (18 for the default mesh)."""
        return len(self.labels)

    @property
    def n_z(self) -> int:
        """Number of second-order DOFs z = [u; q]."""
        return self.n_u + 2

    @property
    def n_x(self) -> int:
        """Number of states x = [udot; qdot; u; q]."""
        return 2 * self.n_z

    def index(self, label: str) -> int:
        """0-based index in ``u`` of the DOF with this label (e.g. ``"x_C"``)."""
        try:
            return self.labels.index(label)
        except ValueError:
            raise KeyError(f"no elastic DOF labelled {label!r}; known: {self.labels}") from None

    @property
    def i_xC(self) -> int:
        """Index in ``u`` of the x displacement of the end effector C."""
        return self.index("x_C")

    @property
    def i_yC(self) -> int:
        """Index in ``u`` of the y displacement of the end effector C."""
        return self.index("y_C")

    def point(self, label: str) -> tuple[str, ...]:
        """Where the DOF ``label`` sits, independent of the mesh: (label,) for a joint DOF
        (``x_B``, ``theta_B(1)``, ...), (kind, link, "j/n") in lowest terms for an interior
        node, e.g. ``x_2.1`` of a 2-element link 2 and ``x_2.2`` of a 4-element one are both
        ("x", "2", "1/2"): the midpoint of link 2. Two meshes' DOFs with the same point are the
        same physical coordinate (every displacement is in the global frame)."""
        kind, _, where = label.partition("_")
        if "." not in where:
            return (label,)
        link, node = where.split(".")
        f = Fraction(int(node), self.elements[int(link) - 1])
        return (kind, link, f"{f.numerator}/{f.denominator}")

    def describe(self) -> list[tuple[str, str]]:
        """(name, description) for every free DOF, e.g. ("u1", "rotation of link 1 at B")."""
        out = []
        for i, lab in enumerate(self.labels):
            out.append((f"u{i + 1}", _describe_label(lab)))
        return out


def _describe_label(label: str) -> str:
    kind, _, where = label.partition("_")
    if kind == "theta":
        if "(" in where:  # theta_B(1): rotation of link 1 at joint B
            point, link = where.rstrip(")").split("(")
            return f"elastic rotation of link {link} at joint {point} [rad]"
        link, node = where.split(".")
        return f"elastic rotation of link {link}, interior node {node} [rad]"
    axis = kind
    if "." in where:
        link, node = where.split(".")
        return f"elastic {axis} displacement of link {link}, interior node {node} [m]"
    return f"elastic {axis} displacement of joint {where} [m]"


def parse_elements(text: str) -> tuple[int, int, int, int]:
    """``"1,2,2,1"`` -> (1, 2, 2, 1): four integers in 1..:data:`MAX_ELEMENTS` (spaces ignored).

    Raises:
        ValueError: anything else; the message says what is expected (``must be ..., got ...``).
    """
    parts = str(text).replace(" ", "").split(",")
    if len(parts) != 4 or not all(p.isdigit() for p in parts):
        raise ValueError(f"must be four comma-separated integers n1,n2,n3,n4, got {text!r}")
    vals = tuple(int(p) for p in parts)
    if any(v < 1 or v > MAX_ELEMENTS for v in vals):
        raise ValueError(f"must be four integers in 1..{MAX_ELEMENTS}, got {text!r}")
    return vals  # type: ignore[return-value]


def make_mesh(elements: tuple[int, ...] = DEFAULT_ELEMENTS) -> Mesh:
    """Build the DOF numbering for ``elements`` = (n1, n2, n3, n4) beam elements per link."""
    elements = tuple(int(n) for n in elements)
    if len(elements) != 4 or any(n < 1 for n in elements):
        raise ValueError(f"elements must be four positive integers (n1,n2,n3,n4), got {elements}")
    labels: list[str] = []

    def add(label: str) -> int:
        labels.append(label)
        return len(labels) - 1

    def interior(link: int) -> list[tuple[int, int, int]]:
        nodes = []
        for j in range(1, elements[link - 1]):
            ix = add(f"x_{link}.{j}")
            iy = add(f"y_{link}.{j}")
            it = add(f"theta_{link}.{j}")
            nodes.append((ix, iy, it))
        return nodes

    c = CONSTRAINED
    th_b1 = add("theta_B(1)")
    int1 = interior(1)
    xb, yb = add("x_B"), add("y_B")
    th_b2 = add("theta_B(2)")
    int2 = interior(2)
    th_c2 = add("theta_C(2)")
    xc, yc = add("x_C"), add("y_C")
    th_c3 = add("theta_C(3)")
    int3 = interior(3)
    th_d3 = add("theta_D(3)")
    xd, yd = add("x_D"), add("y_D")
    int4 = interior(4)
    th_d4 = add("theta_D(4)")

    node_dofs = (
        ((c, c, c), *int1, (xb, yb, th_b1)),
        ((xb, yb, th_b2), *int2, (xc, yc, th_c2)),
        ((xc, yc, th_c3), *int3, (xd, yd, th_d3)),
        ((c, c, c), *int4, (xd, yd, th_d4)),
    )
    return Mesh(elements=elements, labels=tuple(labels), node_dofs=node_dofs)
