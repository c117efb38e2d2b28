"""The `fidelity` console script: one command, a subcommand per job."""
