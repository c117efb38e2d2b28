"""Device simulator: the calibrated GPU cost model, thermal and battery physics, the adaptive
governors, and the runs (`fidelity simulate`, `fidelity fleet`, `fidelity calibrate`)."""
