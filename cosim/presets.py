"""Named presets: sets of settings described once, applied with ``--preset NAME``.

A preset is data: a description and the settings it changes. It is applied on top of the
defaults and under a config file and ``--set`` (defaults, preset, ``--config``, ``--set``,
in that order), so anything a preset sets can still be overridden. The defaults stay the
paper's configuration (the reproduction).

``opspace``: the MPC that aims at the end effector (docs/controller.md, "Operational-space
MPC"): the cost weighs the end-effector error ``C - C_D`` over the horizon next to the
deformation, torque and joint terms. Its values come from the tuning procedure of
:mod:`cosim.studies.opspace_tuning` (on the T = 0.8 s line and the joint test only) with the
screen's constraint on the nominal plant only.

``opspace-adaptive``: ``opspace``'s weights over a 60-step horizon with an identifying model
bank (:mod:`pycontroller.model_bank`); the horizon and the bank's settings come from
:mod:`cosim.studies.bank_tuning` (held-out plants and seeds).

``opspace-robust``: the same procedure with the frozen loop stable on the nominal plant and on
every robustness plant (E, m +-20 % together and apart) at the four test poses as the
screen's hard constraint; a design model with 2.6 times the nominal damping and the
deformation feedforward. It trades tracking for that robustness (docs/controller.md).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any


@dataclass(frozen=True)
class Preset:
    """A named set of settings.

    Attributes:
        description: one line for ``--help``.
        values: setting name -> value (checked like any other source of settings).
    """

    description: str
    values: dict[str, Any] = field(default_factory=dict)


#: The ``opspace`` preset's values (``opspace-adaptive`` starts from them).
_OPSPACE: dict[str, Any] = {
    "Hp": 30, "Hc": 10, "w_ee": 9.1e4, "w_dtau": 14.0, "w_tau": 0.065,
    "w_u1": 1400.0, "w_u18": 920.0, "w_q1": 240.0, "w_q2": 410.0,
    "obs_meas_std": 8.9e-4, "tau_max": 2.0, "dtau_max": 0.2}

PRESETS: dict[str, Preset] = {
    "opspace": Preset(
        "MPC aiming at the end effector: C - C_D weighed over the horizon (tuned on the "
        "T = 0.8 s line and the joint test)",
        dict(_OPSPACE),
    ),
    "opspace-adaptive": Preset(
        "opspace's weights over Hp = 60 with an identifying model bank: the design whose "
        "Young's modulus (x 1.05^i, i = -5..5) predicts the measured outputs best is used "
        "(robust to E and m +-20 %)",
        {**_OPSPACE, "Hp": 60, "model_bank": 5, "model_bank_ratio": 1.05,
         "model_bank_memory": 0.05, "model_bank_switch": 1.2},
    ),
    "opspace-robust": Preset(
        "MPC aiming at the end effector whose frozen loop is stable with E and m +-20 % "
        "(together and apart) at every test pose (tuned like opspace, that stability a hard "
        "constraint); tracks less well",
        {"Hp": 30, "Hc": 5, "w_ee": 3.5e4, "w_dtau": 47.0, "w_tau": 0.0026,
         "w_u1": 25000.0, "w_u18": 22000.0, "w_q1": 140.0, "w_q2": 300.0,
         "obs_meas_std": 4.2e-6, "design_damping_scale": 2.6, "deformation_ff": True,
         "tau_max": 2.0, "dtau_max": 0.2},
    ),
}


def preset_values(name: str | None) -> dict[str, Any]:
    """The settings of preset ``name`` (a copy; empty for None).

    Raises:
        cosim.settings.SettingsError: unknown preset.
    """
    if name is None:
        return {}
    if name not in PRESETS:
        from cosim.settings import SettingsError

        raise SettingsError(f"unknown preset {name!r}; known: {', '.join(PRESETS)}")
    return dict(PRESETS[name].values)
