"""What an FMU build reads from the repository (its date and, for ``cosim.plant_fmu``, its
content key come from these), apart from the build code so that a reader need not import it."""

from __future__ import annotations

#: What the FMU is built from, relative to the repository root: without SOURCE_DATE_EPOCH the
#: FMU's date is the time of the last commit that changed one of these.
DATE_INPUTS: tuple[str, ...] = ("fmu_build", "pyproject.toml", "constraints.txt")
