"""SignalSource FMU: reference waveforms as part of the system (so SSP exports are complete)."""
