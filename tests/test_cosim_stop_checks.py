"""The master's per-step stop checks, one channel at a time: each gauge rotation
(``elastic_bound``), each joint error (``joint_error_bound``), each channel of the observer error
``|y_m - y_hat|`` (``observer_bound``), and the count of consecutive solver failures.

Method: 30 ms joint runs on the FMU that move one crank only (``dq2_deg = 0`` or ``dq1_deg = 0``),
so the channels of that crank lead, are recorded with every bound off. For a channel c, a sample k
is chosen where c's value exceeds, by at least :data:`LEAD` times, every value of the same check
before it (c's own before k, the other channels' up to k); the bound is put halfway. The first
sample over the bound is then k, on c alone: the bounded run must stop there with the check's
kind, the time of k and c named in the message, row k recorded and the record up to k the free
run's (a bound does not change the dynamics). Negative control: with the bound 1 % above the
largest value of the check in the whole free run, the same run completes.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from cosim.master import MAX_SOLVER_FAILURES, RunResult, run
from cosim.recorder import column_groups
from cosim.settings import make_settings

DURATION = 0.03
#: One crank moves, the other holds its home angle.
MOVES = {"q1": {"dq2_deg": 0.0}, "q2": {"dq1_deg": 0.0}}
OFF = {"observer_bound": math.inf, "elastic_bound": math.inf, "joint_error_bound": math.inf}
#: Least ratio of the chosen sample's value to every earlier value of its check (measured: 1.17
#: to 35 on these runs); the bound sits halfway, far from round-off of the recorded values.
LEAD = 1.05
#: (bound, failure kind, move, channel index) of every check and channel.
CASES = [("elastic_bound", "diverged", "q1", 0), ("elastic_bound", "diverged", "q2", 1),
         ("joint_error_bound", "diverged", "q1", 0), ("joint_error_bound", "diverged", "q2", 1),
         ("observer_bound", "observer", "q1", 0), ("observer_bound", "observer", "q2", 1),
         ("observer_bound", "observer", "q1", 2), ("observer_bound", "observer", "q2", 3)]
#: Groups of columns that a bound must leave as they are up to the failing row.
PHYSICAL = ("measured", "true_state", "estimate", "torque", "end_effector")

_FREE: dict[str, RunResult] = {}


def _settings(move: str, **bounds: float) -> Any:
    return make_settings({"scenario": "joint", "duration": DURATION, "frozen_check": False,
                          **MOVES[move], **OFF, **bounds})


def free_run(move: str) -> RunResult:
    """The run of ``move`` with every bound off (computed once)."""
    if move not in _FREE:
        res = run(_settings(move))
        assert res.ok, res.message
        _FREE[move] = res
    return _FREE[move]


def channels(res: RunResult, bound: str) -> tuple[tuple[str, ...], np.ndarray]:
    """Names and values (n_channels, rows) [rad] of what ``bound`` is compared with."""
    d, lay = res.signals(), res.layout
    if bound == "elastic_bound":
        names: tuple[str, ...] = lay.gauge_names
        v = [np.abs(d[f"true_{g}"]) for g in names]
    elif bound == "joint_error_bound":
        names = ("q1", "q2")
        v = [np.abs(d[f"{q}D"] - d[f"true_{q}"]) for q in names]
    else:
        names = lay.output_names
        v = [np.abs(d[f"est_{n}"] - d[f"meas_{n}"]) for n in names]
    return names, np.vstack(v)


def leading_sample(v: np.ndarray, c: int) -> tuple[int, float]:
    """The sample k where channel ``c`` leads every earlier value of ``v`` (n, rows) by the
    largest ratio, and the bound halfway between (requires a lead of :data:`LEAD`)."""
    best = (0.0, -1, math.nan)
    for k in range(1, v.shape[1]):
        before = max(float(v[c, :k].max()), float(np.delete(v[:, :k + 1], c, axis=0).max()))
        ratio = v[c, k] / before if before > 0 else math.inf
        if ratio > best[0]:
            best = (ratio, k, 0.5 * (v[c, k] + before))
    assert best[0] >= LEAD, f"channel {c} never leads by {LEAD}x (best {best[0]:.3g})"
    return best[1], best[2]


def _physical(res: RunResult, rows: int) -> np.ndarray:
    """The first ``rows`` rows of the :data:`PHYSICAL` columns of ``res``."""
    groups = column_groups(res.layout)
    return res.data[:rows, [res.columns.index(c) for g in PHYSICAL for c in groups[g]]]


@pytest.mark.parametrize(("bound", "kind", "move", "c"), CASES,
                         ids=[f"{b}-{m}-ch{c}" for b, _, m, c in CASES])
def test_each_channel_of_a_stop_check_stops_the_run(bound: str, kind: str, move: str,
                                                    c: int) -> None:
    free = free_run(move)
    names, v = channels(free, bound)
    k, b = leading_sample(v, c)
    res = run(_settings(move, **{bound: b}))
    t = free.signals()["t"][k]
    assert res.status == "failed" and res.failure == kind, (res.status, res.message)
    assert f"at t = {t:.3f} s" in res.message, res.message
    assert res.data.shape[0] == k + 1  # the failing sample is recorded
    assert np.array_equal(_physical(res, k + 1), _physical(free, k + 1), equal_nan=True)
    if bound == "elastic_bound":  # both gauges, with their values at k
        g1, g2 = names
        assert f"|{g1}|, |{g2}| = {v[0, k]:.3g}, {v[1, k]:.3g} rad > elastic_bound" in \
            res.message, res.message
    elif bound == "joint_error_bound":
        assert f"joint error |q{c + 1}D - q{c + 1}| = {v[c, k]:.3g} rad >" in res.message, \
            res.message
    else:
        assert f"|y - y_hat| = {v[c, k]:.3g} rad on {names[c]} >" in res.message, res.message
    # negative control: nothing in the whole run exceeds the bound
    ok = run(_settings(move, **{bound: 1.01 * float(v.max())}))
    assert ok.ok, ok.message
    assert ok.data.shape[0] == free.data.shape[0]


def test_solver_failures_stop_the_run_only_when_consecutive(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """Fallbacks injected into the controller facade: one step short of the limit in a row, then
    a good step, over and over, and the run completes; from step 5 on without a break, the run
    stops at the limit's step (5 + MAX_SOLVER_FAILURES - 1)."""
    import pycontroller

    real_step = pycontroller.Controller.step
    fails: dict[str, Any] = {"when": None, "k": -1}

    def step(self: Any, y: Any, ref: Any, tau_prev: Any) -> Any:
        fails["k"] += 1
        tau, info = real_step(self, y, ref, tau_prev)
        if fails["when"](fails["k"]):
            info.status, info.ok = "fallback:injected", False
        return tau, info

    monkeypatch.setattr(pycontroller.Controller, "step", step)
    n = MAX_SOLVER_FAILURES
    fails.update(when=lambda k: k % n != n - 1, k=-1)
    res = run(_settings("q1"))
    assert res.ok, res.message
    mpc_ok = res.signals()["mpc_ok"]
    assert int(np.sum(mpc_ok == 0)) == sum(k % n != n - 1 for k in range(mpc_ok.size))
    fails.update(when=lambda k: k >= 5, k=-1)
    res = run(_settings("q1"))
    k_stop = 5 + n - 1
    assert res.failure == "solver" and f"{n} steps in a row" in res.message, res.message
    assert f"at t = {k_stop * 1e-3:.3f} s" in res.message
    assert res.data.shape[0] == k_stop + 1
