"""Parameter sweeps and Monte Carlo studies of a scenario, run on Dask distributed.

`spec` says what runs (grid axes, random draws, study files), `worker` what a Dask worker
does for one run, `driver` submits, records and aggregates, `figures` draws the results.
"""
