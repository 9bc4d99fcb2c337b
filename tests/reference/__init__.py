"""Independent reference implementations for the flexible five-bar test suite.

These modules are written from the model as docs/model.md states it (geometry, parameters,
DOF numbering, kinematics, element matrices) only, without reading or importing ``fmu_build``;
the test suite compares the main model against them.

Modules
-------
rigid_fivebar
    Rigid five-bar of four uniform slender bars, dependent coordinates with Lagrange
    multipliers (index-1 DAE), forward/inverse kinematics, reduced inertia, energy.
kinematics_closed_form
    Closed-form velocity kinematics (docs/model.md, "Kinematics": A_c, Theta, gamma).
beam_textbook
    Textbook Euler-Bernoulli planar frame element, analytic cantilever frequencies, an FE
    cantilever solver and a planar-frame modal solver for the five-bar at a frozen pose.
"""
