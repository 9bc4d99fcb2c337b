"""Benchmark of the FlexibleFiveBar FMU: real-time factor, cost per doStep, accuracy vs speed.

``python -m fmu_build.bench [--fmu dist/FlexibleFiveBar.fmu] [--quick] [--no-loop]``
(``make bench``). Runs the impulse test (1 s in 1 ms doSteps, one instance, this process's core)
for the default integrator settings and a few alternatives, and compares each against the scipy
Radau reference (``fmu_build.reference``). Then the closed-loop tests with the defaults against a
tight reference run, interleaved (``fmu_build.closed_loop``).
"""

from __future__ import annotations

import argparse
import os
import pathlib
import shutil
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from fmu_build import interface as fv
from fmu_build.numerics import one_blas_thread
from fmu_build.reference import BAR, cached_reference, compare, impulse_torque

ROOT = pathlib.Path(__file__).resolve().parent.parent
DEFAULT_FMU = ROOT / "dist" / "FlexibleFiveBar.fmu"


@dataclass
class Run:
    """Result of one FMU run on the communication grid."""

    t: np.ndarray
    q: np.ndarray  # (n+1, 2)
    u1: np.ndarray
    utip: np.ndarray
    C: np.ndarray  # (n+1, 2)
    seconds: float  # wall time of the doStep loop (setReal + doStep + getReal)
    n_steps: int


class FmuRunner:
    """Loads an FMU once (fmpy low-level API) and runs the impulse test with given settings."""

    def __init__(self, fmu: pathlib.Path | str = DEFAULT_FMU) -> None:
        from fmpy import extract, read_model_description

        self.fmu = pathlib.Path(fmu)
        self.md = read_model_description(str(self.fmu))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.unzipdir = extract(str(self.fmu))
        self.n_u = sum(1 for v in self.md.modelVariables if v.name.startswith("u["))

    def close(self) -> None:
        """Remove the extracted FMU."""
        shutil.rmtree(self.unzipdir, ignore_errors=True)

    def slave(self, name: str = "inst") -> Any:
        """A new FMU2Slave instance (not yet instantiated)."""
        from fmpy.fmi2 import FMU2Slave

        return FMU2Slave(guid=self.md.guid, unzipDirectory=self.unzipdir,
                         modelIdentifier=self.md.coSimulation.modelIdentifier,
                         instanceName=name)

    def run(self, method: int = fv.DEFAULT_METHOD, hmax: float = fv.DEFAULT_HMAX,
            jac_interval: int = fv.DEFAULT_JAC_INTERVAL,
            restart_levels: int = fv.DEFAULT_RESTART_LEVELS, tol: float = fv.DEFAULT_TOL,
            formulation: int = 0, error_norm: int = fv.DEFAULT_ERROR_NORM,
            t_end: float = 1.0, dt: float = 1e-3,
            torque: Callable[[float], tuple[float, float]] = impulse_torque) -> Run:
        """Run 0..t_end in doSteps of dt with the torques ``torque(t)`` held over each step."""
        vr = self.vr
        s = self.slave()
        s.instantiate(loggingOn=False)
        try:
            # tol = 0 in SETTINGS: fixed substeps (integrator_error_control = 0)
            s.setInteger([vr["integrator_method"], vr["jacobian_interval"], vr["formulation"],
                          vr["integrator_restart_levels"], vr["integrator_error_control"],
                          vr["integrator_error_norm"]],
                         [method, jac_interval, formulation, restart_levels, int(tol > 0.0),
                          error_norm])
            s.setReal([vr["integrator_hmax"]], [hmax])
            if tol > 0.0:
                s.setReal([vr["integrator_tol"]], [tol])
            s.setupExperiment(startTime=0.0)
            s.enterInitializationMode()
            s.exitInitializationMode()
            n = int(round(t_end / dt))
            out = np.empty((n + 1, 6))
            ovr = [vr[k] for k in ("q1", "q2", "u1", f"u{self.n_u}", "xC", "yC")]
            ivr = [vr["tau1"], vr["tau2"]]
            out[0] = s.getReal(ovr)
            t0 = time.perf_counter()
            for k in range(n):
                t = k * dt
                s.setReal(ivr, list(torque(t)))
                s.doStep(t, dt)
                out[k + 1] = s.getReal(ovr)
            secs = time.perf_counter() - t0
            s.terminate()
        finally:
            s.freeInstance()
        return Run(np.arange(n + 1) * dt, out[:, 0:2], out[:, 2], out[:, 3], out[:, 4:6],
                   secs, n)


