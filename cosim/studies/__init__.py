"""Studies of the paper's sections 5 and 6, and of the scheduled design: parallel, cached
closed-loop runs, each study with a figure and a table, collected into ``results.md`` (under
``build/studies/``; ``docs/results.md`` with ``--docs``).

- runs go through :mod:`cosim.runner` (parallel, with the run cache :mod:`cosim.cache`).
- :mod:`cosim.studies.joint_studies`, :mod:`cosim.studies.cartesian_studies`,
  :mod:`cosim.studies.scheduling`, :mod:`cosim.studies.opspace`,
  :mod:`cosim.studies.realtime`  the studies.
- :mod:`cosim.studies.report`   ``run_study``, ``run_report`` (results.md + figures).

Command line: ``python -m cosim study NAME [--reduced]``, ``python -m cosim report [--docs]``.
"""

from __future__ import annotations

from cosim.studies.cartesian_studies import STUDIES as _CARTESIAN
from cosim.studies.common import Study
from cosim.studies.joint_studies import STUDIES as _JOINT
from cosim.studies.opspace import STUDIES as _OPSPACE
from cosim.studies.realtime import STUDIES as _REALTIME
from cosim.studies.scheduling import STUDIES as _SCHEDULING
from cosim.studies.spillover import STUDIES as _SPILLOVER

#: Every study by name, in report order.
STUDIES: dict[str, Study] = {s.name: s for s in _JOINT + _CARTESIAN + _SCHEDULING + _OPSPACE
                           + _SPILLOVER + _REALTIME}

__all__ = ["STUDIES", "Study"]
