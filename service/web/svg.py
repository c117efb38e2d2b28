"""Charts as SVG drawn on the server: no JavaScript, no charting library, nothing fetched.

Each function returns one `<svg role="img">` with a `<title>` naming what it shows (what a
screen reader reads); colours come from classes in `static/dashboard.css`, so the page's
stylesheet keeps every colour (and its contrast) in one place.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from markupsafe import Markup, escape


def _num(x: float) -> str:
    return f"{x:.1f}".rstrip("0").rstrip(".") if abs(x) < 1e6 else f"{x:.3g}"


def _svg(width: int, height: int, label: str, body: str, cls: str) -> Markup:
    return Markup(
        f'<svg xmlns="http://www.w3.org/2000/svg" class="chart {cls}" viewBox="0 0 {width} {height}" '
        f'width="{width}" height="{height}" role="img" aria-label="{escape(label)}">'
        f"<title>{escape(label)}</title>{body}</svg>"
    )


def _text(x: float, y: float, s: str, anchor: str = "start") -> str:
    a = "" if anchor == "start" else f' text-anchor="{anchor}"'
    return f'<text class="chart-label" x="{x:.1f}" y="{y:.1f}"{a}>{escape(s)}</text>'


def _axis(x1: float, y1: float, x2: float, y2: float) -> str:
    return f'<line class="chart-axis" x1="{x1:.1f}" y1="{y1:.1f}" x2="{x2:.1f}" y2="{y2:.1f}"/>'


def _nice_step(raw: float) -> float:
    """1, 2, 2.5 or 5 times a power of ten, at least `raw`: tick labels that read as round numbers."""
    mag = 10 ** math.floor(math.log10(raw))
    return next(m * mag for m in (1, 2, 2.5, 5, 10) if m * mag >= raw * (1 - 1e-9))


def _scale(lo: float, hi: float, a: float, b: float):  # type: ignore[no-untyped-def]
    span = hi - lo
    if span <= 0:
        return lambda _v: (a + b) / 2
    return lambda v: a + (v - lo) / span * (b - a)


def sparkline(values: Sequence[float | None], label: str, width: int = 112, height: int = 26) -> Markup:
    """A line over `values` (None = a day without data: the line breaks there)."""
    known = [v for v in values if v is not None]
    if not known:
        return _svg(width, height, label, "", "sparkline")
    x = _scale(0, max(len(values) - 1, 1), 2, width - 4)
    y = _scale(min(known), max(known), height - 3, 3)
    runs: list[list[str]] = [[]]
    for i, v in enumerate(values):
        if v is None:
            runs.append([])
        else:
            runs[-1].append(f"{x(i):.1f},{y(v):.1f}")
    body = "".join(f'<polyline class="spark-line" points="{" ".join(r)}"/>' for r in runs if len(r) > 1)
    last = max(i for i, v in enumerate(values) if v is not None)
    body += f'<circle class="spark-dot" cx="{x(last):.1f}" cy="{y(values[last]):.1f}" r="2.2"/>'  # type: ignore[arg-type]
    return _svg(width, height, label, body, "sparkline")


def bars(items: Sequence[tuple[str, float]], label: str, unit: str = "", width: int = 460) -> Markup:
    """Horizontal bars, one row per item, the value printed at the bar's end."""
    row, left, right = 24, 88, 64
    height = row * len(items) + 6
    top = max((v for _, v in items), default=0.0) or 1.0
    w = _scale(0, top, 0, width - left - right)
    body = []
    for i, (name, v) in enumerate(items):
        y0 = 3 + i * row
        bw = max(w(v), 1)
        body.append(_text(left - 6, y0 + 16, name, "end")
                    + f'<rect class="chart-bar" x="{left}" y="{y0 + 4}" width="{bw:.1f}" height="{row - 8}"/>'
                    + _text(left + bw + 5, y0 + 16, _num(v) + unit))
    return _svg(width, height, label, "".join(body), "bars")


KEY_FRAME_MS = (1000.0 / 120, 1000.0 / 60, 1000.0 / 30, 100.0)  # the 120/60/30 FPS budgets, and 10 FPS


