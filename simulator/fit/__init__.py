"""`fidelity workload fit`: a game's cost from frame rates measured on a few phones.

The game is modelled as a base workload's measured tier ladder (the arena, by default) with its
roofline limits scaled by four factors (ALU, texture, DRAM traffic, CPU-side frame time), fitted by
regularised, censored least squares to measured FPS: frame-capped results are bounds, sustained
results are compared with the simulator's thermally settled clocks. `model` holds the
parameterisation, `measurements` the input rows, `trajectory` the thermal side, `solve` the fit,
leave-one-GPU-out and bootstrap, `fleet` the per-profile predictions and recommended tiers,
`report` / `plot` what the command prints and draws.
"""
