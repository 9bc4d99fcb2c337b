"""Generators that turn the model and the interface description into code and documents:
the FMU's C, the Modelica model and the documentation figures."""