def histogram(edges_ms: Sequence[float], counts: Sequence[int], label: str, width: int = 460,
              height: int = 170, target_ms: float | None = None,
              ticks_ms: Sequence[float] = KEY_FRAME_MS) -> Markup:
    """Frame-time buckets as the share of frames in each (`edges_ms` are lower bounds, the last
    bucket is open), equal-width bars because the buckets are not. The axis labels a few frame
    times (`ticks_ms`: the frame budgets, not every bucket, whose labels would overlap), placed
    inside their bucket by interpolation, and a dashed line marks the target's frame time."""
    total = sum(counts) or 1
    shares = [100.0 * c / total for c in counts]
    left, bottom, top_pad = 40, 34, 14
    n = max(len(counts), 1)
    bw = (width - left - 6) / n
    base = height - bottom
    y = _scale(0, max(shares, default=0.0) or 1.0, base, top_pad)

    def x_of(ms: float) -> float | None:
        """Where frame time `ms` falls on the axis (None: before the first edge)."""
        if not edges_ms or ms < edges_ms[0]:
            return None
        i = max(k for k, e in enumerate(edges_ms) if e <= ms)
        frac = (ms - edges_ms[i]) / (edges_ms[i + 1] - edges_ms[i]) if i + 1 < len(edges_ms) else 0.0
        return left + (i + frac) * bw

    body = [_axis(left, base, width - 4, base),
            _text(left - 4, top_pad + 4, f"{_num(max(shares, default=0.0))}%", "end"),
            _text(left - 4, base, "0%", "end")]
    for i, s in enumerate(shares):
        x0 = left + i * bw
        body.append(f'<rect class="chart-bar" x="{x0 + 2:.1f}" y="{y(s):.1f}" width="{bw - 4:.1f}" '
                    f'height="{base - y(s):.1f}"><title>{escape(_bucket(edges_ms, i))}: '
                    f"{_num(s)}% of frames</title></rect>")
    for ms in ticks_ms:
        x = x_of(ms)
        if x is not None:
            body.append(f'<line class="chart-tick" x1="{x:.1f}" y1="{base:.1f}" x2="{x:.1f}" '
                        f'y2="{base + 4:.1f}"/>' + _text(x, base + 14, _num(ms), "middle"))
    if target_ms is not None and (x := x_of(target_ms)) is not None:
        body.append(f'<line class="chart-target" x1="{x:.1f}" y1="{top_pad:.1f}" x2="{x:.1f}" y2="{base:.1f}">'
                    f"<title>target frame time {_num(target_ms)} ms</title></line>"
                    + _text(x + 3, top_pad + 4, f"target {_num(target_ms)} ms"))
    body.append(_text((left + width) / 2, height - 4, "frame time, ms", "middle"))
    return _svg(width, height, label, "".join(body), "histogram")


def _bucket(edges: Sequence[float], i: int) -> str:
    return f"{_num(edges[i])}-{_num(edges[i + 1])} ms" if i + 1 < len(edges) else f">= {_num(edges[i])} ms"


def line_chart(xlabels: Sequence[str], values: Sequence[float | None], label: str, unit: str,
               width: int = 460, height: int = 150) -> Markup:
    """One series over days (None = no data that day)."""
    known = [v for v in values if v is not None]
    left, bottom, top_pad = 48, 28, 10
    if not known:
        return _svg(width, height, label, "", "line")
    lo, hi = min(known), max(known)
    if hi == lo:
        lo, hi = lo - 1, hi + 1
    x = _scale(0, max(len(values) - 1, 1), left + 4, width - 8)
    y = _scale(lo, hi, height - bottom, top_pad)
    pts = [(x(i), y(v)) for i, v in enumerate(values) if v is not None]
    body = [_axis(left, height - bottom, width - 4, height - bottom),
            _text(left - 4, top_pad + 4, _num(hi) + unit, "end"),
            _text(left - 4, height - bottom, _num(lo) + unit, "end"),
            '<polyline class="chart-line" points="' + " ".join(f"{a:.1f},{b:.1f}" for a, b in pts) + '"/>']
    body += [f'<circle class="chart-dot" cx="{a:.1f}" cy="{b:.1f}" r="2.5"/>' for a, b in pts]
    if xlabels:
        body.append(_text(left + 4, height - 8, xlabels[0]))
        body.append(_text(width - 8, height - 8, xlabels[-1], "end"))
    return _svg(width, height, label, "".join(body), "line")


def scatter(points: Sequence[tuple[float, float, float, str]], label: str, xlabel: str, ylabel: str,
            width: int = 460, height: int = 260) -> Markup:
    """(x, y, weight, name) points; the marker's area grows with the weight (players)."""
    left, bottom, top_pad, right = 48, 40, 14, 70
    if not points:
        return _svg(width, height, label, "", "scatter")
    xs, ys = [p[0] for p in points], [p[1] for p in points]
    xmax = max(xs) * 1.05 or 1.0
    x = _scale(0, xmax, left, width - right)
    ylo = min(ys) - 0.02
    y = _scale(ylo, 1.0 + 0.005, height - bottom, top_pad)
    wmax = max((p[2] for p in points), default=0.0) or 1.0
    body = [_axis(left, height - bottom, width - 6, height - bottom),
            _axis(left, top_pad, left, height - bottom),
            _text((left + width - right) / 2, height - 6, xlabel, "middle"),
            _text(left - 4, top_pad + 4, "1.0", "end"), _text(left - 4, height - bottom, f"{ylo:.2f}", "end"),
            _text(left + 6, top_pad + 4, ylabel)]
    step = _nice_step(xmax / 4)
    body += [_text(x(i * step), height - bottom + 14, f"{i * step:g}", "middle")
             for i in range(int(xmax / step + 1e-9) + 1)]
    for px, py, pw, name in points:
        r = 4 + 14 * (pw / wmax) ** 0.5
        body.append(f'<circle class="chart-point" cx="{x(px):.1f}" cy="{y(py):.1f}" r="{r:.1f}"/>'
                    + _text(x(px) + r + 3, y(py) + 4, name))
    return _svg(width, height, label, "".join(body), "scatter")
