"""Compile the generated and runtime C and package the FMU (linux64, optional win64)."""
