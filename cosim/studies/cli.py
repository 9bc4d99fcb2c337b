"""``python -m cosim study NAME`` and ``python -m cosim report`` (wired into ``cosim.cli``).

Both run their batch on Dask (``--scheduler ADDRESS`` or ``$FFB_DASK_SCHEDULER``: an existing
cluster; default: a local cluster, see ``cosim.cluster``) and write under ``build/`` unless
``--docs`` asks for the committed report: ``build/studies/`` (full size) or
``build/study-reduced/`` (``--reduced``) hold ``results.md`` and ``figures/``; ``--docs`` writes
``docs/results.md`` and ``docs/figures/`` instead (full size only).
"""

from __future__ import annotations

import argparse
import pathlib
import sys

from cosim.settings import ROOT, SettingsError
from cosim.studies import STUDIES
from cosim.studies.common import PAIRING_KEYS

#: Where studies write by default (full size, reduced size).
BUILD_DIRS = {"full": ROOT / "build" / "studies", "reduced": ROOT / "build" / "study-reduced"}


def add_parsers(sub: argparse._SubParsersAction) -> None:
    """Add the ``study`` and ``report`` subcommands to the cosim CLI's subparsers."""
    st = sub.add_parser(
        "study", help="run one study of the paper (cached, parallel), print its Markdown "
                      "section, draw its figure",
        description="Run the co-simulations of one study of the paper on a Dask cluster "
                    "(through the run cache), print its Markdown section (title, table, the "
                    "paper's and our reading) on stdout and draw its figure into --fig-dir "
                    "(default build/studies/figures/). It writes no results.md: `report` "
                    "does.")
    st.add_argument("name", choices=list(STUDIES), metavar="NAME",
                    help="the study: " + ", ".join(STUDIES))
    _common(st)
    st.add_argument("--fig-dir", default=None, help="figure directory (default "
                                                    "build/studies/figures; "
                                                    "build/study-reduced/figures if --reduced;"
                                                    " docs/figures with --docs)")
    rp = sub.add_parser("report", help="run every study and write results.md with its figures "
                                       "(under build/studies/; --docs: docs/results.md)")
    _common(rp)
    rp.add_argument("--out", default=None, help="Markdown file (default "
                                                "build/studies/results.md; build/study-reduced/"
                                                " if --reduced; docs/results.md with --docs)")
    rp.add_argument("--fig-dir", default=None, help="figure directory (default: figures/ "
                                                    "next to the Markdown file)")


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--reduced", action="store_true", help="few points per study (tests)")
    p.add_argument("--docs", action="store_true", help="write into the committed docs/ "
                                                       "(docs/results.md, docs/figures/)")
    p.add_argument("--jobs", type=int, default=None,
                   help="worker processes of the local Dask cluster (default: cores)")
    p.add_argument("--scheduler", metavar="ADDRESS", default=None,
                   help="run on the existing Dask cluster of this scheduler (e.g. "
                        "tcp://10.0.0.5:8786; default: $FFB_DASK_SCHEDULER, else a local "
                        "cluster of --jobs worker processes)")
    p.add_argument("--cache", default=None, help="cache dir (default build/run-cache)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="plant/model pairing for every run ("
                        f"{', '.join(PAIRING_KEYS)}; not with --docs)")


def output_paths(args: argparse.Namespace) -> tuple[pathlib.Path, pathlib.Path]:
    """``(results.md path, figure directory)`` for the ``study``/``report`` arguments.

    Raises:
        SettingsError: ``--docs`` with ``--reduced``, or ``--jobs`` < 1.
    """
    from cosim.studies import report

    docs = getattr(args, "docs", False)  # (a Namespace built by hand may lack it)
    if docs and args.reduced:
        raise SettingsError("--docs writes the committed report: not with --reduced")
    if args.jobs is not None and args.jobs < 1:
        raise SettingsError(f"--jobs must be >= 1, got {args.jobs}")
    base = report.DOCS if docs else BUILD_DIRS["reduced" if args.reduced else "full"]
    md = pathlib.Path(args.out) if getattr(args, "out", None) is not None else \
        base / "results.md"
    fig_dir = pathlib.Path(args.fig_dir) if getattr(args, "fig_dir", None) is not None else (
        report.FIG_DIR if docs else md.parent / "figures")
    return md, fig_dir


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
    from cosim.cluster import check_reachable, scheduler_address, use_scheduler

    try:
        with use_scheduler(getattr(args, "scheduler", None)):
            address = scheduler_address()
            if address:  # at once: nothing is prepared for a cluster that is not there
                check_reachable(address)
            return _run(args)
    except KeyboardInterrupt:
        from cosim.cluster import close_interrupted

        try:
            close_interrupted()
        except KeyboardInterrupt:  # a second Ctrl-C: the exit hooks finish the job
            pass
        cache = args.cache or "build/run-cache"
        print(f"interrupted: the runs completed so far are stored in {cache}; the same "
              "command goes on from there", file=sys.stderr)
        return EXIT_INTERRUPTED


#: Exit status of an interrupted ``study``/``report`` (SIGINT), as for ``run``.
EXIT_INTERRUPTED = 130


def _check_paths(args: argparse.Namespace, md: pathlib.Path, fig_dir: pathlib.Path
                 ) -> pathlib.Path | None:
    """Refuse (``OutputError``, one line) a cache, figure directory or (``report``) Markdown
    file that cannot be written, before any run; the cache directory (None: the default)."""
    from cosim.outputs import check_dir, check_out_file

    cache = None if args.cache is None else check_dir(args.cache, "--cache")
    given = getattr(args, "fig_dir", None)  # (as given: pathlib reads '' as '.')
    check_dir(fig_dir if given is None else given, "--fig-dir")
    if args.cmd == "report":
        check_out_file(md if args.out is None else args.out, "--out")
    return cache


def _run(args: argparse.Namespace) -> int:
    """``main`` within the cluster chosen by ``--scheduler``."""
    from cosim.settings import SettingsError, parse_assignments
    from cosim.studies import report

    size = "reduced" if args.reduced else "full"
    md, fig_dir = output_paths(args)
    pairing = parse_assignments(getattr(args, "set", None) or [])
    if pairing and getattr(args, "docs", False):
        raise SettingsError("--docs writes the committed report of the paper's pairing: not "
                            "with --set")
    cache = _check_paths(args, md, fig_dir)
    fig_dir.mkdir(parents=True, exist_ok=True)
    progress = not args.quiet and sys.stderr.isatty()  # a bar in a log file is noise
    if args.cmd == "study":
        res, recs, stats = report.run_study(args.name, size, fig_dir, cache, args.jobs,
                                            progress, pairing)
        print(f"# {res.title}\n\n{res.table}\n\nPaper: {res.paper}\n\nOurs: {res.ours}\n")
        print(f"figure: {res.figure}; {stats.computed} runs computed, {stats.cached} cached, "
              f"{stats.wall:.1f} s")
        return _report_errors(stats.errors)
    out = report.run_report(size, md, fig_dir, cache, args.jobs, progress, pairing)
    st = out["stats"]
    print(f"{md} written; {st.computed} runs computed, {st.cached} cached; wall "
          f"{out['wall']:.1f} s")
    return _report_errors(st.errors)
