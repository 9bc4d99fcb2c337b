"""The integrator's coefficient tables, read from the C source, satisfy the order conditions.

Each method in fmu_build/runtime/ffb_integrator.c must meet the Rosenbrock order conditions
(Hairer & Wanner II, Table IV.7.1) up to its claimed order, with its gamma; a mistyped digit
in any coefficient breaks at least one of them far above round-off.
"""

from __future__ import annotations

import re

import numpy as np
import pytest
from fmu_support import ROOT

SRC = (ROOT / "fmu_build" / "runtime" / "ffb_integrator.c").read_text()


def _array(name: str) -> np.ndarray:
    m = re.search(rf"static const double {name}(?:\[\d+\])+ = (\{{.*?\}});", SRC, re.S)
    assert m, name
    text = m.group(1).replace("{", "[").replace("}", "]")
    return np.array(eval(text), dtype=float)  # numbers and C fractions only


def _scalar(name: str) -> float:
    m = re.search(rf"static const double {name} = ([^;]+);", SRC)
    assert m, name
    return float(eval(m.group(1)))


def _from_transformed(gamma: float, a: np.ndarray, c: np.ndarray, m: np.ndarray):
    s = len(m)
    gamma_inv = np.diag(np.full(s, 1.0 / gamma)) - np.tril(c, -1)
    G = np.linalg.inv(gamma_inv)
    return a @ G, G, m @ G


def _conditions(alpha: np.ndarray, G: np.ndarray, b: np.ndarray, g: float) -> list[float]:
    beta = alpha + np.tril(G, -1)
    bp = beta.sum(1)
    al = alpha.sum(1)
    return [
        b.sum() - 1,
        b @ bp - (0.5 - g),
        b @ al**2 - 1 / 3,
        b @ (beta @ bp) - (1 / 6 - g + g * g),
        b @ al**3 - 1 / 4,
        (b * al) @ (alpha @ bp) - (1 / 8 - g / 3),
        b @ (beta @ al**2) - (1 / 12 - g / 3),
        b @ (beta @ (beta @ bp)) - (1 / 24 - g / 2 + 1.5 * g * g - g**3),
    ]


N_CONDITIONS = {1: 1, 2: 2, 3: 4, 4: 8}


def _methods():
    g = _scalar("ros34pw2_gamma")
    yield "ROS34PW2", 3, g, _array("ros34pw2_alpha"), _array("ros34pw2_Gamma"), _array(
        "ros34pw2_b")
    g = _scalar("shamp4_gamma")
    yield ("SHAMP4", 4, g,
           *_from_transformed(g, _array("shamp4_a"), _array("shamp4_c"), _array("shamp4_m")))
    g = _scalar("rodas4_gamma")
    yield ("RODAS4", 4, g,
           *_from_transformed(g, _array("rodas4_a"), _array("rodas4_c"), _array("rodas4_m")))
    g = _scalar("rodas5p_gamma")
    m = np.concatenate([_array("rodas5p_a6"), [1.0, 1.0, 1.0]])
    yield ("RODAS5P", 4, g,  # order 5 overall; the conditions listed here go to order 4
           *_from_transformed(g, _array("rodas5p_a"), _array("rodas5p_c"), m))


@pytest.mark.parametrize("method", list(_methods()), ids=lambda m: m[0])
def test_order_conditions(method) -> None:
    name, order, g, alpha, G, b = method
    res = _conditions(alpha, G, b, g)[:N_CONDITIONS[order]]
    assert np.max(np.abs(res)) < 1e-12, (name, res)
    if order < 4:  # and it is not of higher order by accident (the check can fail)
        assert np.max(np.abs(_conditions(alpha, G, b, g))) > 1e-6


def test_rodas5p_fifth_order_quadrature_condition() -> None:
    g = _scalar("rodas5p_gamma")
    m = np.concatenate([_array("rodas5p_a6"), [1.0, 1.0, 1.0]])
    alpha, _, b = _from_transformed(g, _array("rodas5p_a"), _array("rodas5p_c"), m)
    assert abs(b @ alpha.sum(1) ** 4 - 1 / 5) < 1e-12


def test_stiffly_accurate_methods_end_on_their_last_stage() -> None:
    """RODAS4/RODAS5P: the solution weights equal the last stage's propagation row plus 1."""
    a = _array("rodas4_a")
    assert np.allclose(_array("rodas4_m"), np.append(a[-1, :-1], 1.0))
    a5 = _array("rodas5p_a")
    assert np.allclose(a5[-1, :5], _array("rodas5p_a6")) and a5[-1, 5] == a5[-1, 6] == 1.0
