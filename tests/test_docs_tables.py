"""The layout and module tables of the docs name what the tree holds (derived from the tree)."""

from __future__ import annotations

import pathlib
import subprocess

ROOT = pathlib.Path(__file__).resolve().parents[1]


def _table(text: str, header: str) -> str:
    """The Markdown table that starts with the line ``header`` (up to the first non-row)."""
    lines = text.splitlines()
    start = lines.index(header)
    rows = []
    for line in lines[start:]:
        if not line.startswith("|"):
            break
        rows.append(line)
    return "\n".join(rows)


def _tracked_dirs() -> set[str]:
    """Tracked directories at the top level and one level below ``fmu_build`` and ``docs``."""
    files = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True,
                           check=True).stdout.split()
    out = set()
    for f in files:
        parts = f.split("/")
        if len(parts) > 1:
            out.add(parts[0] + "/")
        if len(parts) > 2 and parts[0] in ("fmu_build", "docs"):
            out.add(parts[1] + "/")
    return out - {"figures/"}  # (docs/figures/: the report's, named with it)


def test_every_pycontroller_module_is_in_the_controller_module_table() -> None:
    table = _table((ROOT / "docs" / "controller.md").read_text(), "| module | content |")
    modules = sorted(p.name for p in (ROOT / "pycontroller").glob("*.py")
                     if p.name != "__init__.py")
    assert len(modules) > 10
    missing = [m for m in modules if f"`{m}`" not in table]
    assert not missing, f"pycontroller modules missing from docs/controller.md: {missing}"


def test_every_tracked_directory_is_in_the_readme_layout_table() -> None:
    table = _table((ROOT / "README.md").read_text(), "| path | what |")
    dirs = _tracked_dirs()
    assert {".ci/", "fmu_build/", "harness/", "examples/"} <= dirs
    missing = sorted(d for d in dirs if d not in table)
    assert not missing, f"directories missing from the README's layout table: {missing}"
