"""The named session metrics, once, for the client that reports, the service's rollups and rollouts,
and the pages that show them. Three questions about one played session, three names:

- **on target** (`contracts.on_target.session_on_target`): its average FPS met the target served;
- **held the tier served** (`held_tier`): the client did not end the session below the tier it was
  served (a report carries the tier it ended on, `final_tier`; the client's governor steps down
  when it cannot hold a tier, and then the frame rate alone can be on target on a lower tier);
- **slow session** (`slow_session`): Android vitals' definition, as Google Play computes it for
  games: more than 25 % of the session's frames are slow, counting only the frames after its first
  minute (loading and shader warm-up are not judged). A frame is slow over 50 ms (under 20 FPS);
  Play's second variant, for games that target 30 FPS, counts frames over 34 ms. Here a session's
  threshold follows its target: 34 ms at a target of 30 FPS or less, 50 ms above (a 60 FPS target
  is judged by Play's headline 20 FPS figure).

How a report carries the first minute apart: `first_minute_histogram`, the frame times of the
frames presented in the first `FIRST_MINUTE_S` seconds, in the same layout as
`frame_time_histogram` (which still holds every frame, so old reports stay valid and every other
figure is unchanged). The frames judged are the whole histogram less the first minute's. A report
without it (an older client) is not judged: no slow-session figure is invented for it; the rate's
denominator counts only judged sessions (`judged`), as does a session with no frame after its
first minute.

Both thresholds (34 and 50 ms) are edges of the fixed histogram layout (`contracts.frame_histogram`),
so the counts are exact; a frame of exactly 34.0 or 50.0 ms lands in the bucket that starts there
and counts as slow (a timer never reads an exact edge; the layout cannot tell).
"""

from __future__ import annotations

import bisect
import itertools
from collections.abc import Iterable, Sequence

from contracts.frame_histogram import BUCKETS, FRAME_TIME_EDGES_MS

FIRST_MINUTE_S = 60.0  # frames presented before this are not judged
SLOW_SESSION_SHARE = 0.25  # a session is slow when MORE than this share of its judged frames is slow
SLOW_FRAME_MS_20_FPS = 50.0  # Play's slow frame
SLOW_FRAME_MS_30_FPS = 34.0  # Play's variant for 30 FPS games


def held_tier(tier: str, final_tier: str | None, ladder: Sequence[str]) -> bool:
    """The session ended on the tier served or above it (`ladder`: lowest first). A report
    without a final tier, or naming a tier off the ladder, did not say it left: held."""
    if final_tier is None or final_tier not in ladder or tier not in ladder:
        return True
    return ladder.index(final_tier) >= ladder.index(tier)


def slow_session_frame_ms(target_fps: float) -> float:
    """Frames over this (ms) are slow for a session with this target."""
    return SLOW_FRAME_MS_30_FPS if target_fps <= 30 else SLOW_FRAME_MS_20_FPS


def _first_slow_bucket(target_fps: float) -> int:
    return FRAME_TIME_EDGES_MS.index(slow_session_frame_ms(target_fps))


def judged_counts(counts: Sequence[int], first_minute: Sequence[int] | None) -> list[int] | None:
    """The frames Play judges: the whole histogram less its first minute (None: not carried)."""
    if first_minute is None:
        return None
    return [int(a) - int(b) for a, b in zip(counts, first_minute, strict=True)]


def slow_session(counts: Sequence[int], first_minute: Sequence[int] | None, target_fps: float) -> bool | None:
    """Whether the session is slow (None: not judged: no first minute apart, or no frame after it).
    `counts` and `first_minute` in the fixed layout."""
    after = judged_counts(counts, first_minute)
    if after is None:
        return None
    n = sum(after)
    if n <= 0:
        return None
    slow = sum(after[_first_slow_bucket(target_fps):])
    return slow > SLOW_SESSION_SHARE * n  # integers: exact at the boundary (4 slow in 16 is not slow)


def first_minute_frames(intervals_ms: Iterable[float]) -> int:
    """How many of a session's frames (their intervals, in order) were presented within its first
    `FIRST_MINUTE_S` seconds: a frame belongs to the first minute when it ended by then."""
    ends = list(itertools.accumulate(float(x) for x in intervals_ms))
    return bisect.bisect_right(ends, FIRST_MINUTE_S * 1000.0)


def histogram_counts(intervals_ms: Iterable[float]) -> list[int]:
    """Frame intervals counted per bucket of the fixed layout (the last bucket is open)."""
    out = [0] * BUCKETS
    for x in intervals_ms:
        out[max(bisect.bisect_right(FRAME_TIME_EDGES_MS, float(x)) - 1, 0)] += 1
    return out
