"""`FrameClock`: a game loop's timing. Each frame's work is measured, then (when capped) the loop
sleeps to the frame budget; the interval between presentations is what the player sees.

The schedule is deadline based: with a cap of C FPS the n-th presentation is due 1/C after the
previous due time (not after the previous, slightly late, wake-up), so sleep overshoot does not
add up to a lower frame rate. A frame whose work overruns the budget is presented at once and
restarts the schedule from there (no catching up with a burst of short frames).

Work time and presentation interval are kept apart on purpose: a governor must see what a frame
costs (work), not what the cap made it last.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass


@dataclass(frozen=True)
class PresentedFrame:
    t_s: float  # session time at presentation
    interval_ms: float  # since the previous presentation (what the player sees)
    work_ms: float  # wall time of the frame's work (render and finish): the frame's cost
    cpu_ms: float  # CPU time of this thread during the work
    slept_ms: float  # time spent sleeping to the cap


class FrameClock:
    def __init__(self, clock: Callable[[], float] = time.perf_counter,
                 sleep: Callable[[float], None] = time.sleep,
                 cpu_clock: Callable[[], float] = time.thread_time) -> None:
        self.clock, self.sleep, self.cpu_clock = clock, sleep, cpu_clock
        self.t0 = clock()
        self.last_present = self.t0
        self.due = self.t0  # the previous presentation's due time
        self._work_start = self.t0
        self._cpu_start = cpu_clock()

    def now_s(self) -> float:
        return self.clock() - self.t0

    def restart(self) -> None:
        """Session time 0 and an empty schedule from now (after loading)."""
        self.t0 = self.last_present = self.due = self.clock()

    def begin(self) -> None:
        self._work_start = self.clock()
        self._cpu_start = self.cpu_clock()

    def work_ms(self) -> float:
        """The current frame's work so far."""
        return (self.clock() - self._work_start) * 1e3

    def present(self, cap_fps: int | None) -> PresentedFrame:
        """End of the frame's work: sleep to the cap if one is set, then present."""
        end = self.clock()
        work_ms = (end - self._work_start) * 1e3
        cpu_ms = (self.cpu_clock() - self._cpu_start) * 1e3
        slept = 0.0
        if cap_fps:
            due = self.due + 1.0 / cap_fps
            if due > end:
                self.sleep(due - end)
                now = self.clock()
                slept = (now - end) * 1e3
            else:
                due = now = end  # late: present now, the schedule restarts here
            self.due = due
        else:
            now = self.due = end
        interval_ms = (now - self.last_present) * 1e3
        self.last_present = now
        return PresentedFrame(now - self.t0, interval_ms, work_ms, cpu_ms, slept)
