"""Files of a run: CSV of every signal (time first), JSON (settings, versions, figures of merit,
status), and the one-screen text summary."""

from __future__ import annotations

import json
import math
import pathlib
from typing import Any

import numpy as np

from cosim.recorder import column_groups
from cosim.result import RunResult
from cosim.settings import to_dict


def _jsonable(v: Any) -> Any:
    if isinstance(v, dict):
        return {k: _jsonable(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_jsonable(x) for x in v]
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, float | np.floating):
        f = float(v)
        return f if math.isfinite(f) else str(f)
    return v


def write_csv(res: RunResult, path: pathlib.Path) -> None:
    """Every recorded signal, one row per sample, ``t`` first; NaN where not defined."""
    np.savetxt(path, res.data, delimiter=",", header=",".join(res.columns), comments="",
               fmt="%.10g")


def write_json(res: RunResult, path: pathlib.Path, files: list[str]) -> None:
    """Settings, versions, figures of merit, status and the column groups."""
    doc = {
        "scenario": res.settings.scenario,
        "status": res.status,
        "failure": res.failure,
        "message": res.message,
        "settings": to_dict(res.settings),
        "settings_hash": res.meta.get("settings_hash"),
        "figures_of_merit": res.merit,
        "meta": {k: v for k, v in res.meta.items() if k not in ("settings",)},
        "columns": res.columns,
        "column_groups": column_groups(res.layout),
        "units": {"angles": "rad", "rates": "rad/s", "lengths": "m", "torques": "N m",
                  "times": "s"},
        "files": files,
    }
    path.write_text(json.dumps(_jsonable(doc), indent=1))


def write_run(res: RunResult, out_dir: str | pathlib.Path, name: str | None = None,
              plots: bool = True) -> dict[str, pathlib.Path]:
    """Write ``<name>.csv``, ``<name>.json`` and the PNG plots into ``out_dir``.

    Returns:
        kind -> path of every file written.
    """
    out = pathlib.Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    name = name or res.settings.scenario
    files: dict[str, pathlib.Path] = {"csv": out / f"{name}.csv", "json": out / f"{name}.json"}
    write_csv(res, files["csv"])
    if plots and res.data.shape[0] > 1:
        from cosim.plots import plot_run

        for kind, p in plot_run(res, out, name).items():
            files[kind] = p
    write_json(res, files["json"], [p.name for p in files.values()])
    return files


def read_csv(path: str | pathlib.Path) -> dict[str, np.ndarray]:
    """Read a run's CSV back: column name -> array."""
    p = pathlib.Path(path)
    with p.open() as fh:
        header = fh.readline().strip().split(",")
    data = np.loadtxt(p, delimiter=",", skiprows=1, ndmin=2)
    return {c: data[:, i] for i, c in enumerate(header)}


def _fmt(v: Any, scale: float = 1.0, unit: str = "", prec: int = 3) -> str:
    if isinstance(v, int | float) and math.isfinite(v):
        return f"{v * scale:.{prec}f} {unit}".rstrip()
    return "-"


