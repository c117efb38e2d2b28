"""The client side of the service: code that runs where the game runs and talks to the service
only over HTTP.

- `fleet`: the simulated fleet as real HTTP clients (each install fetches its settings at game
  start, plays a simulated session with a governor starting from them, posts its analytics);
  `fidelity fleet --server URL` and the demo drive it.
- `cli`: the `--server` options of `fidelity fleet`.

It imports no module of `service/`: the HTTP API is its only contract with the server.
"""
