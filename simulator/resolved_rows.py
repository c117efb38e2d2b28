"""Every published benchmark row predicted as a user's phone would get it: through the resolver, from
the GPU string the row's devices report (the profile's first renderer string), with no device model.

Where the string resolves to the row's own profile, the prediction is the row's held-out figure of
the calibration (`FitReport.every_row`: a fitting point's leave-one-out prediction, a cross-check's
against the fit), or for an anchored profile's anchor row the shipped profile's (it is scaled to
that row: such rows are counted apart); where it resolves elsewhere (another
configuration, a scaled or family neighbour, the default), the fitted model's prediction of that
profile. An aggregator median is predicted at the aggregate source's level. Grouped by the match
kind: what `exact`, `family`, `scaled` and `default` answers cost on published data, and which rows
the answers over-predict most (an over-prediction seeds a tier too high on every such phone)."""

from __future__ import annotations

import numpy as np

from device_profiles import match
from device_profiles.matching import parse
from device_profiles.model import GpuProfile
from simulator.calibration import FitReport, row_kind
from simulator.cost_model import benchmark_fps
from simulator.workload import reference_workloads

KINDS = ("exact", "family", "scaled", "rule", "default")


def resolved_rows(report: FitReport, profiles: list[GpuProfile]) -> list[dict[str, object]]:
    """One dict per published row: its profile, the string, the answer, kind, published and
    predicted FPS and the error (%)."""
    held = {(str(r["device"]), str(r["benchmark"]), str(r["source"]), float(r["published_fps"])):  # type: ignore[arg-type]
            float(r["held_out_fps"]) for r in report.every_row}  # type: ignore[arg-type]
    refs = reference_workloads()
    out: list[dict[str, object]] = []
    for p in profiles:
        if not p.benchmarks or not p.renderer_strings:
            continue
        text = p.renderer_strings[0]
        m = match(text)
        for r in p.benchmarks:
            factor = report.params.source_factor.get(r.source_kind, 1.0)
            key = (p.id, r.benchmark, r.source_kind, round(r.fps, 2))
            if m.profile is None:  # an unsupported class: the benchmark is still measured
                continue
            own_anchor = m.profile.id == p.id and row_kind(p, r) == "anchored"
            if m.profile.id == p.id and key in held and not own_anchor:
                pred = held[key]
            else:  # the answer as shipped: an anchored profile reproduces its anchor row
                pred = benchmark_fps(m.profile, refs[r.benchmark], report.params) * factor
            out.append({"profile": p.id, "string": text, "answer": m.profile.id, "kind": m.kind,
                        "anchored": own_anchor,
                        "benchmark": r.benchmark, "source": r.source_kind, "samples": r.samples,
                        "pooled": bool(r.pools), "published_fps": round(r.fps, 2),
                        "predicted_fps": round(pred, 2),
                        "error_pct": round((pred / r.fps - 1.0) * 100, 1)})
    return out


def per_kind(rows: list[dict[str, object]]) -> dict[str, dict[str, object]]:
    """Rows, median |error|, median signed error, max over- and under-prediction per match kind,
    without the anchored profiles' own anchor rows (the shipped profile is scaled to them: they say
    nothing; the calibration's every-row figures hold them against their anchor shape)."""
    out: dict[str, dict[str, object]] = {}
    for kind in KINDS:
        e = np.array([float(r["error_pct"]) for r in rows if r["kind"] == kind  # type: ignore[arg-type]
                      and not r["anchored"]])
        out[kind] = {"rows": len(e), "anchored_left_out": sum(
            1 for r in rows if r["kind"] == kind and r["anchored"])} | ({
            "median_abs_err_pct": round(float(np.median(np.abs(e))), 1),
            "median_err_pct": round(float(np.median(e)), 1),
            "max_over_pct": round(float(max(e.max(), 0.0)), 1),
            "max_under_pct": round(float(min(e.min(), 0.0)), 1),
            "within_30_pct": round(float(np.mean(np.abs(e) <= 30.0)) * 100, 1),
        } if len(e) else {})
    return out


