"""``python -m cosim study NAME`` and ``python -m cosim report`` (wired into ``cosim.cli``)."""

from __future__ import annotations

import argparse
import pathlib
import sys

from cosim.studies import STUDIES


def add_parsers(sub: argparse._SubParsersAction) -> None:
    """Add the ``study`` and ``report`` subcommands to the cosim CLI's subparsers."""
    st = sub.add_parser("study", help="run one study of the paper (cached, parallel): "
                                      + ", ".join(STUDIES))
    st.add_argument("name", choices=list(STUDIES))
    _common(st)
    st.add_argument("--fig-dir", default=None, help="figure directory (default docs/figures; "
                                                    "build/study-reduced/figures if --reduced)")
    rp = sub.add_parser("report", help="run every study and write docs/results.md")
    _common(rp)
    rp.add_argument("--out", default=None, help="Markdown file (default docs/results.md; "
                                                "build/study-reduced/ if --reduced)")
    rp.add_argument("--fig-dir", default=None, help="figure directory (default docs/figures; "
                                                    "build/study-reduced/figures if --reduced)")


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--reduced", action="store_true", help="few points per study (tests)")
    p.add_argument("--jobs", type=int, default=None, help="worker processes (default: cores)")
    p.add_argument("--cache", default=None, help="cache dir (default build/run-cache)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


#: Exit status of ``study``/``report`` when a run produced no result (the others are reported).
EXIT_RUN_ERRORS = 3


def _report_errors(errors: list[tuple[str, str]]) -> int:
    """Print the runs without a result to stderr; the exit status."""
    if not errors:
        return 0
    print(f"error: {len(errors)} run(s) produced no result (not cached; their cells say "
          "'error'; run the command again once the cause is fixed):", file=sys.stderr)
    for label, message in errors:
        print(f"  {label}: {message}", file=sys.stderr)
    return EXIT_RUN_ERRORS


def main(args: argparse.Namespace) -> int:
    """Dispatch ``study``/``report``; prints the table (study) or the wall time (report).

    Returns 0, or :data:`EXIT_RUN_ERRORS` if any run errored (the runs are listed)."""
    from cosim.studies import report

    size = "reduced" if args.reduced else "full"
    cache = pathlib.Path(args.cache) if args.cache else None
    # a reduced run must not overwrite the committed report: it goes under build/ by default
    scratch = report.ROOT / "build" / "study-reduced"
    fig_dir = pathlib.Path(args.fig_dir) if args.fig_dir else (
        report.FIG_DIR if size == "full" else scratch / "figures")
    if args.cmd == "study":
        res, recs, stats = report.run_study(args.name, size, fig_dir, cache, args.jobs,
                                            not args.quiet)
        print(f"# {res.title}\n\n{res.table}\n\nPaper: {res.paper}\n\nOurs: {res.ours}\n")
        print(f"figure: {res.figure}; {stats.computed} runs computed, {stats.cached} cached, "
              f"{stats.wall:.1f} s")
        return _report_errors(stats.errors)
    md = pathlib.Path(args.out) if args.out else (
        report.DOCS / "results.md" if size == "full" else scratch / "results.md")
    out = report.run_report(size, md, fig_dir, cache, args.jobs, not args.quiet)
    st = out["stats"]
    print(f"{md} written; {st.computed} runs computed, {st.cached} cached; wall "
          f"{out['wall']:.1f} s")
    return _report_errors(st.errors)
