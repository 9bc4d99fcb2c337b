"""PNG plots of a run, showing what the paper's figures show (matplotlib, Agg backend)."""

from __future__ import annotations

import pathlib

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from cosim.result import RunResult  # noqa: E402

DEG = 180.0 / np.pi


def _save(fig: plt.Figure, path: pathlib.Path) -> pathlib.Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _title(res: RunResult) -> str:
    s = res.settings
    t = (f"{s.scenario}: Hp={s.Hp}, Hc={s.Hc}, {s.weight_convention} weights, "
         f"lookahead {'on' if s.lookahead else 'off'}, schedule {s.schedule}")
    if res.status != "ok":
        t += f"\nFAILED: {res.message}"
    return t


def plot_observer(res: RunResult, out: pathlib.Path, name: str) -> dict[str, pathlib.Path]:
    """Fig. 2 (torques) and Figs. 3-5 (true vs estimated q1, q2, u8; and the errors)."""
    d = res.signals()
    t = d["t"]
    files = {}
    fig, ax = plt.subplots(figsize=(7, 3))
    ax.step(t * 1e3, d["tau1"], where="post", label="tau1")
    ax.step(t * 1e3, d["tau2"], where="post", label="tau2")
    ax.set_xlim(0, 60)
    ax.set(xlabel="t [ms]", ylabel="torque [N m]", title="Impulsive torques (paper Fig. 2)")
    ax.legend()
    ax.grid(alpha=0.3)
    files["png_torques"] = _save(fig, out / f"{name}_torques.png")
    fig, axs = plt.subplots(3, 2, figsize=(11, 8), sharex=True)
    units = res.meta.get("fmu", {}).get("dof_units") or []
    u8_unit = "mrad" if len(units) >= 8 and units[7] == "rad" else "mm"
    for i, (col, label, scale, unit) in enumerate((("q1", "q1", DEG, "deg"),
                                                   ("q2", "q2", DEG, "deg"),
                                                   ("u8", "u8", 1e3, u8_unit))):
        tr, es = d[f"true_{col}"], d[f"est_{col}"]
        axs[i, 0].plot(t, tr * scale, label="true (FMU)")
        axs[i, 0].plot(t, es * scale, "--", label="estimated")
        axs[i, 0].set_ylabel(f"{label} [{unit}]")
        axs[i, 0].legend(fontsize=8)
        axs[i, 0].grid(alpha=0.3)
        axs[i, 1].plot(t, (tr - es) * scale * (1e3 if unit == "deg" else 1.0), color="C3")
        axs[i, 1].set_ylabel(f"{label} error [{'mdeg' if unit == 'deg' else unit}]")
        axs[i, 1].grid(alpha=0.3)
    axs[2, 0].set_xlabel("t [s]")
    axs[2, 1].set_xlabel("t [s]")
    fig.suptitle("Observer: true vs estimated (paper Figs. 3-5)\n" + _title(res), fontsize=9)
    files["png_states"] = _save(fig, out / f"{name}_states.png")
    # "the likeness holds also for all the other nodal displacements" (paper 3.2): every u_i
    early = t <= 0.1 + 1e-9
    rel_all, rel_early = [], []
    n_u = sum(1 for c in d if c.startswith("true_u") and c[6:].isdigit())
    for i in range(1, n_u + 1):
        tr, es = d[f"true_u{i}"], d[f"est_u{i}"]
        rel_all.append(np.max(np.abs(tr - es)) / max(np.max(np.abs(tr)), 1e-30))
        rel_early.append(np.max(np.abs(tr - es)[early]) / max(np.max(np.abs(tr[early])), 1e-30))
    fig, ax = plt.subplots(figsize=(9, 3.5))
    x = np.arange(1, n_u + 1)
    ax.bar(x - 0.2, np.array(rel_early) * 100, width=0.4, label="first 0.1 s")
    ax.bar(x + 0.2, np.array(rel_all) * 100, width=0.4, label=f"whole run ({t[-1]:.1f} s)")
    ax.set_xticks(x)
    ax.set(xlabel="elastic DOF i (numbering: docs/model.md)",
           ylabel="max |u_i - u_i^| / max |u_i| [%]",
           title="Observer error of every nodal displacement, relative to its peak")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, axis="y")
    files["png_all_dofs"] = _save(fig, out / f"{name}_all_dofs.png")
    return files


