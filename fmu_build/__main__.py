"""``python -m fmu_build``: build the FMU (see :mod:`fmu_build.package.build`)."""

from fmu_build.package.build import main

raise SystemExit(main())
