"""Display scale factors: a value in SI units times the factor is the value in the named unit
(``1e-3 rad * MRAD == 1.0`` mrad). Tables, plots and summaries read them from here."""

#: rad -> mrad
MRAD = 1e3
#: rad -> µrad
URAD = 1e6
#: m -> mm
MM = 1e3
#: s -> µs
US = 1e6
