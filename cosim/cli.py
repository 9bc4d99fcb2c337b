"""Command line: ``python -m cosim run SCENARIO [--set key=value ...] [--config f.toml]
[--out DIR] [--name NAME]``, ``python -m cosim demo [--out results]``, ``python -m cosim settings``,
``python -m cosim study NAME``, ``python -m cosim report`` (both ``[--scheduler ADDRESS]``: the
Dask cluster of their runs; ``run`` and ``demo`` run in this process and start no cluster).

Exit codes: 0 the run(s) completed; 1 a run failed (divergence, FMU error, ...: the partial
record is written); 2 bad input (settings, config file, ``--out``, ``--name``, or another run
writing the same record): nothing ran, nothing was written; 130 interrupted by SIGINT or SIGTERM
(the partial record is written, status ``"interrupted"``).
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import textwrap
import time
from typing import TYPE_CHECKING

from cosim.presets import PRESETS, preset_values
from cosim.settings import (
    SCENARIOS,
    SettingsError,
    check_applies,
    field_help,
    load_toml,
    make_settings,
    not_applying,
    parse_assignments,
)
from fmu_build.numerics import one_blas_thread

if TYPE_CHECKING:
    from cosim.result import RunResult

#: Exit codes (see the module docstring).
EXIT_OK, EXIT_RUN_FAILED, EXIT_BAD_INPUT, EXIT_INTERRUPTED = 0, 1, 2, 130


#: Width of the settings table (``--help``, ``settings``): fits a 100-column terminal.
HELP_WIDTH = 100
#: Column of the defaults in that table; a wider default gets a line of its own.
_DEFAULT_WIDTH = 12


def _settings_table(width: int = HELP_WIDTH) -> str:
    """Name, default and help of every setting, no line wider than ``width`` columns."""
    fields = field_help()
    name_w = max(len(n) for n, _, _ in fields)
    help_col = 2 + name_w + 1 + _DEFAULT_WIDTH + 1
    rows = []
    for name, default, help_ in fields:
        wrapped = textwrap.wrap(help_, width - help_col) or [""]
        if len(default) <= _DEFAULT_WIDTH:
            rows.append(f"  {name:<{name_w}s} {default:<{_DEFAULT_WIDTH}s} {wrapped[0]}".rstrip())
            wrapped = wrapped[1:]
        else:  # (a path): on the name's line, broken where it must be
            parts = textwrap.wrap(default, width - name_w - 3, break_on_hyphens=False)
            rows.append(f"  {name:<{name_w}s} {parts[0]}")
            rows += [" " * (name_w + 3) + w for w in parts[1:]]
        rows += [" " * help_col + w for w in wrapped]
    return "\n".join(rows)


def _entries(items: list[tuple[str, str]], key_w: int = 0, width: int = HELP_WIDTH) -> str:
    """``key  text`` rows, the text wrapped in a column after the widest key (or ``key_w``)."""
    key_w = max([key_w, *(len(k) for k, _ in items)])
    rows = []
    for k, text in items:
        lines = textwrap.wrap(text, width - key_w - 3) or [""]
        rows.append(f"  {k:<{key_w}s} {lines[0]}")
        rows += [" " * (key_w + 3) + w for w in lines[1:]]
    return "\n".join(rows)


def _epilog() -> str:
    sc = _entries(list(SCENARIOS.items()))
    key_w = max(len(k) for k in PRESETS)
    pre = "\n".join(_entries([(k, v.description)], key_w) + "".join(
        f"\n{' ' * (key_w + 5)}{n} = {x}" for n, x in v.values.items())
        for k, v in PRESETS.items())
    return (f"scenarios:\n{sc}\n\npresets (--preset NAME):\n{pre}\n\n"
            "settings (--set key=value; defaults: the paper's Table IV "
            f"tuning, MATLAB weight convention):\n{_settings_table()}\n\n"
            "examples:\n  python -m cosim run joint --set lookahead=false\n"
            "  python -m cosim run cartesian --preset opspace --set T=0.5\n"
            "  python -m cosim run cartesian --set T=0.6 --set order=5 --out results\n"
            "  python -m cosim run joint --set plant_E_scale=0.8 --set plant_m_scale=0.8 "
            "--set torque_noise=true\n  python -m cosim demo --out results")


def parser() -> argparse.ArgumentParser:
    """The argument parser (its --help lists scenarios and settings with defaults)."""
    ap = argparse.ArgumentParser(
        prog="python -m cosim", formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Co-simulation bench: FlexibleFiveBar FMU + observer/MPC at Ts = 1 ms.",
        epilog=_epilog())
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="run one scenario", epilog=_epilog(),
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    r.add_argument("scenario", help="one of: " + ", ".join(SCENARIOS))
    r.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                   help="override a setting (repeatable)")
    r.add_argument("--preset", choices=sorted(PRESETS), default=None,
                   help="named preset applied before --config and --set (see 'presets' "
                        "below)")
    r.add_argument("--config", help="TOML file of settings (applied before --set)")
    r.add_argument("--out", default="results", help="output directory (default: results)")
    r.add_argument("--name", help="file name stem (default: the scenario)")
    r.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    r.add_argument("--cache", metavar="DIR", default=None,
                   help="serve the run from, and store it into, the run cache DIR (e.g. "
                        "build/run-cache); default: always run, store nothing")
    d = sub.add_parser(
        "demo", help="run joint (with and without lookahead) and cartesian; write their records "
                     "and plots into --out",
        description="Run the joint test with and without lookahead and the cartesian test in "
                    "this process, print each run's summary and write into --out joint, "
                    "joint_nolookahead and cartesian (.csv, .json and .png plots each) and "
                    "joint_lookahead_comparison.png.")
    d.add_argument("--out", default="results", help="output directory (default: results)")
    sub.add_parser("settings", help="list the settings and their defaults")
    from cosim.studies.cli import add_parsers as _study_parsers  # study, report

    _study_parsers(sub)
    return ap


def _settings_from(scenario: str, sets: list[str], config: str | None,
                   preset: str | None = None):
    """The run's settings from the preset, the config file and ``--set``, checked.

    A setting given with ``--config`` or ``--set`` that does not apply to ``scenario`` is
    refused; a preset's is left out with a one-line warning (a preset stays usable with
    every scenario). A ``plant_elements`` given with ``--set fmu=FILE`` must be that file's
    mesh, and the file a loadable FMU.
    """
    given: dict = {}
    if config is not None:
        given.update(load_toml(config))
    given.update(parse_assignments(sets))
    if "scenario" in given and given["scenario"] != scenario:
        raise SettingsError(f"scenario given twice: {scenario!r} and {given['scenario']!r}")
    check_applies(scenario, given)
    values = preset_values(preset)
    ignored = not_applying(scenario, values)
    if ignored:
        print(f"warning: preset {preset}: {', '.join(ignored)} "
              f"{'does' if len(ignored) == 1 else 'do'} not apply to the {scenario} "
              "scenario, left at the default", file=sys.stderr)
    values = {k: v for k, v in values.items() if k not in ignored}
    values.update(given)
    values["scenario"] = scenario
    s = make_settings(values)
    from cosim.control import check_schedule_size
    from cosim.plant_fmu import is_default_fmu, resolve

    check_schedule_size(s)  # needs the sampled reference: not part of make_settings
    if not is_default_fmu(s.fmu):  # (the default one: found or built when the run starts)
        resolve(s, mesh_given="plant_elements" in given)
    return s


def _rows(res: RunResult) -> int:
    return int(res.data.shape[0])


def _interrupted_line(res: RunResult, files: dict[str, pathlib.Path] | None) -> str:
    where = (f"partial record ({_rows(res)} rows, status \"interrupted\") in "
             f"{', '.join(str(p) for p in files.values())}" if files else
             "nothing was recorded, no files written")
    return f"{res.message}: {where}"


def _write(res: RunResult, place, name: str, plots: bool) -> dict[str, pathlib.Path] | None:
    """Write the record unless nothing was recorded (an earlier record of ``name`` is then
    kept rather than replaced by an empty one); plots only for a run that was not
    interrupted."""
    from cosim.outputs import write_run

    if _rows(res) == 0:
        return None
    return write_run(res, place.out, name, plots=plots and res.status != "interrupted",
                     reservation=place)


def cmd_run(args: argparse.Namespace) -> int:
    """``run``: validate settings and outputs, run (through the runner), write files, print the
    summary."""
    from cosim.outputs import Reservation, check_dir, check_name, check_out_dir, summary_text
    from cosim.runner import run_one
    from cosim.stop import StopRequest

    check_out_dir(args.out)  # the paths first: nothing is computed for a command refused
    if args.name is not None:
        check_name(args.name)
    if args.cache is not None:
        check_dir(args.cache, "--cache")
    s = _settings_from(args.scenario, args.sets, args.config, args.preset)
    name = s.scenario if args.name is None else args.name
    with Reservation(args.out, [name]) as place, StopRequest().on_signals() as stop:
        res, cached = run_one(s, args.cache, progress=not args.quiet, stop=stop)
        files = _write(res, place, name, not args.no_plots)
    if res.status == "interrupted":
        print(_interrupted_line(res, files), file=sys.stderr)
        return EXIT_INTERRUPTED
    print(summary_text(res))
    if cached:
        print(f"   (from the run cache {args.cache}: the timing figures are those of the run "
              "that was stored)")
    if files:
        print(f"   files: {', '.join(str(p) for p in files.values())}")
    if not res.ok:
        kept = ("the record up to that point was written out" if files else
                "nothing was recorded, no files written")
        print(f"RUN FAILED ({res.failure}): {res.message}; {kept}", file=sys.stderr)
        return EXIT_RUN_FAILED
    return EXIT_OK


def cmd_demo(args: argparse.Namespace) -> int:
    """``demo``: joint with/without lookahead and cartesian into ``--out``."""
    from cosim.outputs import Reservation, summary_text
    from cosim.plots import plot_lookahead
    from cosim.runner import run_one
    from cosim.stop import StopRequest

    t0 = time.perf_counter()
    runs = [("joint", {"scenario": "joint"}), ("joint_nolookahead",
                                               {"scenario": "joint", "lookahead": False}),
            ("cartesian", {"scenario": "cartesian"})]
    settings = [(n, make_settings(v)) for n, v in runs]  # all validated before any run
    results = {}
    worst = EXIT_OK
    comparison = "joint_lookahead_comparison"
    with Reservation(args.out, [n for n, _ in runs] + [comparison]) as place, \
            StopRequest().on_signals() as stop:
        out = place.out
        for name, s in settings:
            res, _ = run_one(s, progress=True, stop=stop)
            files = _write(res, place, name, True)
            if res.status == "interrupted":
                print(_interrupted_line(res, files), file=sys.stderr)
                return EXIT_INTERRUPTED
            results[name] = res
            print(summary_text(res))
            if not res.ok:
                worst = EXIT_RUN_FAILED
        note = "no lookahead comparison: a joint run recorded too little"
        if all(_rows(results[n]) > 1 for n in ("joint", "joint_nolookahead")):
            tmp = _staged_png(out, comparison)
            try:
                plot_lookahead(results["joint"], results["joint_nolookahead"], tmp)
                note = f"lookahead comparison: {tmp.replace(out / f'{comparison}.png').name}"
            finally:
                tmp.unlink(missing_ok=True)
    print(f"files in {out}/ ({note}); demo wall time {time.perf_counter() - t0:.1f} s")
    return worst


def _staged_png(out: pathlib.Path, name: str) -> pathlib.Path:
    """A hidden path in ``out`` to write ``name``.png before renaming it into place."""
    import os

    return out / f".{name}.png.{os.getpid()}.tmp.png"


@one_blas_thread()  # all of a command's numerical work (fmu_build.numerics)
def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the process exit code (see the module docstring)."""
    from cosim.outputs import OutputError

    args = parser().parse_args(argv)
    try:
        if args.cmd == "settings":
            print(_settings_table())
            return EXIT_OK
        if args.cmd == "run":
            return cmd_run(args)
        if args.cmd in ("study", "report"):
            from cosim.studies.cli import main as _study_main

            return _study_main(args)
        return cmd_demo(args)
    except (SettingsError, OutputError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("interrupted: stopped before the record was complete", file=sys.stderr)
        return EXIT_INTERRUPTED
