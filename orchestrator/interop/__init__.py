"""Interoperability: building the FMUs (`fmu_build`), SSP export and import (`ssp`), and the
cross-check against an independent FMI master (`crosscheck`)."""
