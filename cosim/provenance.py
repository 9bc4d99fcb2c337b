"""What shaped a run: its preset and every setting that differs from the paper's configuration
(the defaults of :class:`cosim.settings.Settings`).

Derived from the settings alone (:func:`provenance`), so nothing is added to them: the settings
hash and the cache keys stay what they are. A preset is recognised by its values
(:data:`cosim.presets.PRESETS`): it is named when the settings hold every value it sets (with
``--set`` overriding one of them, the preset is not named, and all the differing settings are
still listed). The run's summary, every plot's title and the run's JSON take it from here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from cosim.presets import PRESETS
from cosim.settings import FIELDS, Settings, applies_to

#: Settings that do not change a run's numbers (the FMU file is keyed by its content; pacing
#: against the wall clock): listed apart from those that shaped the result.
EXECUTION: tuple[str, ...] = ("fmu", "realtime")

#: What each scenario's loop is, in words.
LOOPS: dict[str, str] = {
    "observer": "open loop (prescribed impulse torques; the observer runs, no MPC)",
    "joint": "closed loop (observer + MPC)",
    "cartesian": "closed loop (observer + MPC)",
}


def applies(name: str, scenario: str) -> bool:
    """True if setting ``name`` can change the result of a ``scenario`` run (the scenarios its
    field declares, :func:`cosim.settings.applies_to`; never the :data:`EXECUTION` settings)."""
    if name in EXECUTION or name == "scenario":
        return False
    return scenario in applies_to(name)


def format_value(v: Any) -> str:
    """A setting's value as ``--set`` takes it: ``true``/``false``, ``inf``, ``%g`` numbers."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "inf" if v == math.inf else f"{v:g}"
    return str(v)


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, bool) or isinstance(b, bool):
        return a is b
    if isinstance(a, int | float) and isinstance(b, int | float):
        return float(a) == float(b)
    return a == b


def recognise_preset(s: Settings) -> str | None:
    """The preset whose every value ``s`` holds (the one with the most values if several
    match), or None."""
    found = [(len(p.values), name) for name, p in PRESETS.items()
             if all(_same(getattr(s, k), v) for k, v in p.values.items())]
    return max(found)[1] if found else None


@dataclass(frozen=True)
class Provenance:
    """What shaped a run (:func:`provenance`).

    Attributes:
        scenario: the run's scenario.
        preset: the recognised preset (:func:`recognise_preset`), or None.
        changed: setting -> value of every setting that differs from the defaults and applies
            to the scenario (:func:`applies`), in the settings' order.
        from_preset: the names in ``changed`` that the preset sets.
        unused: setting -> value of the differing settings the scenario does not use.
        execution: setting -> value of the differing :data:`EXECUTION` settings.
    """

    scenario: str
    preset: str | None
    changed: dict[str, Any] = field(default_factory=dict)
    from_preset: tuple[str, ...] = ()
    unused: dict[str, Any] = field(default_factory=dict)
    execution: dict[str, Any] = field(default_factory=dict)

    @property
    def paper(self) -> bool:
        """True if the result is shaped by the paper's configuration alone."""
        return not self.changed

    def parts(self, detail: bool = True) -> list[str]:
        """The description in phrases: the loop, the preset with its settings, the other
        differing settings (``key=value``); with ``detail``, also the names of the differing
        settings the scenario ignores and the differing :data:`EXECUTION` settings."""
        def kv(names: Any) -> str:
            return ", ".join(f"{k}={format_value(self.changed[k])}" for k in names)

        out = [f"{self.scenario}: {LOOPS.get(self.scenario, '')}".rstrip(": ")]
        own = [k for k in self.changed if k in self.from_preset]
        other = [k for k in self.changed if k not in self.from_preset]
        if self.preset is not None:
            out.append(f"preset {self.preset}" + (f" ({kv(own)})" if own else ""))
        if self.paper:
            out.append("the paper's configuration" + (
                " in every setting this scenario uses" if self.unused else
                " (every setting at its default)"))
        elif other:
            out.append(("other settings that differ from the paper's: " if self.preset else
                        "settings that differ from the paper's: ") + kv(other))
        if detail and self.unused:
            out.append(f"ignored (not used by the {self.scenario} scenario): "
                       + ", ".join(self.unused))
        if detail and self.execution:
            out.append("not shaping the numbers: " + ", ".join(
                f"{k}={format_value(v)}" for k, v in self.execution.items()))
        return out

    def text(self, detail: bool = True) -> str:
        """:meth:`parts` joined with ``"; "`` (wrap it to the width of the output)."""
        return "; ".join(self.parts(detail))

    def to_json(self) -> dict[str, Any]:
        """The record for the run's JSON (values as in its ``settings``: inf as a string)."""
        def plain(d: dict[str, Any]) -> dict[str, Any]:
            return {k: format_value(v) if isinstance(v, float) and not math.isfinite(v) else v
                    for k, v in d.items()}

        return {"preset": self.preset, "paper_configuration": self.paper,
                "differs_from_paper": plain(self.changed), "set_by_preset": list(self.from_preset),
                "not_used_by_scenario": plain(self.unused), "not_shaping": plain(self.execution)}


def provenance(s: Settings) -> Provenance:
    """What shaped a run of ``s``: the preset and the settings that differ from the defaults."""
    base = Settings()
    preset = recognise_preset(s)
    preset_keys = set(PRESETS[preset].values) if preset else set()
    changed: dict[str, Any] = {}
    unused: dict[str, Any] = {}
    execution: dict[str, Any] = {}
    for name in FIELDS:
        v = getattr(s, name)
        if name == "scenario" or _same(v, getattr(base, name)):
            continue
        if name in EXECUTION:
            execution[name] = v
        elif applies(name, s.scenario):
            changed[name] = v
        else:
            unused[name] = v
    return Provenance(s.scenario, preset, changed,
                      tuple(k for k in changed if k in preset_keys), unused, execution)