def _mark_motion_end(ax: plt.Axes, res: RunResult) -> None:
    me = res.meta.get("motion_end")
    if me is not None:
        ax.axvline(me, color="k", lw=0.6, ls=":")


def plot_joint(res: RunResult, out: pathlib.Path, name: str) -> dict[str, pathlib.Path]:
    """Fig. 8 (q vs q_D; u1, u18) and Fig. 9 (torques)."""
    d = res.signals()
    t = d["t"]
    files = {}
    fig, axs = plt.subplots(2, 2, figsize=(11, 7), sharex=True)
    for j, q in enumerate(("q1", "q2")):
        axs[0, j].plot(t, d[f"{q}D"] * DEG, "k--", label=f"{q}D")
        axs[0, j].plot(t, d[f"true_{q}"] * DEG, label=q)
        axs[0, j].set_ylabel(f"{q} [deg]")
        axs[0, j].legend(fontsize=8)
        axs[0, j].grid(alpha=0.3)
        axs[1, j].plot(t, (d[f"{q}D"] - d[f"true_{q}"]) * 1e3, color="C3")
        axs[1, j].set_ylabel(f"{q}D - {q} [mrad]")
        axs[1, j].set_xlabel("t [s]")
        axs[1, j].grid(alpha=0.3)
        _mark_motion_end(axs[1, j], res)
    fig.suptitle("Joint-space tracking (paper Fig. 8a, 10)\n" + _title(res), fontsize=9)
    files["png_positions"] = _save(fig, out / f"{name}_positions.png")
    files["png_deformation"] = _plot_deformation(res, out, name, "paper Fig. 8b")
    fig, ax = plt.subplots(figsize=(8, 3.5))
    ax.plot(t, d["tau1"], label="tau1")
    ax.plot(t, d["tau2"], label="tau2")
    ax.set(xlabel="t [s]", ylabel="torque [N m]", title="Motor torques (paper Fig. 9)")
    ax.legend()
    ax.grid(alpha=0.3)
    files["png_torques"] = _save(fig, out / f"{name}_torques.png")
    return files


def _plot_deformation(res: RunResult, out: pathlib.Path, name: str, ref: str) -> pathlib.Path:
    d = res.signals()
    t = d["t"]
    fig, axs = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    for i, u in enumerate(("u1", "u18")):
        axs[i].plot(t, d[f"true_{u}"] * 1e3, label=f"{u} (FMU)")
        axs[i].plot(t, d[f"est_{u}"] * 1e3, "--", lw=0.8, label=f"{u} estimated")
        axs[i].set_ylabel(f"{u} [mrad]")
        axs[i].legend(fontsize=8)
        axs[i].grid(alpha=0.3)
        _mark_motion_end(axs[i], res)
    axs[1].set_xlabel("t [s]")
    fig.suptitle(f"Strain-gauge rotations u1, u18 ({ref})\n" + _title(res), fontsize=9)
    return _save(fig, out / f"{name}_deformation.png")


