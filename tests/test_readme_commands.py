"""The commands of README.md and docs/ work as written.

Every line of a ```sh or ```bash block of README.md and docs/*.md is a command (a trailing
``\\`` continues it, ``#`` starts a comment). Each runs in a fresh bash in the repository root,
after the README's activation line and with the test's own virtual environment taken off PATH
(as a new shell after ``make demo``), and must exit 0. The README's ```python blocks run the
same way (``python -`` reading the block).

The rule for what is not run in full (stated at the end of the README) — commands that take
minutes: ``make`` targets, ``python -m cosim study|report|demo``, ``python -m cosim run``
without a ``--set duration=`` of at most 0.1 s, ``python -m fmu_build`` with ``--elements``,
``python -m fmu_build.model.convergence`` and the benchmarks (``cosim.bench``,
``fmu_build.bench``). Those are still checked cheaply: a make target
with ``make -n`` (it exists and its prerequisites resolve), a Python command line with
``--help`` on its module and subcommand (it exists and parses). The README's run against a
refined plant is also checked by its pairing's frozen loop (stable, and unstable with the
paper's design model, as the README says).
"""

from __future__ import annotations

import os
import pathlib
import re
import shlex
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parent.parent
ACTIVATE = ". .venv/bin/activate"
SHELL_LANGS = ("sh", "bash")
SHORT_RUN_S = 0.1
_FENCE = re.compile(r"^```(\w*)[^\n]*\n(.*?)^```", re.M | re.S)


def fenced_blocks(text: str) -> list[tuple[str, str]]:
    """(language, body) of every fenced code block of a Markdown text."""
    return [(m.group(1), m.group(2)) for m in _FENCE.finditer(text)]


def shell_commands(body: str) -> list[str]:
    """The commands of a shell block: continuation lines joined, comments and blanks dropped."""
    cmds, cur = [], ""
    for line in body.splitlines():
        cur += line
        if cur.endswith("\\"):
            cur = cur[:-1] + " "
            continue
        argv = shlex.split(cur, comments=True)
        if argv:
            cmds.append(shlex.join(argv))
        cur = ""
    return cmds


def expensive(cmd: str) -> bool:
    """Whether ``cmd`` falls under the rule of the module docstring (takes minutes)."""
    argv = shlex.split(cmd)
    if argv[0] == "make":
        return True
    if len(argv) < 3 or argv[0] not in ("python", ".venv/bin/python") or argv[1] != "-m":
        return False
    args = argv[2:]
    if args[0] in ("fmu_build.model.convergence", "cosim.bench", "fmu_build.bench"):
        return True
    if args[0] == "fmu_build":
        return any(a.startswith("--elements") for a in args)
    if args[0] == "cosim" and len(args) > 1:
        if args[1] in ("study", "report", "demo"):
            return True
        if args[1] == "run":
            durations = [float(b.split("=", 1)[1]) for a, b in zip(args, args[1:], strict=False)
                         if a == "--set" and b.startswith("duration=")]
            return not (durations and 0 < durations[-1] <= SHORT_RUN_S)
    return False


def cheap_check(cmd: str) -> str:
    """The cheap stand-in of an expensive command (module docstring)."""
    argv = shlex.split(cmd)
    if argv[0] == "make":
        return shlex.join(["make", "-n", *argv[1:]])
    i = argv.index("-m")
    keep = argv[:i + 2]
    rest = argv[i + 2:]
    if rest and not rest[0].startswith("-"):
        keep.append(rest[0])  # the subcommand
    return shlex.join([*keep, "--help"])


def _documents() -> list[pathlib.Path]:
    return [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]


def _cases() -> list[tuple[str, str, str]]:
    """(document, kind, text): kind "sh" (one command) or "python" (a README block)."""
    out = []
    for doc in _documents():
        rel = doc.relative_to(ROOT).as_posix()
        for lang, body in fenced_blocks(doc.read_text()):
            if lang in SHELL_LANGS:
                out += [(rel, "sh", c) for c in shell_commands(body)]
            elif lang == "python" and doc.name == "README.md":
                out.append((rel, "python", body))
    return out


CASES = _cases()


