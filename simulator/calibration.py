"""Calibration of the cost model against published GFXBench results, from two kinds of source.

Model: predicted FPS of benchmark b on GPU g, as source k publishes it,
    fps = f_k / (s_b * T_b(g; u_alu, u_tex, u_bw, d, e_series(g))),
where T_b is the roofline time of b's reference workload (simulator/data/reference_workloads.toml),
s_b a scale per benchmark and f_k a factor per kind of source: 1 for review-like measurements of one
device, fitted for aggregator medians of user submissions (unknown clocks and thermal state: the
shared data's README puts them at about 0.85-1.0x of review figures). Fitted by weighted least
squares on log FPS: four global parameters (ALU, texture and bandwidth utilisation, per-draw
overhead), the benchmark scales, the source factor, one efficiency per architecture series (its
vendor family's times a deviation) and one per-year trend shared by every series (a GPU's
efficiency is its series' x trend^(release year - 2018): later parts of one architecture reach more
of their peak rates). A median
of n submissions weighs tau^2 / (tau^2 + sigma^2 / n): single submissions spread about 0.6-1.5x
around their median (sigma), on top of the model's own error (tau). Weak log-normal priors keep
unidentified parameters (a series with no benchmark) at their prior, so every profile with specs
still gets a prediction.

Anchored profiles (rates derived from one of their results, `GpuProfile.anchor`) are not fitting
points for that benchmark: their prediction of it is their input. Medians that name no core count
(`BenchmarkResult.pools`) are neither: they are cross-checks of the fleet's mix of configurations.

The targets are reported twice: over the fitting points (leave-one-out), and over every published
row (`FitReport.every_row`): a fitted row against its point's leave-one-out prediction, a
cross-check row against the fit (it was never fitted), an anchored row against the prediction of
its anchor shape before anchoring (scale 1: what the model says before it is told the answer).

The fit is vectorised over points (each point's per-pass work is precomputed), so the leave-one-out
refit of every point stays a few seconds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from scipy.optimize import least_squares

from device_profiles.model import BenchmarkResult, GpuProfile
from simulator.cost_model import TREND_YEAR, CostParams
from simulator.workload import Workload, reference_workloads

BENCHMARKS = ("manhattan30", "manhattan31", "trex")
SOURCES = ("review", "aggregate")
# prior centre and log-sigma of each global parameter
_GLOBAL_PRIORS = {
    "alu_util": (0.6, 0.5),
    "tex_util": (0.7, 0.5),
    "bw_util": (0.7, 0.5),
    "draw_us": (1.0, 1.0),
}
_SCALE_PRIOR_SIGMA = 0.7
_SOURCE_PRIOR = (0.9, 0.3)
_FAMILY_PRIOR_SIGMA = 2.0  # weak: a vendor family with data is fitted by its data
# a series' efficiency is its vendor family's times a deviation: a series without points gets its
# family's level instead of 1.0; weak, because the series of one vendor differ up to 3x (tighter
# priors made the leave-one-out error worse)
_SERIES_PRIOR_SIGMA = 2.0
# log-sigma of the per-year efficiency trend around none: a few per cent a year is expected, +-22 %
# a year is one sigma. A modelling choice, with its sensitivity in bench/calibration.py: a flat
# prior takes about 10 %/year from the data and the leave-one-out max rises by about 6 points
TREND_PRIOR_SIGMA = 0.2
_ENTRY_LOG_SIGMA = 0.25  # one user submission around its median (0.6-1.5x)
_MODEL_LOG_SIGMA = 0.12  # the model's own error on a review figure
# A median of fewer device entries is a cross-check, not a fitting point: with one or two entries
# its own spread (1.25 sigma / sqrt(n): 31 % at n=1, 22 % at n=2, 18 % at n=3) puts two standard
# deviations beyond the 40 % error any point is held to
MIN_SAMPLES = 3


def samples_weight(n: int) -> float:
    """Weight of a median of n user submissions relative to one review measurement."""
    tau2 = _MODEL_LOG_SIGMA**2
    return tau2 / (tau2 + _ENTRY_LOG_SIGMA**2 / n)


@dataclass(frozen=True)
class Point:
    profile: GpuProfile
    benchmark: str
    source: str  # "review" or "aggregate"
    fps: float  # weighted geometric mean of the profile's results of this benchmark and source
    weight: float
    rows: int
    samples: int | None  # device entries behind an aggregate median


RowKind = Literal["fitted", "cross-check", "anchored", "pooled"]


def row_kind(profile: GpuProfile, row: BenchmarkResult) -> RowKind:
    """What a published row is to the fit."""
    if row.pools:
        return "pooled"
    if profile.anchor is not None and profile.anchor.benchmark == row.benchmark:
        return "anchored"
    if row.weight == 0 or (row.source_kind == "aggregate" and (row.samples or 1) < MIN_SAMPLES):
        return "cross-check"
    return "fitted"


def shape_profile(profile: GpuProfile) -> GpuProfile:
    """An anchored profile with its anchor shape's rates (scale 1), as before anchoring."""
    a = profile.anchor
    assert a is not None
    return profile.model_copy(update={
        "fp32_gflops": profile.fp32_gflops.model_copy(update={"value": a.shape_fp32_gflops}),
        "texel_rate_gtexels": profile.texel_rate_gtexels.model_copy(
            update={"value": a.shape_texel_rate_gtexels}),
        "bandwidth_gbs": profile.bandwidth_gbs.model_copy(update={"value": a.shape_bandwidth_gbs}),
    })


