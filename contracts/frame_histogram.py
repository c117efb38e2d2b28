"""The frame-time histogram layout every session report is stored and merged in.

One fixed layout, so that the histograms of millions of sessions add up bucket by bucket (Android
Performance Tuner does the same; its default is 30 buckets over 6.54-60 ms). Ours: 36 buckets whose
lower bounds are `FRAME_TIME_EDGES_MS` (the last bucket is open), 0.5 ms wide around the 60 FPS
budget, 1 ms around 30 FPS, coarser where a frame is simply late. Every on-target boundary of
`contracts.on_target` (8.5, 17 and 34 ms: the 120, 60 and 30 FPS budgets plus 2 %) is an edge, so
the share of slow frames is exact; percentiles (the service interpolates linearly inside a bucket)
are at most one bucket's width off (0.5 ms at 16-17 ms, 1 ms at 32-34 ms).

A report may use another layout only if it *refines* this one: each of its buckets must lie inside
one bucket of ours (every edge of ours inside its range is one of its edges), and it is then
re-binned exactly by adding counts. Any other layout (APT's default included) is refused with the
reason: splitting a bucket's count between two of ours would invent a distribution nobody measured.
All edges are multiples of 0.25 ms, so the simulator's 0.25 ms bins re-bin exactly.
"""

from __future__ import annotations

import bisect
import operator
from collections.abc import Sequence

from contracts.on_target import slow_frame_ms

FRAME_TIME_EDGES_MS: tuple[float, ...] = (
    0.0, 4.0, 6.0, 7.0, 8.0, 8.5, 9.0, 10.0, 11.0, 12.0, 13.0, 14.0, 15.0, 16.0, 16.5, 17.0, 18.0,
    20.0, 22.0, 25.0, 28.0, 30.0, 32.0, 33.0, 34.0, 36.0, 40.0, 45.0, 50.0, 60.0, 70.0, 85.0, 100.0,
    150.0, 250.0, 500.0,
)
BUCKETS = len(FRAME_TIME_EDGES_MS)
_EPS = 1e-6


def _index(edge_ms: float) -> int:
    """The bucket of ours that a frame time of `edge_ms` falls in."""
    return max(bisect.bisect_right(FRAME_TIME_EDGES_MS, edge_ms + _EPS) - 1, 0)


def rebin(edges_ms: Sequence[float], counts: Sequence[int]) -> list[int]:
    """`counts` over buckets with lower bounds `edges_ms` (increasing, last open) in our layout;
    ValueError (with the reason) when the layout does not refine ours."""
    if len(edges_ms) != len(counts):
        raise ValueError("counts must have one entry per edge (bucket lower bounds)")
    if tuple(edges_ms) == FRAME_TIME_EDGES_MS:  # our own layout (nearly every report): as it is
        return [int(n) for n in counts]
    out = [0] * BUCKETS
    for i, (lo, n) in enumerate(zip(edges_ms, counts, strict=True)):
        b = _index(lo)
        hi = edges_ms[i + 1] if i + 1 < len(edges_ms) else float("inf")
        top = FRAME_TIME_EDGES_MS[b + 1] if b + 1 < BUCKETS else float("inf")
        if hi > top + _EPS and n:
            raise ValueError(
                f"frame-time bucket [{lo:g}, {hi:g}) ms spans the service's edge at {top:g} ms; "
                f"use the fixed layout (lower bounds {', '.join(f'{e:g}' for e in FRAME_TIME_EDGES_MS)} ms) "
                "or one that refines it")
        out[b] += int(n)
    return out


def bucket_bounds(i: int) -> tuple[float, float]:
    """Lower and upper bound of bucket `i` (the last one's upper bound is infinite)."""
    hi = FRAME_TIME_EDGES_MS[i + 1] if i + 1 < BUCKETS else float("inf")
    return FRAME_TIME_EDGES_MS[i], hi


def slow_from(target_fps: float) -> int:
    """Index of the first bucket whose frames all miss `target_fps` (its lower bound is the boundary)."""
    return _index(slow_frame_ms(target_fps))


def slow_frames(counts: Sequence[int], target_fps: float) -> int:
    return int(sum(counts[slow_from(target_fps):]))


def mean_bounds_ms(counts: Sequence[int]) -> tuple[float, float]:
    """Smallest and largest mean frame time (ms) these counts allow (the open bucket: unbounded)."""
    n = sum(counts)
    if n == 0:
        return 0.0, float("inf")
    # by map (C): a generator per bucket was most of ingest's plausibility check (the same sums:
    # the finite buckets' zero terms add nothing, and only a count in the open one makes hi infinite)
    lo = sum(map(operator.mul, counts, FRAME_TIME_EDGES_MS))
    hi = sum(map(operator.mul, counts[:-1], FRAME_TIME_EDGES_MS[1:])) + (float("inf") if counts[-1] else 0.0)
    return lo / n, hi / n
