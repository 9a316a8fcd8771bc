"""System identification of the PAM joints (issue 7, models.md part E).

Modules: `prbs` (excitation), `data` (records, deviations, segments, checks),
`arx` (LS-ARX, output-error ARX), `genetic` (seed 000 modified GA),
`neural` (NNARX / NNOE / NNARMAX, seed 002), `compare` (fit all, score on the
validation half), `report` (identification.json, plots, STR-PP parameters),
`friction` (muscle friction of the spring-gear arm for the PD + FF cascade, from sensor data).
"""
