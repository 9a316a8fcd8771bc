"""FMU and SSP files as files: safe to unpack (`archive`), what they declare."""