def plot_cartesian(res: RunResult, out: pathlib.Path, name: str) -> dict[str, pathlib.Path]:
    """Fig. 17 (path), 18 (joint pos/vel/acc), 20 (u1, u18), 21 (end-effector error)."""
    d = res.signals()
    t = d["t"]
    files = {}
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(d["xCD"] * 1e3, d["yCD"] * 1e3, "k--", label="desired C_D")
    ax.plot(d["xC"] * 1e3, d["yC"] * 1e3, label="C (FMU, elastic)")
    try:
        from fmu_build.model.kinematics import joint_positions

        for k in (0, len(t) // 2, len(t) - 1):
            jp = joint_positions(np.array([d["true_q1"][k], d["true_q2"][k]]))
            pts = np.array([jp["A"], jp["B"], jp["C"], jp["D"], jp["E"]]) * 1e3
            ax.plot(pts[:, 0], pts[:, 1], "o-", color="0.6", lw=1, ms=3)
    except Exception:  # a failed run may end at an unassemblable pose
        pass
    ax.set_aspect("equal")
    ax.set(xlabel="x [mm]", ylabel="y [mm]", title="End-effector path (paper Fig. 17)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    files["png_path"] = _save(fig, out / f"{name}_path.png")
    fig, axs = plt.subplots(3, 2, figsize=(11, 8), sharex=True)
    qd_true = {q: d[f"true_qd{j + 1}"] for j, q in enumerate(("q1", "q2"))}
    for j, q in enumerate(("q1", "q2")):
        acc = np.gradient(qd_true[q], t) if t.size > 2 else np.zeros_like(t)
        rows = ((d[f"{q}D"] * DEG, d[f"true_{q}"] * DEG, "deg"),
                (d[f"qd{j + 1}D"] * DEG, qd_true[q] * DEG, "deg/s"),
                (d[f"qdd{j + 1}D"] * DEG, acc * DEG, "deg/s^2"))
        for i, (ref, act, unit) in enumerate(rows):
            axs[i, j].plot(t, ref, "k--", label="planned")
            axs[i, j].plot(t, act, lw=0.9, label="actual")
            axs[i, j].set_ylabel(f"{['', 'd/dt ', 'd2/dt2 '][i]}{q} [{unit}]")
            axs[i, j].grid(alpha=0.3)
        axs[0, j].legend(fontsize=8)
        axs[2, j].set_xlabel("t [s]")
    fig.suptitle("Planned and actual joint motion (paper Fig. 18, 24)\n" + _title(res),
                 fontsize=9)
    files["png_joints"] = _save(fig, out / f"{name}_joints.png")
    files["png_deformation"] = _plot_deformation(res, out, name, "paper Fig. 20")
    fig, ax = plt.subplots(figsize=(8, 3.5))
    ax.plot(t, d["ee_error"] * 1e3, label="||C - C_D|| (tracking)")
    ax.plot(t, d["path_error"] * 1e3, label="distance to the segment (path)")
    ax.axhline(0.6, color="k", ls=":", lw=0.8, label="paper: 0.6 mm")
    _mark_motion_end(ax, res)
    ax.set(xlabel="t [s]", ylabel="error [mm]",
           title=f"End-effector error, T = {res.settings.T:g} s, order {res.settings.order} "
                 "(paper Fig. 21)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    files["png_ee_error"] = _save(fig, out / f"{name}_ee_error.png")
    return files


def plot_run(res: RunResult, out: pathlib.Path, name: str) -> dict[str, pathlib.Path]:
    """The plots of ``res``'s scenario; returns kind -> path."""
    sc = res.settings.scenario
    if sc == "observer":
        return plot_observer(res, out, name)
    if sc == "joint":
        return plot_joint(res, out, name)
    return plot_cartesian(res, out, name)


def plot_lookahead(with_la: RunResult, without: RunResult, path: pathlib.Path) -> pathlib.Path:
    """Fig. 10: q1 and q2 tracking with and without reference lookahead."""
    fig, axs = plt.subplots(2, 2, figsize=(11, 7), sharex=True)
    for j, q in enumerate(("q1", "q2")):
        for res, label, style in ((with_la, "lookahead", "-"), (without, "no lookahead", "-.")):
            d = res.signals()
            axs[0, j].plot(d["t"], d[f"true_{q}"] * DEG, style, label=label)
            axs[1, j].plot(d["t"], (d[f"{q}D"] - d[f"true_{q}"]) * 1e3, style, label=label)
        d = with_la.signals()
        axs[0, j].plot(d["t"], d[f"{q}D"] * DEG, "k--", lw=0.8, label=f"{q}D")
        axs[0, j].set_ylabel(f"{q} [deg]")
        axs[1, j].set_ylabel(f"{q}D - {q} [mrad]")
        axs[1, j].set_xlabel("t [s]")
        for a in axs[:, j]:
            a.grid(alpha=0.3)
            a.legend(fontsize=8)
    fig.suptitle("Reference tracking with and without lookahead (paper Fig. 10)", fontsize=10)
    return _save(fig, path)
