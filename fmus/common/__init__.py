"""Shared physics and numerics used by several FMUs (no FMI imports)."""
