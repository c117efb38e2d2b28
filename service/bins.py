"""The fixed bins of the per-session histograms the rollups keep (lower bounds; the last bin is
open). Frame times have their own layout, the API's contract: `contracts.frame_histogram`.

- average FPS of a session: 2 FPS wide up to 128 (medians and p10 at most 1 FPS off around the 30
  and 60 targets), 16 FPS wide up to 256;
- battery drain, %/h: 4 %/h wide up to 100 (a phone gaming at full load drains 20-40 %/h), then
  25 %/h wide; ingest refuses more than `max_drain_pct_per_h` anyway.
"""

from __future__ import annotations

import bisect

from contracts.frame_histogram import BUCKETS as FRAME_BUCKETS

FPS_EDGES: tuple[float, ...] = tuple(float(x) for x in [*range(0, 128, 2), *range(128, 257, 16)])
DRAIN_EDGES: tuple[float, ...] = tuple(float(x) for x in [*range(0, 100, 4), 100, 125, 150, 175, 200])

FRAME_COLUMNS = tuple(f"ft_{i:02d}" for i in range(FRAME_BUCKETS))
FPS_COLUMNS = tuple(f"fps_{i:02d}" for i in range(len(FPS_EDGES)))
DRAIN_COLUMNS = tuple(f"dr_{i:02d}" for i in range(len(DRAIN_EDGES)))


def bin_of(edges: tuple[float, ...], x: float) -> int:
    return max(bisect.bisect_right(edges, x) - 1, 0)


def quantile(edges: tuple[float, ...], counts: list[int] | tuple[int, ...], q: float) -> float | None:
    """The `q` quantile of values binned by `edges`, linear inside a bin (the open last bin: its
    lower bound); None when empty."""
    total = sum(counts)
    if total <= 0:
        return None
    rank = q * total
    cum = 0.0
    for i, c in enumerate(counts):
        if c and cum + c >= rank:
            if i + 1 >= len(edges):
                return edges[i]
            lo, hi = edges[i], edges[i + 1]
            return lo + (hi - lo) * max(rank - cum, 0.0) / c
        cum += c
    return edges[-1]