def _fresh_shell_env() -> dict[str, str]:
    """The environment of a new user's shell: no active virtual environment, and none of the
    CI's switches (CI, FFB_REQUIRE_WIN64 make an optional toolchain required: a user who
    pastes ``--no-win64`` has not asked for that)."""
    venv_bin = str(pathlib.Path(sys.prefix) / "bin")
    env = {k: v for k, v in os.environ.items() if k not in (
        "VIRTUAL_ENV", "PYTHONPATH", "PYTHONHOME", "CI", "FFB_REQUIRE_WIN64")}
    env["PATH"] = os.pathsep.join(p for p in env.get("PATH", "").split(os.pathsep)
                                  if p and p != venv_bin and not p.startswith(str(ROOT)))
    env["MPLBACKEND"] = "Agg"
    return env


def _run(script: str, stdin: str | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run(["bash", "-c", f"set -e\n{ACTIVATE}\n{script}"], cwd=ROOT,
                          input=stdin, capture_output=True, text=True, timeout=900,
                          env=_fresh_shell_env(), check=False)


def test_readme_states_the_activation_once_at_the_top() -> None:
    text = (ROOT / "README.md").read_text()
    shell = [c for lang, b in fenced_blocks(text) if lang in SHELL_LANGS
             for c in shell_commands(b)]
    assert shell.count(ACTIVATE) == 1
    assert shell.index(ACTIVATE) <= 2  # right after make demo / make test
    assert "tests/test_readme_commands.py" in text  # the rule is stated


def test_the_rule_picks_out_exactly_the_slow_commands() -> None:
    slow = ["make demo", "python -m cosim study lookahead", "python -m cosim report",
            "python -m cosim run joint --out results", "python -m fmu_build --elements 4,4,4,4",
            "python -m cosim run joint --set duration=0.5", "python -m fmu_build.model.convergence",
            ".venv/bin/python -m cosim run joint", ".venv/bin/python -m cosim.bench"]
    quick = ["python -m cosim --help", "python -m cosim run joint --set duration=0.05",
             ".venv/bin/python -m cosim --help",
             "python -m fmu_build", ". .venv/bin/activate", "python -m cosim settings"]
    assert all(expensive(c) for c in slow) and not any(expensive(c) for c in quick)
    assert cheap_check("python -m cosim run joint --set x=1") == "python -m cosim run --help"
    assert cheap_check("make demo") == "make -n demo"
    assert len([c for c in CASES if c[0] == "README.md"]) >= 10


@pytest.mark.slow
@pytest.mark.parametrize(("doc", "kind", "text"), CASES,
                         ids=[f"{d}:{t.splitlines()[0][:60]}" for d, _, t in CASES])
def test_command_works_as_written(doc: str, kind: str, text: str) -> None:
    if kind == "python":
        res = _run("python -", stdin=text)
    elif expensive(text):
        res = _run(cheap_check(text))
    else:
        res = _run(text)
    assert res.returncode == 0, (f"{doc}: {text}\nexit {res.returncode}\n{res.stdout[-3000:]}\n"
                                 f"{res.stderr[-3000:]}")


def _readme_refined_runs() -> list[list[str]]:
    """argv after ``python -m cosim`` of the README's runs against another plant mesh."""
    out = []
    for doc, kind, text in CASES:
        argv = shlex.split(text)
        if doc == "README.md" and kind == "sh" and argv[1:4] == ["-m", "cosim", "run"] \
                and any(a.startswith("plant_elements=") for a in argv):
            out.append(argv[3:])
    return out


def test_the_readme_refined_pairing_is_stable_and_the_papers_design_is_not() -> None:
    """The README's refined-plant run builds a plant FMU (minutes), so it is checked by its
    frozen loop instead: designed as the command says, the loop on the refined plant is
    stable at the start and the end of the test (spectral radius <= 1); with the paper's
    design model (the command without ``model_elements``) it is not, as the README says."""
    from cosim import control
    from cosim.cli import parser
    from cosim.scenarios import build
    from cosim.settings import make_settings, parse_assignments

    runs = _readme_refined_runs()
    assert runs, "the README shows a run against a refined plant"
    for argv in runs:
        args = parser().parse_args(argv)
        values = {**parse_assignments(args.sets), "scenario": args.scenario}
        assert values["model_elements"] == values["plant_elements"]
        paper = {k: v for k, v in values.items() if k != "model_elements"}
        for vals, stable in ((values, True), (paper, False)):
            s = make_settings(vals, check_fmu=False)
            sc = build(s)
            rho = [control.frozen_spectral_radius(s, control.design_pose(s), sc.q_D[k])
                   for k in (0, sc.n_steps)]
            assert all(r <= 1.0 for r in rho) == stable and \
                (stable or all(r > 1.0 for r in rho)), (argv, vals, rho)
