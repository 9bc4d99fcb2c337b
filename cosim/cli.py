"""Command line: ``python -m cosim run SCENARIO [--set key=value ...] [--config f.toml]
[--out DIR]``, ``python -m cosim demo [--out results]``, ``python -m cosim settings``."""

from __future__ import annotations

import argparse
import sys
import textwrap
import time

from cosim.settings import (
    SCENARIOS,
    SettingsError,
    field_help,
    load_toml,
    make_settings,
    parse_assignments,
)


def _settings_table() -> str:
    rows = []
    for name, default, help_ in field_help():
        wrapped = textwrap.wrap(help_, 60) or [""]
        rows.append(f"  {name:<20s} {default:<24s} {wrapped[0]}")
        rows += [" " * 48 + w for w in wrapped[1:]]
    return "\n".join(rows)


def _epilog() -> str:
    sc = "\n".join(f"  {k:<10s} {v}" for k, v in SCENARIOS.items())
    return (f"scenarios:\n{sc}\n\nsettings (--set key=value; defaults: the paper's Table IV "
            f"tuning, MATLAB weight convention):\n{_settings_table()}\n\n"
            "examples:\n  python -m cosim run joint --set lookahead=false\n"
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
    r.add_argument("--config", help="TOML file of settings (applied before --set)")
    r.add_argument("--out", default="results", help="output directory (default: results)")
    r.add_argument("--name", help="file name stem (default: the scenario)")
    r.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    r.add_argument("--cache", metavar="DIR", default=None,
                   help="serve the run from, and store it into, the run cache DIR (e.g. "
                        "build/run-cache); default: always run, store nothing")
    d = sub.add_parser("demo", help="run joint (with and without lookahead) and cartesian")
    d.add_argument("--out", default="results")
    sub.add_parser("settings", help="list the settings and their defaults")
    from cosim.studies.cli import add_parsers as _study_parsers  # study, report (issue 6)

    _study_parsers(sub)
    return ap


def _settings_from(scenario: str, sets: list[str], config: str | None):
    values = {}
    if config:
        values.update(load_toml(config))
    values.update(parse_assignments(sets))
    if "scenario" in values and values["scenario"] != scenario:
        raise SettingsError(f"scenario given twice: {scenario!r} and {values['scenario']!r}")
    values["scenario"] = scenario
    return make_settings(values)


def cmd_run(args: argparse.Namespace) -> int:
    """``run``: validate, run (through the runner), write files, print the summary; 0 ok, 2 run
    failed."""
    from cosim.outputs import summary_text, write_run
    from cosim.runner import run_one

    s = _settings_from(args.scenario, args.sets, args.config)
    res, cached = run_one(s, args.cache, progress=not args.quiet)
    files = write_run(res, args.out, args.name, plots=not args.no_plots)
    print(summary_text(res))
    if cached:
        print(f"   (from the run cache {args.cache}: the timing figures are those of the run "
              "that was stored)")
    print(f"   files: {', '.join(str(p) for p in files.values())}")
    if not res.ok:
        print(f"RUN FAILED ({res.failure}): {res.message}; the record up to that point was "
              "written out", file=sys.stderr)
        return 2
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    """``demo``: joint with/without lookahead and cartesian into ``--out``."""
    import pathlib

    from cosim.outputs import summary_text, write_run
    from cosim.plots import plot_lookahead
    from cosim.runner import run_one

    t0 = time.perf_counter()
    out = pathlib.Path(args.out)
    runs = [("joint", {"scenario": "joint"}), ("joint_nolookahead",
                                               {"scenario": "joint", "lookahead": False}),
            ("cartesian", {"scenario": "cartesian"})]
    settings = [(n, make_settings(v)) for n, v in runs]  # all validated before any run
    results = {}
    worst = 0
    for name, s in settings:
        res, _ = run_one(s, progress=True)
        write_run(res, out, name)
        results[name] = res
        print(summary_text(res))
        if not res.ok:
            worst = 2
    p = plot_lookahead(results["joint"], results["joint_nolookahead"],
                       out / "joint_lookahead_comparison.png")
    print(f"files in {out}/ (lookahead comparison: {p.name}); demo wall time "
          f"{time.perf_counter() - t0:.1f} s")
    return worst


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the process exit code (1 for bad settings, before any run)."""
    args = parser().parse_args(argv)
    try:
        if args.cmd == "settings":
            print(_settings_table())
            return 0
        if args.cmd == "run":
            return cmd_run(args)
        if args.cmd in ("study", "report"):
            from cosim.studies.cli import main as _study_main

            return _study_main(args)
        return cmd_demo(args)
    except SettingsError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
