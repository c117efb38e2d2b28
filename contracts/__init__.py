"""What two rooms agree on and neither owns.

- `workload`: the workload contract between the renderer (which measures a game's quality tiers and
  writes them) and the simulator and service (which cost them): the pydantic schema, validated on
  read *and* on write, and the exported arena file `data/arena_workload.toml`.
- `thermal`: how many thermal samples a session report may carry (the client's recorder and the
  service's plausibility check).
- `cache`: the user cache directory (XDG) where caches that only save time are kept.
- `cli`: the conventions every `fidelity` subcommand group follows: one `UsageError` (one line on
  stderr, exit status 2), `parse_size`, `check_output`, progress bars that show only on a terminal.

This package imports no other package of the project (pydantic, tomli-w and tqdm only), so any room
may import it without pulling in another room.
"""
