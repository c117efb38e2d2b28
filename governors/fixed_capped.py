"""`fixed-capped`: one tier, frame rate capped at the target."""

from __future__ import annotations

from governors.fixed import Fixed


class FixedCapped(Fixed):
    name = "fixed-capped"
    capped = True
