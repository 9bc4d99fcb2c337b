"""The plant model: parameters, mesh, beam elements, kinematics, the symbolic equations of
motion (one CasADi definition) and their numeric evaluation."""