def dataset(profiles: list[GpuProfile]) -> list[Point]:
    points = []
    for p in profiles:
        for b in BENCHMARKS:
            if p.anchor is not None and p.anchor.benchmark == b:
                continue  # the profile's rates were derived from these results
            for src in SOURCES:
                rows = [r for r in p.benchmarks
                        if r.benchmark == b and r.weight > 0 and r.source_kind == src and not r.pools]
                if not rows:
                    continue
                if src == "aggregate":
                    rows = [r for r in rows if (r.samples or 1) >= MIN_SAMPLES]
                    if not rows:
                        continue
                    n = np.array([r.samples or 1 for r in rows], dtype=float)
                    logs = np.log([r.fps for r in rows])
                    fps = float(np.exp(np.sum(n * logs) / np.sum(n)))
                    total = int(n.sum())
                    weight = max(r.weight for r in rows) * samples_weight(total)
                    points.append(Point(p, b, src, fps, weight, len(rows), total))
                else:
                    w = np.array([r.weight for r in rows])
                    logs = np.log([r.fps for r in rows])
                    fps = float(np.exp(np.sum(w * logs) / np.sum(w)))
                    points.append(Point(p, b, src, fps, float(w.max()), len(rows), None))
    return points


def cross_checks(profiles: list[GpuProfile]) -> list[Point]:
    """Published results that are reported against the fit but not fitted: aggregate medians of
    fewer than MIN_SAMPLES entries and rows of weight 0 (say, a median mixing configurations)."""
    out = []
    for p in profiles:
        for r in p.benchmarks:
            if row_kind(p, r) == "cross-check":
                out.append(Point(p, r.benchmark, r.source_kind, r.fps, 0.0, 1, r.samples))
    return out


def pass_work(profile: GpuProfile, workload: Workload) -> np.ndarray:
    """Per pass of the workload's first tier: (FP32-equivalent FLOPs, texels, DRAM bytes, draws), at
    the workload's fixed resolution; the same arithmetic as cost_model.tier_gpu_seconds."""
    assert workload.resolution is not None
    tier = workload.tiers[0]
    fp16 = profile.fp16_ratio.value
    out = []
    for p in tier.passes:
        px = (float(p.fixed_pixels) if p.target == "fixed"
              else workload.resolution[0] * workload.resolution[1] * tier.render_scale**2)
        frags = px * p.coverage
        alu = frags * p.alu_flops * ((1.0 - p.fp16_fraction) + p.fp16_fraction / fp16)
        alu += p.vertices * p.vertex_flops
        out.append((alu, frags * p.tex_fetches, frags * p.bytes, float(p.draw_calls)))
    return np.array(out)