def summary_text(res: RunResult) -> str:
    """One-screen summary: outcome, tracking, end effector, vibration, latency, speed."""
    m, s, meta = res.merit, res.settings, res.meta
    lines = [f"== {s.scenario}  [{res.status}]  {res.message}"]
    lines.append(f"   Hp={s.Hp} Hc={s.Hc} weights {s.weight_convention} lookahead={s.lookahead} "
                 f"schedule={s.schedule} plant E x{s.plant_E_scale:g} m x{s.plant_m_scale:g}"
                 f" torque noise={f'PSD {s.torque_psd:g}' if s.torque_noise else 'off'}")
    if s.scenario == "cartesian":
        lines[-1] += f" T={s.T:g} s order={s.order}"
    if s.scenario != "observer":
        lines.append(f"   k1 = {_fmt(m.get('k1'), 1e3, 'mrad')}   k2 = "
                     f"{_fmt(m.get('k2'), 1e3, 'mrad')}  (window {s.k2_start:g}-{s.k2_end:g} s)"
                     f"   max|e_q1| {_fmt(m.get('q1_error_max'), 1e3, 'mrad')}  max|e_q2| "
                     f"{_fmt(m.get('q2_error_max'), 1e3, 'mrad')}")
        lines.append(f"   end effector: max ||C - C_D|| = {_fmt(m.get('ee_error_max'), 1e3, 'mm')}"
                     f" (at {_fmt(m.get('ee_error_t_max'), 1, 's')})  rms "
                     f"{_fmt(m.get('ee_error_rms'), 1e3, 'mm')}  path error max "
                     f"{_fmt(m.get('path_error_max'), 1e3, 'mm')}")
        lines.append(f"   torque peaks: {_fmt(m.get('peak_tau1'), 1, 'N m')}, "
                     f"{_fmt(m.get('peak_tau2'), 1, 'N m')}")
    lines.append(f"   vibration: peak |u1| {_fmt(m.get('peak_u1'), 1e3, 'mrad')}  peak |u18| "
                 f"{_fmt(m.get('peak_u18'), 1e3, 'mrad')}  residual rms after "
                 f"{meta.get('motion_end', 0):g} s: u1 "
                 f"{_fmt(m.get('residual_rms_u1'), 1e3, 'mrad', 4)}"
                 f"  u18 {_fmt(m.get('residual_rms_u18'), 1e3, 'mrad', 4)}")
    lines.append(f"   observer: max|q1-q1^| {_fmt(m.get('est_q1_error_max'), 1e6, 'urad', 2)}"
                 f"  max|q2-q2^| {_fmt(m.get('est_q2_error_max'), 1e6, 'urad', 2)}  u8 error "
                 f"{_fmt(m.get('est_u8_error_rel'), 100, '%', 2)} of its peak; worst u_i "
                 f"{_fmt(m.get('est_u_error_rel_worst'), 100, '%', 2)}; first 0.1 s: u8 "
                 f"{_fmt(m.get('est_u8_error_rel_early'), 100, '%', 2)}, q "
                 f"{_fmt(m.get('est_q_error_max_early'), 1e6, 'urad', 2)}")
    lines.append(f"   controller latency: median {_fmt(m.get('latency_median'), 1e6, 'us', 1)}"
                 f"  p99.9 {_fmt(m.get('latency_p999'), 1e6, 'us', 1)}  max "
                 f"{_fmt(m.get('latency_max'), 1e6, 'us', 1)}  steps over Ts: "
                 f"{m.get('latency_over_Ts', '-')}; CPU time median "
                 f"{_fmt(m.get('latency_cpu_median'), 1e6, 'us', 1)} p99.9 "
                 f"{_fmt(m.get('latency_cpu_p999'), 1e6, 'us', 1)}")
    rt = (f"   loop: {meta.get('simulated_seconds', 0):.3f} s simulated in "
          f"{meta.get('loop_seconds', 0):.3f} s wall = real-time factor "
          f"{_fmt(meta.get('real_time_factor'), 1, 'x', 2)}; FMU doStep median "
          f"{_fmt(meta.get('fmu_step_median'), 1e6, 'us', 1)}")
    if s.realtime:
        rt += f"; paced at 1/Ts, deadline misses {meta.get('deadline_misses')}"
    lines.append(rt)
    rho = meta.get("frozen_rho_end")
    if isinstance(rho, float):
        where = ("home" if s.design_dq1_deg == s.design_dq2_deg == 0 else
                 f"home + ({s.design_dq1_deg:g}, {s.design_dq2_deg:g}) deg")
        lines.append(f"   frozen loop (design at {where}"
                     f", plant at the final set-point): spectral radius {rho:.6f}"
                     f"{'  > 1: UNSTABLE' if rho > 1 else ''}")
    if s.schedule != "fixed":
        lines.append(f"   schedule {s.schedule}: {len(meta.get('design_poses', []))} designs, "
                     f"{meta.get('design_swaps')} swaps")
    return "\n".join(lines)
