"""The formulations of the equations of motion: one module each, found by this registry.

A formulation module defines ``NAME`` (identifier, lower case), ``DESCRIPTION`` (one line) and
``equations(links, ctx)``, which returns the mass matrix, force vector and mechanical energy of
``M zdd = f`` from the per-link kinematics that :mod:`fmu_build.model.symbolic` prepares (see
:class:`fmu_build.model.formulations.base.LinkTerms`). Its id (the value of the FMU's Integer
parameter ``formulation``) is its position in :data:`MODULES`.

Everything that lists formulations takes them from here: the symbolic model and the generated C
functions, the C dispatch and enumeration (``ffb_enums.h``), the XML and Modelica enumerations,
and the co-simulation settings' choices (:func:`names`).

Adding a formulation is one new module plus its name in :data:`MODULES` (or, for a formulation
used only in a test, :func:`registry` with ``extra``).
"""

from __future__ import annotations

import importlib
from types import ModuleType

#: Formulation modules in id order (id 0 is the default).
MODULES: tuple[str, ...] = ("erls", "consistent")


def registry(extra: tuple[ModuleType, ...] = ()) -> tuple[ModuleType, ...]:
    """The formulation modules in id order, followed by ``extra`` ones (tests)."""
    mods = tuple(importlib.import_module(f"{__name__}.{m}") for m in MODULES) + tuple(extra)
    seen: set[str] = set()
    for m in mods:
        for attr in ("NAME", "DESCRIPTION", "equations"):
            if not hasattr(m, attr):
                raise TypeError(f"formulation module {m.__name__} has no {attr}")
        if m.NAME in seen:
            raise ValueError(f"formulation {m.NAME!r} registered twice")
        seen.add(m.NAME)
    return mods


def names() -> tuple[str, ...]:
    """Names of the formulations in id order (``("erls", "consistent")``)."""
    return tuple(m.NAME for m in registry())


def index(name: str) -> int:
    """Id of formulation ``name`` (the FMU's ``formulation`` value)."""
    all_names = names()
    if name not in all_names:
        raise ValueError(f"unknown formulation {name!r}; choose one of {', '.join(all_names)}")
    return all_names.index(name)