def over_predictions(rows: list[dict[str, object]], n: int = 12) -> list[dict[str, object]]:
    """The largest over-predictions first (anchor rows left out, as in per_kind)."""
    over = [r for r in rows if float(r["error_pct"]) > 0 and not r["anchored"]]  # type: ignore[arg-type]
    return sorted(over, key=lambda r: -float(r["error_pct"]))[:n]  # type: ignore[arg-type]


def profile_spread(report: FitReport, threshold_pct: float = 25.0) -> list[dict[str, object]]:
    """Each profile whose own rows are far off (held out) or disagree between benchmarks: its
    per-benchmark median error, the spread between them, and what the pattern points at."""
    by: dict[str, dict[str, list[float]]] = {}
    kinds: dict[str, set[str]] = {}
    for r in report.every_row:
        by.setdefault(str(r["device"]), {}).setdefault(str(r["benchmark"]), []).append(
            float(r["held_out_error_pct"]))  # type: ignore[arg-type]
        kinds.setdefault(str(r["device"]), set()).add(str(r["kind"]))
    out: list[dict[str, object]] = []
    for pid, benches in sorted(by.items()):
        med = {b: float(np.median(v)) for b, v in benches.items()}
        spread = max(med.values()) - min(med.values())
        worst = max(med.values(), key=abs)
        if abs(worst) <= threshold_pct and spread <= threshold_pct:
            continue
        if len(med) >= 2 and spread > threshold_pct:
            hi = max(med, key=med.__getitem__)
            why = (f"{hi} over the others by {spread:.0f} points: the balance of the rates is off "
                   + ("(T-Rex leans on texturing and fill: the texel rate or bandwidth)" if hi == "trex"
                      else "(Manhattan leans on ALU: the FLOPS)"))
        elif kinds[pid] == {"anchored"}:
            why = ("anchored: its anchor shape (an assumption) is that far off; the shipped rates are "
                   "scaled to reproduce the row")
        else:
            which = "every benchmark" if len(med) > 1 else "its one benchmark"
            why = (f"{which} {'over' if worst > 0 else 'under'}: the rates (specs) or the series "
                   f"efficiency are too {'high' if worst > 0 else 'low'}")
        out.append({"profile": pid, "median_error_pct": {b: round(v, 1) for b, v in sorted(med.items())},
                    "spread_pts": round(spread, 1), "diagnosis": why})
    return out


def sibling_spread(report: FitReport, profiles: list[GpuProfile]) -> list[dict[str, object]]:
    """For each model with several profiled configurations (Mali-G71 MP2/MP8/MP20): each
    configuration's cores and median held-out error over its own rows, and the spread between them
    (a per-core scaling that does not hold shows as configurations off in opposite directions)."""
    errs: dict[str, list[float]] = {}
    for r in report.every_row:
        errs.setdefault(str(r["device"]), []).append(float(r["held_out_error_pct"]))  # type: ignore[arg-type]
    models: dict[tuple[str, str], list[GpuProfile]] = {}
    for p in profiles:
        keys = {(k.family, k.model) for k in (parse(s) for s in p.renderer_strings) if k and k.model}
        for key in keys:
            models.setdefault(key, []).append(p)
    out: list[dict[str, object]] = []
    for (family, model), ps in sorted(models.items()):
        if len(ps) < 2:
            continue
        configs = {p.id: {"cores": p.core_count,
                          "median_error_pct": round(float(np.median(errs[p.id])), 1) if p.id in errs else None}
                   for p in sorted(ps, key=lambda q: (q.core_count or 0, q.id))}
        known = [c["median_error_pct"] for c in configs.values() if c["median_error_pct"] is not None]
        out.append({"model": f"{family} {model}", "configurations": configs,
                    "spread_pts": round(max(known) - min(known), 1) if len(known) >= 2 else None})  # type: ignore[type-var, operator]
    return out
