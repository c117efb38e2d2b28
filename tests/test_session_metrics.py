"""The named session metrics (contracts.session_metrics) on hand-made frame-time sequences: Android
vitals' slow session at its 25 % and one-minute boundaries, both frame thresholds, and "held the
tier served"; the client's report carries the first minute apart as the service judges it."""

from __future__ import annotations

import pytest

from client.session_report import build_report
from contracts.frame_histogram import BUCKETS
from contracts.session_metrics import (
    first_minute_frames,
    held_tier,
    histogram_counts,
    slow_session,
    slow_session_frame_ms,
)


def _judge(intervals_ms: list[float], target_fps: int) -> bool | None:
    """A session's frame intervals as a report carries them: every frame, and the first minute's."""
    counts = histogram_counts(intervals_ms)
    first = histogram_counts(intervals_ms[:first_minute_frames(intervals_ms)])
    return slow_session(counts, first, target_fps)


MINUTE_AT_30 = [1000.0 / 30] * 1800  # about 60 s of frames on target


@pytest.mark.parametrize(("slow", "expected"), [(24, False), (25, False), (26, True)])
def test_a_session_is_slow_over_a_quarter_of_its_frames_after_its_first_minute(slow: int,
                                                                                expected: bool) -> None:
    # 100 frames after the first minute; `slow` of them at 40 ms (over 34 ms: slow at a 30 FPS target)
    after = [40.0] * slow + [30.0] * (100 - slow)
    assert _judge(MINUTE_AT_30 + after, 30) is expected


def test_the_first_minute_is_not_judged_and_ends_with_the_frame_presented_at_60_s() -> None:
    # 1500 frames of 40 ms end exactly at 60.000 s: all slow, all in the first minute
    first = [40.0] * 1500
    assert first_minute_frames(first) == 1500
    # after it, 1 slow frame in 4 (25 %): not slow. Were the 1500th frame judged, 2 in 5 would be
    assert _judge([*first, 20.0, 20.0, 20.0, 40.0], 30) is False
    # one more slow frame after the minute: 2 in 5, slow
    assert _judge([*first, 20.0, 20.0, 20.0, 40.0, 40.0], 30) is True
    # a frame that ends 1 ms after the minute is judged: 1499 x 40 ms + 41 ms = 60.001 s
    assert first_minute_frames([40.0] * 1499 + [41.0]) == 1499


def test_a_session_without_frames_after_its_first_minute_or_without_it_apart_is_not_judged() -> None:
    short = [40.0] * 900  # 36 s, every frame slow
    assert _judge(short, 30) is None
    counts = histogram_counts(MINUTE_AT_30 + [40.0] * 100)
    assert slow_session(counts, None, 30) is None  # an older report: no figure is invented


def test_the_slow_frame_follows_the_target() -> None:
    """Play's 20 FPS figure (frames over 50 ms) for a 60 FPS target, its 30 FPS variant (over 34 ms)
    for a target of 30."""
    assert slow_session_frame_ms(30) == 34.0 and slow_session_frame_ms(60) == 50.0
    minute_60 = [1000.0 / 60] * 3600
    at_40 = [40.0] * 50 + [16.0] * 50  # half the frames at 40 ms: slow at 30, not at 60
    assert _judge(minute_60 + at_40, 60) is False
    assert _judge(MINUTE_AT_30 + at_40, 30) is True
    at_55 = [55.0] * 26 + [16.0] * 74
    assert _judge(minute_60 + at_55, 60) is True
    assert _judge(minute_60 + [55.0] * 25 + [16.0] * 75, 60) is False


def test_held_the_tier_served() -> None:
    ladder = ("very-low", "low", "medium", "high")
    assert held_tier("medium", "medium", ladder) and held_tier("medium", "high", ladder)
    assert not held_tier("medium", "low", ladder)
    assert held_tier("medium", None, ladder)  # the report did not say it left
    assert held_tier("medium", "unknown", ladder)


def test_the_clients_report_carries_its_first_minute_apart() -> None:
    intervals = [20.0] * 3000 + [40.0] * 2000 + [60.0] * 700  # 60 s, 80 s, 42 s
    r = build_report(session_id="s1", install_id="i1", gpu="Adreno (TM) 530", served_tier="high",
                     settings_version=1, served_target_fps=60, intervals_ms=intervals, duration_s=182.0,
                     final_tier="high", probe_fps=None, battery_start=None, battery_end=None,
                     app_version="1.0")
    whole, first = r["frame_time_histogram"]["counts"], r["first_minute_histogram"]["counts"]  # type: ignore[index]
    assert len(first) == BUCKETS and sum(first) == 3000 and sum(whole) == 5700
    assert all(a <= b for a, b in zip(first, whole, strict=True))
    # 700 of the 2700 judged frames over 50 ms (26 %): slow at 60 FPS
    assert slow_session(whole, first, 60) is True
