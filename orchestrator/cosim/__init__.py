"""Co-simulation: the `Slave` interface and its FMU slave, systems (scenarios), the master,
the recorder, real-time pacing, and the run pipeline (`runner`) with its metrics and plots."""
