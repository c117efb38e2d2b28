"""Every published benchmark row predicted as a user's phone would get it: through the resolver, from
the GPU string the row's devices report (the profile's first renderer string), with no device model.

Where the string resolves to the row's own profile, the prediction is the row's held-out figure of
the calibration (`FitReport.every_row`: a fitting point's leave-one-out prediction, a cross-check's
or an anchored row's as the calibration defines them); where it resolves elsewhere (another
configuration, a scaled or family neighbour, the default), the fitted model's prediction of that
profile. An aggregator median is predicted at the aggregate source's level. Grouped by the match
kind: what `exact`, `family`, `scaled` and `default` answers cost on published data, and which rows
the answers over-predict most (an over-prediction seeds a tier too high on every such phone)."""

from __future__ import annotations

import numpy as np

from device_profiles import match
from device_profiles.model import GpuProfile
from simulator.calibration import FitReport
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
            if m.profile.id == p.id and key in held:
                pred = held[key]
            else:
                pred = benchmark_fps(m.profile, refs[r.benchmark], report.params) * factor
            out.append({"profile": p.id, "string": text, "answer": m.profile.id, "kind": m.kind,
                        "benchmark": r.benchmark, "source": r.source_kind, "samples": r.samples,
                        "pooled": bool(r.pools), "published_fps": round(r.fps, 2),
                        "predicted_fps": round(pred, 2),
                        "error_pct": round((pred / r.fps - 1.0) * 100, 1)})
    return out


def per_kind(rows: list[dict[str, object]]) -> dict[str, dict[str, object]]:
    """Rows, median |error|, median signed error, max over- and under-prediction per match kind."""
    out: dict[str, dict[str, object]] = {}
    for kind in KINDS:
        e = np.array([float(r["error_pct"]) for r in rows if r["kind"] == kind])  # type: ignore[arg-type]
        out[kind] = {"rows": len(e)} | ({
            "median_abs_err_pct": round(float(np.median(np.abs(e))), 1),
            "median_err_pct": round(float(np.median(e)), 1),
            "max_over_pct": round(float(max(e.max(), 0.0)), 1),
            "max_under_pct": round(float(min(e.min(), 0.0)), 1),
            "within_30_pct": round(float(np.mean(np.abs(e) <= 30.0)) * 100, 1),
        } if len(e) else {})
    return out


def over_predictions(rows: list[dict[str, object]], n: int = 12) -> list[dict[str, object]]:
    """The largest over-predictions first."""
    over = [r for r in rows if float(r["error_pct"]) > 0]  # type: ignore[arg-type]
    return sorted(over, key=lambda r: -float(r["error_pct"]))[:n]  # type: ignore[arg-type]
