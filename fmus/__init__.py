"""FMU sources: physics/control cores (no FMI) and thin pythonfmu wrappers."""
