"""The bank-tuning procedure's ranking (cosim.studies.bank_tuning.rank) on synthetic records.

Every candidate gets the two tuning tests and a few held-out runs whose torques after the
motion are set by hand, so the order the ranking must produce is known in advance.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from cosim.runner import RunRecord, RunSpec
from cosim.settings import make_settings
from cosim.studies import bank_tuning as bt

T = np.arange(0.0, 3.0 + 1e-9, 1e-3)   # a robustness run: the joint test held to 3 s
SETTINGS = make_settings({"scenario": "joint"}, check_fmu=False)


def _held_out(tag: dict, peak: float, at_bound: bool = False) -> RunRecord:
    """A stationary held-out run whose torque after the motion peaks at ``peak`` [N m]
    (or sits at the 2 N m bound)."""
    q1D = np.minimum(T, 0.5)
    zero = np.zeros_like(T)
    tau = np.where(T >= 0.6, (2.0 if at_bound else peak) * np.sin(2 * np.pi * 50.0 * T), 0.5)
    sig = {"t": T, "q1D": q1D, "q2D": zero, "true_q1": q1D, "true_q2": zero,
           "true_u1": 1e-3 * np.sin(2 * np.pi * 50.0 * T), "true_u18": zero,
           "tau1": tau, "tau2": zero}
    return RunRecord(RunSpec("held", SETTINGS, {**tag, "test": "held-out"}), "k", "ok", None,
                     "", float(T[-1]), {}, sig, {}, False)


def _tuning(tag: dict, test: str, line_e: float, k2: float, swaps: int) -> RunRecord:
    return RunRecord(RunSpec(test, SETTINGS, {**tag, "test": test}), "k", "ok", None, "",
                     1.0, {"ee_error_max": line_e, "k2": k2}, {}, {"design_swaps": swaps},
                     False)


def _records(special: dict[tuple, dict]) -> list[RunRecord]:
    """Records of every candidate: by default 3 stable held-out runs peaking at 1.5 N m,
    line error 0.4 mm, k2 0.05 mrad, 5 switches; ``special`` overrides per candidate."""
    out = []
    for hp, ratio, mem, sw in itertools.product(bt.HORIZONS, bt.RATIOS, bt.MEMORIES,
                                                bt.SWITCHES):
        tag = {"Hp": hp, "ratio": ratio, "memory": mem, "switch": sw}
        c = {"peaks": (1.5, 1.5, 1.5), "bound": 0, "line": 4e-4, "k2": 5e-5, "swaps": 5,
             **special.get((hp, ratio, mem, sw), {})}
        out += [_held_out(tag, pk, at_bound=i < c["bound"]) for i, pk in enumerate(c["peaks"])]
        out.append(_tuning(tag, "line T=0.8 s", c["line"], 1e-4, c["swaps"]))
        out.append(_tuning(tag, "joint", 1e-3, c["k2"], 0))
    return out


def test_rank_orders_by_k2_then_stability_then_headroom_then_tracking():
    cands = list(itertools.product(bt.HORIZONS, bt.RATIOS, bt.MEMORIES, bt.SWITCHES))
    best_line, low_peak, more_stable, k2_miss = cands[3], cands[7], cands[11], cands[20]
    rows = bt.rank(_records({
        best_line: {"line": 3e-4},                     # the best tracking, default headroom
        low_peak: {"peaks": (1.0, 1.1, 0.9)},          # more headroom, default tracking
        # every run stable and the lowest peak, but misses the joint test's k2
        k2_miss: {"peaks": (0.5, 0.5, 0.5), "k2": 2e-4},
        # one held-out run at the bound: fewer stable runs, whatever its headroom
        more_stable: {"peaks": (0.8, 0.8, 0.8), "bound": 1, "line": 1e-4},
    }))

    def key(r: dict) -> tuple:
        return (r["Hp"], r["ratio"], r["memory"], r["switch"])

    order = [key(r) for r in rows]
    assert order[0] == low_peak and order[1] == best_line
    assert order.index(more_stable) == len(order) - 2 and order[-1] == k2_miss
    first = rows[0]
    assert first["stable"] == first["runs"] == 3
    assert abs(first["peak_after"] - 1.1) < 1e-3      # the largest of its runs' peaks [N m]
    assert rows[-2]["stable"] == 2


@pytest.mark.parametrize("args, message", [
    (["--versus-known", "3", "3"], "0 <= FIRST < END"),
    (["--versus-known", "0", "2", "--hold", "0.5"], "at least 1 s"),
    (["--versus-known", "0", "2", "--hold", "nan"], "at least 1 s"),
])
def test_bad_arguments_are_refused_before_any_run(args, message, capsys):
    with pytest.raises(SystemExit) as exc:
        bt.main(args)
    assert exc.value.code == 2 and message in capsys.readouterr().err