#: Settings compared by the benchmark: (label, method, hmax, jacobian_interval,
#: restart_levels, tol, error_norm); tol = 0 stands for fixed substeps
#: (integrator_error_control = 0); error_norm only matters with error control.
Setting = tuple[str, int, float, int, int, float, int]
SETTINGS: tuple[Setting, ...] = (
    ("ROS34PW2 h=1ms J/step", 0, 1e-3, 1, 0, 0.0, 0),
    ("ROS34PW2 h=0.25ms J/step", 0, 2.5e-4, 1, 0, 0.0, 0),
    ("ROS34PW2 h=0.25ms J/5steps", 0, 2.5e-4, 5, 0, 0.0, 0),
    ("ROS34PW2 h=62.5us J/step", 0, 6.25e-5, 1, 0, 0.0, 0),
    ("SHAMP4 h=0.1ms J/sub", 1, 1e-4, 0, 0, 0.0, 0),
    ("RODAS4 h=0.5ms J/step", 2, 5e-4, 1, 0, 0.0, 0),
    ("RODAS4 h=1/7ms J/sub", 2, 1e-3 / 7, 0, 0, 0.0, 0),
    ("RODAS4-DAE h=1/7ms J/sub", 4, 1e-3 / 7, 0, 0, 0.0, 0),
    ("RODAS5P h=1ms J/sub", 3, 1e-3, 0, 0, 0.0, 0),
    ("RODAS5P h=0.5ms J/sub", 3, 5e-4, 0, 0, 0.0, 0),
    ("RODAS5P h=0.25ms J/sub", 3, 2.5e-4, 0, 0, 0.0, 0),
    ("RODAS5P h=0.2ms J/step", 3, 2e-4, 1, 0, 0.0, 0),
    ("RODAS5P h=0.2ms J/sub", 3, 2e-4, 0, 0, 0.0, 0),
    ("RODAS5P-DAE h=0.2ms J/sub", 5, 2e-4, 0, 0, 0.0, 0),
    ("RODAS5P-DAE h=0.2ms +R2", 5, 2e-4, 0, 2, 0.0, 0),
    ("RODAS5P-DAE h=0.25ms +R2", 5, 2.5e-4, 0, 2, 0.0, 0),
    ("RODAS5P-DAE h=1/3ms +R2", 5, 1e-3 / 3, 0, 2, 0.0, 0),
    ("RODAS5P-DAE tol=1e-7 raw", 5, 1e-3, 0, 2, 1e-7, 0),
    ("RODAS5P-DAE tol=2e-8 raw", 5, 1e-3, 0, 2, 2e-8, 0),
    ("RODAS5P-DAE tol=1e-8 raw", 5, 1e-3, 0, 2, 1e-8, 0),
    ("RODAS5P-DAE tol=1e-9 raw", 5, 1e-3, 0, 2, 1e-9, 0),
    ("RODAS5P-DAE tol=1e-7 filt", 5, 1e-3, 0, 2, 1e-7, 1),
    ("RODAS5P-DAE tol=2e-8 filt", 5, 1e-3, 0, 2, 2e-8, 1),
    ("RODAS5P-DAE tol=1e-9 filt", 5, 1e-3, 0, 2, 1e-9, 1),
    ("RODAS5P tol=2e-8 raw", 3, 1e-3, 0, 2, 2e-8, 0),
    ("RODAS5P h=0.125ms J/sub", 3, 1.25e-4, 0, 0, 0.0, 0),
)


def c_harness_timing(settings: list[Setting], model: str = "FlexibleFiveBar") -> list[str]:
    """Cost of the FMU alone: the C master fmu_build/harness/linux/ffb_harness.c linked with the
    objects of the last build (no Python in the loop). Returns its report lines."""
    import subprocess

    import fmpy

    from fmu_build.package.build import C_DIR, HARNESS_DIR, find_compiler, linked_objects

    gen_dir = ROOT / "build" / "gen" / model
    objs = [str(p) for p in linked_objects(model, "linux64", ROOT / "build")]
    if not objs:
        return [f"(no linux64 objects of {model} built: run python -m fmu_build first)"]
    exe = ROOT / "build" / "bench" / "ffb_harness"
    exe.parent.mkdir(parents=True, exist_ok=True)
    fmi = pathlib.Path(fmpy.__file__).parent / "c-code"
    subprocess.run([find_compiler(), "-std=c99", "-O2", "-D_POSIX_C_SOURCE=199309L",
                    "-I", str(gen_dir), "-I", str(C_DIR), "-I", str(fmi),
                    str(HARNESS_DIR / "linux" / "ffb_harness.c"), *objs, "-lm", "-o", str(exe)],
                   check=True, capture_output=True)
    lines = []
    for label, method, hmax, jac, lev, tol, norm in settings:
        res = subprocess.run([str(exe), "bench", str(method), repr(hmax), str(jac), str(lev),
                              repr(tol), "5", str(norm)],
                             capture_output=True, text=True, check=True)
        lines.append(f"{label:<26s} {res.stdout.strip()}")
    return lines