class _Design:
    """Everything about the points that the parameters do not change, as arrays."""

    def __init__(self, points: list[Point], series: list[str]) -> None:
        refs = reference_workloads()
        self.n_points = len(points)
        works = [pass_work(pt.profile, refs[pt.benchmark]) for pt in points]
        n_pass = max((len(w) for w in works), default=1)
        self.work = np.zeros((len(points), n_pass, 4))
        for i, w in enumerate(works):
            self.work[i, : len(w)] = w
        self.rates = np.array([[pt.profile.fp32_gflops.value * 1e9,
                                pt.profile.texel_rate_gtexels.value * 1e9,
                                pt.profile.bandwidth_gbs.value * 1e9] for pt in points]).reshape(-1, 3)
        self.bench = np.array([BENCHMARKS.index(pt.benchmark) for pt in points], dtype=int)
        self.source = np.array([SOURCES.index(pt.source) for pt in points], dtype=int)
        self.series = np.array([series.index(pt.profile.series) for pt in points], dtype=int)
        self.years = np.array([pt.profile.released - TREND_YEAR for pt in points], dtype=float)
        self.log_fps = np.log([pt.fps for pt in points]) if points else np.zeros(0)
        self.sqrt_w = np.sqrt([pt.weight for pt in points]) if points else np.zeros(0)

    def log_pred(self, layout: _Layout, theta: np.ndarray, rows: np.ndarray | None = None) -> np.ndarray:
        g, scale, src, eff = layout.split(theta)
        idx = slice(None) if rows is None else rows
        e = eff[self.series[idx]] * np.exp(theta[layout.o_t] * self.years[idx])
        alu = self.rates[idx, 0] * g[0] * e
        tex = self.rates[idx, 1] * g[1] * e
        bw = self.rates[idx, 2] * g[2]
        w = self.work[idx]
        t = np.maximum(np.maximum(w[:, :, 0] / alu[:, None], w[:, :, 1] / tex[:, None]),
                       w[:, :, 2] / bw[:, None])
        total = t.sum(axis=1) + w[:, :, 3].sum(axis=1) * g[3] * 1e-6
        return np.log(src[self.source[idx]]) - np.log(total * scale[self.bench[idx]])


