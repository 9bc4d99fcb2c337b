"""Co-simulation bench of the flexible five-bar: FMU plant + observer/MPC.

- :mod:`cosim.settings`     one flat, frozen :class:`Settings` object per run; validation, TOML,
  ``--set``, hashing (a run is a pure function of its settings).
- :mod:`cosim.trajectories` time laws (3rd/5th/7th order), joint ramps, straight line, IK.
- :mod:`cosim.scenarios`    ``observer``, ``joint``, ``cartesian`` as sampled references.
- :mod:`cosim.fmu_plant`    the FMU instance (fmpy FMU2Slave), parameters for plant mismatch.
- :mod:`cosim.control`      controller construction and design schedules (fixed / grid / path).
- :mod:`cosim.master`       the loop: read, observe, control, apply, doStep; failures.
- :mod:`cosim.result`       :class:`RunResult`, the outcome of a run (statuses, failure kinds).
- :mod:`cosim.runner`, :mod:`cosim.cache`  single runs, batches and studies through one run
  cache keyed by settings, FMU content and code version.
- :mod:`cosim.cluster`, :mod:`cosim.fmu_transfer`, :mod:`cosim.batch_progress`  the Dask
  cluster of the batches (embedded or external), the FMU files on its workers, the batch's bar.
- :mod:`cosim.merit`        figures of merit (k1, k2, end-effector and path error, vibration,
  latency, observer accuracy).
- :mod:`cosim.outputs`, :mod:`cosim.plots`  CSV, JSON, summary, PNG (atomic, checked records).
- :mod:`cosim.stop`         SIGINT/SIGTERM as a stop request checked once per step.
- :mod:`cosim.cli`          ``python -m cosim run|demo|settings|study|report``; :mod:`cosim.bench`,
  :mod:`cosim.bench_cluster`.
"""

from cosim.master import run
from cosim.result import RunResult
from cosim.settings import Settings, SettingsError, make_settings, settings_hash

__all__ = ["RunResult", "Settings", "SettingsError", "make_settings", "run", "settings_hash"]
