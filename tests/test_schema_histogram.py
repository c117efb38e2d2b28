"""A report's frame-time histogram as the schema takes it: the service's fixed layout passes on
one comparison, any other layout is checked edge by edge, and the counts always are."""

from __future__ import annotations

import json
import math

import pytest
from pydantic import ValidationError

from contracts.frame_histogram import FRAME_TIME_EDGES_MS
from service.schemas import Histogram

FIXED = list(FRAME_TIME_EDGES_MS)
N = len(FIXED)


@pytest.mark.parametrize("edges", [FIXED, sorted([*FIXED, 33.5]), [0.0, 16.0, 33.0]],
                         ids=["fixed", "refined", "coarse"])
def test_increasing_finite_edges_pass(edges: list[float]) -> None:
    h = Histogram(edges_ms=edges, counts=[1] * len(edges))
    assert h.edges_ms == edges


BAD = [
    ("fixed layout, a negative count", FIXED, [0] * (N - 1) + [-1], "counts must be in"),
    ("fixed layout, a count past 1e9", FIXED, [0] * (N - 1) + [10**9 + 1], "counts must be in"),
    ("fixed layout, one count short", FIXED, [0] * (N - 1), "one entry per edge"),
    ("an edge out of order", [*FIXED[:3], FIXED[4], FIXED[3], *FIXED[5:]], [0] * N, "strictly increasing"),
    ("a repeated edge", [*FIXED[:-1], FIXED[-2]], [0] * N, "strictly increasing"),
    ("a NaN edge", [*FIXED[:-1], math.nan], [0] * N, "finite"),
    ("an infinite edge", [*FIXED[:-1], math.inf], [0] * N, "finite"),
    ("a negative edge", [-1.0, *FIXED[1:]], [0] * N, "finite and >= 0"),
    ("another layout, a negative count", [0.0, 16.0, 33.0], [1, -1, 1], "counts must be in"),
]


@pytest.mark.parametrize(("name", "edges", "counts", "why"), BAD, ids=[b[0] for b in BAD])
def test_a_bad_histogram_is_refused_with_the_reason(name: str, edges: list[float], counts: list[int],
                                                    why: str) -> None:
    with pytest.raises(ValidationError, match=why):
        Histogram(edges_ms=edges, counts=counts)


def test_the_same_from_json_bytes() -> None:
    """The route validates the body's bytes (service.json_body): the same checks there."""
    bad = '{"edges_ms": [0.0, 16.0, 16.0], "counts": [1, 1, 1]}'
    with pytest.raises(ValidationError, match="strictly increasing"):
        Histogram.model_validate_json(bad)
    fixed = json.dumps({"edges_ms": FIXED, "counts": [2] * N})
    assert Histogram.model_validate_json(fixed).counts == [2] * N