class _Layout:
    """theta = log of: globals, benchmark scales, the aggregate source factor, one efficiency per
    vendor family, one deviation per series (series efficiency = family x deviation), the per-year
    efficiency trend."""

    def __init__(self, series: list[str], family: dict[str, str],
                 trend_sigma: float = TREND_PRIOR_SIGMA) -> None:
        self.trend_sigma = trend_sigma
        self.globals = list(_GLOBAL_PRIORS)
        self.series = series
        self.families = sorted(set(family[s] for s in series))
        self.family_of = np.array([self.families.index(family[s]) for s in series], dtype=int)
        self.n_g, self.n_b, self.n_f = len(self.globals), len(BENCHMARKS), len(self.families)
        self.o_f = self.n_g + self.n_b + 1
        self.o_s = self.o_f + self.n_f
        self.o_t = self.o_s + len(series)
        self.n = self.o_t + 1

    def split(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        x = np.exp(theta[: self.o_f])
        g = x[: self.n_g]
        scale = x[self.n_g : self.n_g + self.n_b]
        src = np.array([1.0, x[self.n_g + self.n_b]])
        eff = np.exp(theta[self.o_f : self.o_s][self.family_of] + theta[self.o_s : self.o_t])
        return g, scale, src, eff

    def params(self, theta: np.ndarray) -> CostParams:
        g, scale, src, eff = self.split(theta)
        return CostParams(
            alu_util=float(g[0]),
            tex_util=float(g[1]),
            bw_util=float(g[2]),
            draw_us=float(g[3]),
            efficiency={k: float(v) for k, v in zip(self.series, eff, strict=True)},
            bench_scale={k: float(v) for k, v in zip(BENCHMARKS, scale, strict=True)},
            source_factor={k: float(v) for k, v in zip(SOURCES, src, strict=True)},
            year_trend=float(np.exp(theta[self.o_t])),
        )

    def theta0(self) -> np.ndarray:
        g = [math.log(c) for c, _ in _GLOBAL_PRIORS.values()]
        return np.array(g + [0.0] * self.n_b + [math.log(_SOURCE_PRIOR[0])]
                        + [0.0] * (self.n_f + len(self.series)) + [0.0])

    def prior_sigma(self) -> np.ndarray:
        sig = [s for _, s in _GLOBAL_PRIORS.values()]
        sig += [_SCALE_PRIOR_SIGMA] * self.n_b + [_SOURCE_PRIOR[1]]
        sig += [_FAMILY_PRIOR_SIGMA] * self.n_f + [_SERIES_PRIOR_SIGMA] * len(self.series)
        sig += [self.trend_sigma]
        return np.array(sig)


def _solve(design: _Design, layout: _Layout, keep: np.ndarray, start: np.ndarray) -> np.ndarray:
    centre, sigma = layout.theta0(), layout.prior_sigma()

    def residuals(theta: np.ndarray) -> np.ndarray:
        r = design.sqrt_w[keep] * (design.log_pred(layout, theta, keep) - design.log_fps[keep])
        return np.concatenate([r, (theta - centre) / sigma])

    return least_squares(residuals, start, method="trf", x_scale=1.0, xtol=1e-10).x


def _families(profiles: list[GpuProfile]) -> dict[str, str]:
    return {p.series: p.family for p in profiles}


def family_of(profile: GpuProfile) -> str:
    """The vendor family a point is reported under."""
    return profile.family


def _summary(errs: list[float]) -> dict[str, float]:
    a = np.abs(np.array(errs))
    return {"median_abs_err_pct": round(float(np.median(a)) * 100, 1),
            "max_abs_err_pct": round(float(a.max()) * 100, 1)} if len(a) else {}


@dataclass(frozen=True)
class FitReport:
    params: CostParams
    rows: list[dict[str, object]]  # per point: device, benchmark, source, published, predicted, errors
    median_abs_err: float
    median_abs_err_loo: float
    max_abs_err: float = float("nan")
    max_abs_err_loo: float = float("nan")
    cross_checks: tuple[dict[str, object], ...] = ()  # reported against the fit, not fitted
    every_row: tuple[dict[str, object], ...] = ()  # every published row but the pooled ones
    mixes: tuple[dict[str, object], ...] = ()  # pooled medians against their configurations

    def every_row_summary(self, exclude_anchored: bool = False) -> dict[str, object]:
        """Median and max |error| over every published row (held out: see the module doc)."""
        rows = [r for r in self.every_row if not (exclude_anchored and r["kind"] == "anchored")]
        errs = np.abs([float(r["held_out_error_pct"]) for r in rows])  # type: ignore[arg-type]
        return {"rows": len(rows),
                "kinds": {k: sum(1 for r in rows if r["kind"] == k)
                          for k in ("fitted", "cross-check", "anchored")},
                "median_abs_err_pct": round(float(np.median(errs)), 1) if len(errs) else None,
                "max_abs_err_pct": round(float(errs.max()), 1) if len(errs) else None}

    def as_dict(self) -> dict[str, object]:
        return {
            "median_abs_err_pct": round(self.median_abs_err * 100, 2),
            "median_abs_err_loo_pct": round(self.median_abs_err_loo * 100, 2),
            "max_abs_err_pct": round(self.max_abs_err * 100, 2),
            "max_abs_err_loo_pct": round(self.max_abs_err_loo * 100, 2),
            "points": len(self.rows),
        }

    def groups(self, key: str) -> dict[str, dict[str, object]]:
        """Fitted and leave-one-out error per value of `key` ("family", "source", "benchmark")."""
        out: dict[str, dict[str, object]] = {}
        for value in sorted({str(r[key]) for r in self.rows}):
            rows = [r for r in self.rows if str(r[key]) == value]
            fitted = _summary([float(r["error_pct"]) / 100 for r in rows])  # type: ignore[arg-type]
            entry: dict[str, object] = {"points": len(rows), "fitted": fitted}
            if all("loo_error_pct" in r for r in rows):
                entry["loo"] = _summary([float(r["loo_error_pct"]) / 100 for r in rows])  # type: ignore[arg-type]
            out[value] = entry
        return out


def calibrate(profiles: list[GpuProfile], loo: bool = True,
              trend_sigma: float = TREND_PRIOR_SIGMA) -> FitReport:
    """Fit on every published point; with `loo`, refit once per point without it. `trend_sigma`
    (the per-year trend's prior) is there for the sensitivity check; ~0 fits no trend."""
    points = dataset(profiles)
    series = sorted({p.series for p in profiles})
    layout = _Layout(series, _families(profiles), trend_sigma)
    design = _Design(points, series)
    every = np.arange(len(points))
    theta = _solve(design, layout, every, layout.theta0())
    params = layout.params(theta)
    pred = np.exp(design.log_pred(layout, theta))
    rows: list[dict[str, object]] = []
    errs, loo_errs = [], []
    for i, pt in enumerate(points):
        err = float(pred[i] / pt.fps - 1.0)
        row: dict[str, object] = {
            "device": pt.profile.id,
            "family": family_of(pt.profile),
            "series": pt.profile.series,
            "benchmark": pt.benchmark,
            "source": pt.source,
            "samples": pt.samples,
            "weight": round(pt.weight, 3),
            "published_fps": round(pt.fps, 2),
            "predicted_fps": round(float(pred[i]), 2),
            "error_pct": round(err * 100, 1),
            "results": pt.rows,
        }
        errs.append(abs(err))
        if loo:
            held = _solve(design, layout, np.delete(every, i), theta)
            pred_loo = float(np.exp(design.log_pred(layout, held, np.array([i]))[0]))
            e_loo = pred_loo / pt.fps - 1.0
            row["loo_predicted_fps"] = round(pred_loo, 2)
            row["loo_error_pct"] = round(e_loo * 100, 1)
            loo_errs.append(abs(e_loo))
        rows.append(row)
    held_out = {(str(r["device"]), str(r["benchmark"]), str(r["source"])):
                float(r.get("loo_predicted_fps", r["predicted_fps"])) for r in rows}  # type: ignore[arg-type]
    every, mixes = _every_row(profiles, series, layout, theta, held_out)
    checks = cross_checks(profiles)
    check_rows: list[dict[str, object]] = []
    if checks:
        cd = _Design(checks, series)
        cpred = np.exp(cd.log_pred(layout, theta))
        for pt, pr in zip(checks, cpred, strict=True):
            check_rows.append({
                "device": pt.profile.id, "family": family_of(pt.profile), "benchmark": pt.benchmark,
                "source": pt.source, "samples": pt.samples, "published_fps": round(pt.fps, 2),
                "predicted_fps": round(float(pr), 2),
                "error_pct": round((float(pr) / pt.fps - 1.0) * 100, 1)})
    nan = float("nan")
    return FitReport(
        cross_checks=tuple(check_rows),
        every_row=tuple(every),
        mixes=tuple(mixes),
        params=params,
        rows=rows,
        median_abs_err=float(np.median(errs)) if errs else nan,
        median_abs_err_loo=float(np.median(loo_errs)) if loo_errs else nan,
        max_abs_err=float(np.max(errs)) if errs else nan,
        max_abs_err_loo=float(np.max(loo_errs)) if loo_errs else nan,
    )


def _every_row(profiles: list[GpuProfile], series: list[str], layout: _Layout, theta: np.ndarray,
               held_out: dict[tuple[str, str, str], float],
               ) -> tuple[list[dict[str, object]], list[dict[str, object]]]:
    """Every published row with a held-out prediction, and the pooled medians' mixes."""
    from simulator.fleet import mix_prediction, split_pooled

    by_id = {p.id: p for p in profiles}
    pending: list[tuple[GpuProfile, BenchmarkResult, RowKind]] = []
    pooled: list[tuple[GpuProfile, BenchmarkResult]] = []
    for p in profiles:
        for r in p.benchmarks:
            kind = row_kind(p, r)
            if kind == "pooled":
                pooled.append((p, r))
            else:
                pending.append((p, r, kind))

    def predict(items: list[tuple[GpuProfile, str, str]]) -> np.ndarray:
        if not items:
            return np.zeros(0)
        pts = [Point(prof, b, src, 1.0, 0.0, 1, None) for prof, b, src in items]
        return np.exp(_Design(pts, series).log_pred(layout, theta))

    direct = predict([(shape_profile(p) if kind == "anchored" else p, r.benchmark, r.source_kind)
                      for p, r, kind in pending])
    every: list[dict[str, object]] = []
    for (p, r, kind), pr in zip(pending, direct, strict=True):
        pred = held_out.get((p.id, r.benchmark, r.source_kind), float(pr)) if kind == "fitted" \
            else float(pr)
        every.append({"device": p.id, "family": p.family, "benchmark": r.benchmark,
                      "source": r.source_kind, "samples": r.samples, "kind": kind,
                      "published_fps": round(r.fps, 2), "held_out_fps": round(pred, 2),
                      "held_out_error_pct": round((pred / r.fps - 1.0) * 100, 1)})
    mixes: list[dict[str, object]] = []
    for p, r in pooled:
        configs = [by_id[c] for c in r.pools if c in by_id]
        preds = predict([(c, r.benchmark, r.source_kind) for c in configs])
        predicted = {c.id: round(float(v), 2) for c, v in zip(configs, preds, strict=True)}
        even = mix_prediction(predicted, dict.fromkeys(predicted, 1.0))
        shares = split_pooled(predicted, r.fps)
        mix = mix_prediction(predicted, shares)
        mixes.append({"holder": p.id, "benchmark": r.benchmark, "samples": r.samples,
                      "published_fps": round(r.fps, 2), "predicted": predicted,
                      "in_range": min(predicted.values()) <= r.fps <= max(predicted.values()),
                      "even_split_fps": round(even, 2),
                      "even_split_error_pct": round((even / r.fps - 1.0) * 100, 1),
                      "fleet_shares": {k: round(v, 3) for k, v in shares.items()},
                      "fleet_mix_fps": round(mix, 2),
                      "fleet_mix_error_pct": round((mix / r.fps - 1.0) * 100, 1)})
    return every, mixes


TARGET_MEDIAN_PCT, TARGET_MAX_PCT = 15.0, 40.0  # issue 12: leave-one-out median and max |error|


def _verdict(ok: bool) -> str:
    return "OK  " if ok else "FAIL"


def target_lines(report: FitReport) -> list[str]:
    """The issue's targets, OK or FAIL, on the fitting points and on every published row."""
    s = report.as_dict()
    out = []
    rows = [("fitting points (leave-one-out)", int(s["points"]),  # type: ignore[call-overload]
             float(s["median_abs_err_loo_pct"]), float(s["max_abs_err_loo_pct"]))]  # type: ignore[arg-type]
    for label, excl in (("every published row", False), ("every row but the anchored ones", True)):
        e = report.every_row_summary(exclude_anchored=excl)
        if e["rows"]:
            rows.append((label, int(e["rows"]), float(e["median_abs_err_pct"]),  # type: ignore[arg-type]
                         float(e["max_abs_err_pct"])))  # type: ignore[arg-type]
    for label, n, med, mx in rows:
        out.append(f"{_verdict(med <= TARGET_MEDIAN_PCT)} median |error| <= {TARGET_MEDIAN_PCT:.0f} % "
                   f"and {_verdict(mx <= TARGET_MAX_PCT)} max <= {TARGET_MAX_PCT:.0f} % over {label} "
                   f"({n}): median {med:.1f} %, max {mx:.1f} %")
    return out


def every_row_lines(report: FitReport) -> list[str]:
    """Every published row (held out) and the pooled medians against their configurations."""
    e = report.every_row_summary()
    k = e["kinds"]
    out = [f"every published row ({e['rows']}: {k['fitted']} in fitting points, against their "  # type: ignore[index]
           f"point's leave-one-out prediction; {k['cross-check']} cross-checks, against the fit; "  # type: ignore[index]
           f"{k['anchored']} anchored, against their anchor shape before anchoring; "  # type: ignore[index]
           f"{len(report.mixes)} medians that name no core count are below, against the mix):",
           f"  {'device':18} {'benchmark':12} {'source':9} {'n':>4} {'kind':11} {'published':>9} "
           f"{'held out':>9} {'err%':>7}"]
    for r in sorted(report.every_row, key=lambda r: (str(r["device"]), str(r["benchmark"]))):
        n = "" if r["samples"] is None else str(r["samples"])
        flag = "  FAIL" if abs(float(r["held_out_error_pct"])) > TARGET_MAX_PCT else ""  # type: ignore[arg-type]
        out.append(f"  {r['device']:18} {r['benchmark']:12} {r['source']:9} {n:>4} {r['kind']:11} "
                   f"{r['published_fps']:9.1f} {r['held_out_fps']:9.1f} "
                   f"{r['held_out_error_pct']:+7.1f}{flag}")
    out.append("\nmedians that name no core count (cross-checks of the fleet mix): the configurations' "
               "predictions, an even split, and the default fleet's split (simulator.fleet."
               "split_pooled, fitted to the median, so its error is 0 when the median is in range):")
    for m in report.mixes:
        preds = ", ".join(f"{k} {v:.1f}" for k, v in m["predicted"].items())  # type: ignore[attr-defined]
        state = "in range" if m["in_range"] else "OUT OF RANGE of the configurations"
        out.append(f"  {m['holder']:14} n={m['samples']!s:4} published {m['published_fps']:7.1f}  "
                   f"[{preds}]  even split {m['even_split_fps']:.1f} ({m['even_split_error_pct']:+.1f} %)  "
                   f"fleet mix {m['fleet_mix_fps']:.1f} ({m['fleet_mix_error_pct']:+.1f} %)  {state}")
    return out
