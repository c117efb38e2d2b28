"""Device simulator: the calibrated GPU cost model (fitted over review measurements and aggregator
medians), thermal and battery physics, the adaptive governors, player-weighted fleets, and the runs
(`fidelity simulate`, `fidelity fleet [--weights]`, `fidelity calibrate`, `fidelity predict`)."""
