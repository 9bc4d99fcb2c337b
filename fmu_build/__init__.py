"""Plant model of the flexible five-bar (ERLS-FEM), its C generation and FMU packaging.

One symbolic definition (CasADi SX, :mod:`fmu_build.model.symbolic`) feeds the numeric
Python API (:mod:`fmu_build.model.plant`), the generated C of the FMU
(:mod:`fmu_build.generate.c_code`) and the Modelica model.
"""
