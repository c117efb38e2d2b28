"""The client side of the service: code that runs where the game runs and talks to the service
only over HTTP. A studio can read and copy it.

The library (what a game links; alone, with httpx only, as the `fidelity-client` distribution of
`clients/python/`, the live governor adding numpy and pydantic):
- `settings_client`: `SettingsClient`, the settings at every game start (ETag and an on-disk
  cache, a minimum fetch interval, timeouts, exponential back-off with jitter, the offline
  fallback to the last known or the bundled settings, a deadline for the whole fetch, the install
  id and its arm of a staged rollout);
- `analytics_queue`: `AnalyticsQueue`, session reports on disk before upload, uploaded in batches,
  each stored exactly once (the session id is the key);
- `frame_clock`: `FrameClock`, each frame's work timed and the frame cap applied by sleeping;
- `live_governor`: `LiveGovernor`, the simulator's governor classes (`talk`, `fidelity`) driven by
  those real frame times, one Observation per control tick as the simulator's engine builds it;
  `tier_costs`: the tier cost ladder the game ships as data (`data/tier_costs.json`), so the
  adapter needs `governors` and not the simulator's cost model;
- `session_recorder`: `SessionRecorder`, what the game measured in a session (frame intervals,
  thermal and battery readings) turned into the report, the served values and the device taken
  from the settings and their client;
- `session_report`, `battery`, `state_dir`: the report's fields, the battery (or none), where the
  client's files live and how they are written (atomically).

Programs on top of it:
- `play` (+ `play_plot`): `fidelity play`, the arena renderer run as a game with all of the above;
- `fleet`: the simulated fleet as real HTTP clients (`fidelity fleet --server URL`, the demo);
- `cli`: both subcommands.

It imports no module of `service/`: the HTTP API is its only contract with the server (the docs'
Client protocol page says it in words any engine's port can follow).
"""

from client.analytics_queue import AnalyticsQueue, FlushResult
from client.session_recorder import SessionRecorder
from client.settings_client import Settings, SettingsClient

__all__ = ["AnalyticsQueue", "FlushResult", "SessionRecorder", "Settings", "SettingsClient"]
