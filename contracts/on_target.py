"""What "on target" means, once, for the simulator (per frame) and the service (per session).

A frame is on target when it took at most the target's frame time times `ON_TARGET_SLACK`. The 2 %
slack absorbs the jitter of vsync-paced presentation: a frame paced to a 33.33 ms budget is
measured at 33.3-33.9 ms by a game's timer, and counting those as misses would call every capped
frame late. A session is on target when its *mean* frame time (1000 / average FPS) passes the same
test, i.e. its average FPS is at least target / `ON_TARGET_SLACK` (29.41 at 30, 58.82 at 60).
(The service used to call a session on target at 0.97 x target, 29.10 at 30: one definition moved
its line up by 1 %, so a session at 29.1-29.4 FPS now counts as a miss, as its frames always did.)

A frame is *slow* when it is not on target; `slow_frame_ms` is the boundary, and the service's
fixed frame-time histogram layout has a bucket edge exactly there for 30, 60 and 120 FPS
(`contracts.frame_histogram`), so the share of slow frames is exact, not interpolated.
"""

from __future__ import annotations

ON_TARGET_SLACK = 1.02  # frame time may exceed the target's by 2 % and still be on target


def slow_frame_ms(target_fps: float) -> float:
    """Frame times above this (ms) miss a `target_fps` target."""
    return 1000.0 / target_fps * ON_TARGET_SLACK


def frame_on_target(frame_ms: float, target_fps: float) -> bool:
    return frame_ms <= slow_frame_ms(target_fps)


def session_on_target(avg_fps: float, target_fps: float) -> bool:
    """The session's mean frame time is on target (the frame rule applied to 1000 / avg_fps)."""
    return avg_fps * ON_TARGET_SLACK >= target_fps