def _fmt_row(label: str, run: Run, err: dict[str, float]) -> str:
    us = run.seconds / run.n_steps * 1e6
    rtf = (run.t[-1] - run.t[0]) / run.seconds
    ok = all(err[k] <= BAR[k] for k in BAR)
    return (f"{label:<26s} {us:8.1f} {rtf:8.1f} {err['dq']:10.2e} {100 * err['du1_rel']:8.3f} "
            f"{100 * err['dutip_rel']:8.3f} {1e6 * err['dC']:8.3f}  {'meets bar' if ok else '-'}")


@one_blas_thread()
def main(argv: list[str] | None = None) -> int:
    """Print the real-time factor, us per doStep, and accuracy vs speed for several settings."""
    ap = argparse.ArgumentParser(prog="python -m fmu_build.bench", description=__doc__)
    ap.add_argument("--fmu", type=pathlib.Path, default=DEFAULT_FMU)
    ap.add_argument("--repeat", type=int, default=3, help="runs per setting (best time kept)")
    ap.add_argument("--quick", action="store_true",
                    help="default setting only; one pair of closed-loop runs per test")
    ap.add_argument("--no-loop", action="store_true", help="skip the closed-loop comparison")
    args = ap.parse_args(argv)
    if not args.fmu.exists():
        print(f"error: {args.fmu} not found; build it with python -m fmu_build")
        return 1
    runner = FmuRunner(args.fmu)
    try:
        print("reference: scipy solve_ivp Radau rtol 1e-10 (cached under build/reference)")
        ref = cached_reference()
        print(f"  (computed in {ref.seconds:.1f} s)")
        print("impulse test: tau1 = 0.5 N.m on 0-10 ms, tau2 = -0.5 N.m on 20-30 ms, "
              "1 s in 1 ms doSteps, one core")
        print(f"accuracy bar: |dq| <= {BAR['dq']:.0e} rad, |du1|,|du_tip| <= "
              f"{100 * BAR['du1_rel']:.0f} % of peak, |dC| <= {1e6 * BAR['dC']:.0f} um\n")
        hdr = (f"{'setting':<26s} {'us/step':>8s} {'RTF':>8s} {'max|dq|':>10s} {'du1 %':>8s} "
               f"{'dutip %':>8s} {'dC um':>8s}")
        print(hdr)
        print("-" * len(hdr))
        settings = list(SETTINGS)
        norm = fv.ERROR_NORMS[fv.DEFAULT_ERROR_NORM][0].lower()[:4]
        default: Setting = (f"DEFAULT ({fv.METHODS[fv.DEFAULT_METHOD][0]} tol={fv.DEFAULT_TOL:g} "
                            f"{norm})", fv.DEFAULT_METHOD, fv.DEFAULT_HMAX,
                            fv.DEFAULT_JAC_INTERVAL, fv.DEFAULT_RESTART_LEVELS, fv.DEFAULT_TOL,
                            fv.DEFAULT_ERROR_NORM)
        settings = [default] if args.quick else [default, *settings]
        for label, method, hmax, jac, lev, tol, enorm in settings:
            best: Run | None = None
            for _ in range(max(1, args.repeat)):
                r = runner.run(method=method, hmax=hmax, jac_interval=jac, restart_levels=lev,
                               tol=tol, error_norm=enorm)
                if best is None or r.seconds < best.seconds:
                    best = r
            assert best is not None
            err = compare(ref, best.q, best.u1, best.utip, best.C)
            print(_fmt_row(label, best, err), flush=True)
        print("\nRTF = simulated time / wall time of the master loop (setReal, doStep, getReal "
              "of 6 outputs per step, through fmpy/ctypes).")
        print("\nThe FMU alone (C master, no Python; best of 5 runs of 1 s in 1 ms steps):")
        for line in c_harness_timing(settings):
            print("  " + line)
        try:
            load = pathlib.Path("/proc/loadavg").read_text().split()[:3]
            print(f"\nload average during the benchmark: {' '.join(load)} "
                  f"(on {os.cpu_count()} cores; other work on the machine slows every number)")
        except OSError:
            pass
    finally:
        runner.close()
    if not args.no_loop:
        from fmu_build.closed_loop import report

        print()
        comparisons = report(repeat=1 if args.quick else 3, fmu=str(args.fmu))
        if not all(c.agrees for c in comparisons):
            return 1
    return 0


if __name__ == "__main__":
    with tempfile.TemporaryDirectory():
        raise SystemExit(main())
