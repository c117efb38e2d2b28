"""What `fidelity workload fit` reports: per-row measured vs fitted vs leave-one-GPU-out with the
basis of the row's profile (`gpu.profile_basis`), the overall errors and the leave-one-GPU-out error
by basis, the factors with their bootstrap interval, and every profile's predicted FPS and tier
with the share on each tier per GPU model and by players (`simulator.fleet`'s default weights); the
tiers are the one tier rule's (`simulator.tier_rule.choose_tiers`, which `settings seed` and
`predict --workload` call too).

A censored row (at its frame cap) has an error only when the prediction falls short of it: a
prediction over the cap is what "at least the cap" says. Its bound *holds* when the prediction is
within CENSOR_FPS of the measured figure or above it.

Beside the fit's leave-one-GPU-out error stand the naive baselines' (`baselines`: the other GPUs'
median figure, the nearest measured phone and the mean over the phones scaled by the reference
benchmark), ranked with every nested model (`ranking`), so that a reader sees whether the fit knows
more than a guess a studio could make by hand: it "beats" them only when it beats every one. The
model selection (`job.select`) says which model was chosen and why; the bootstrap (over GPUs)
gives each identified factor an interval, each profile the share of refits that give it the same
tier, and the fleet's tier shares an interval.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from contracts.workload import Workload
from simulator.fit import baselines, solve
from simulator.fit.fleet import SocPrediction, tier_share, tier_share_interval, tier_stability
from simulator.fit.job import RELIABLE_WITHIN_POINTS, THERMAL_PASSES, FitResult, Selection
from simulator.fit.measurements import CENSOR_FPS, Measurement, MeasurementSet
from simulator.fit.model import FACTORS
from simulator.tier_rule import RULE, ProfilePrediction

# a fitted median |error| over twice the per-row scatter the fit assumes (solve.SIGMA_MEAS, 10 %)
# says the rows disagree with the model, not with each other's noise: the report warns
WARN_FITTED_MEDIAN_PCT = 20.0

def error_pct(pred: float, m: Measurement) -> float:
    e = 100.0 * (pred / m.fps - 1.0)
    return min(e, 0.0) if m.censored else e


def summary(preds: np.ndarray, rows: list[Measurement]) -> dict[str, float | int | None]:
    errs = np.array([abs(error_pct(float(p), m)) for p, m in zip(preds, rows, strict=True)
                     if not m.censored])
    cens = [(float(p), m) for p, m in zip(preds, rows, strict=True) if m.censored]
    return {
        "rows": len(errs),
        "median_abs_pct": round(float(np.median(errs)), 2) if len(errs) else None,
        "mean_abs_pct": round(float(np.mean(errs)), 2) if len(errs) else None,
        "max_abs_pct": round(float(np.max(errs)), 2) if len(errs) else None,
        "censored_rows": len(cens),
        "censored_bounds_held": sum(p >= m.fps - CENSOR_FPS for p, m in cens),
    }


def by_basis(preds: np.ndarray, rows: list[Measurement]) -> dict[str, dict[str, float | int | None]]:
    """The errors split by where the rows' profiles get their rates (`gpu.profile_basis`): a row
    the simulator mispredicts on a profile without results of its own is the profile's error as
    much as the game's."""
    out = {}
    for b in sorted({m.profile_basis for m in rows}):
        keep = [i for i, m in enumerate(rows) if m.profile_basis == b]
        out[b] = summary(preds[keep], [rows[i] for i in keep])
    return out


def player_share(w: Workload, preds: list[ProfilePrediction],
                 fleet: str = "default") -> dict[str, object]:
    """The share of *players* on each tier: the fleet's weights (`simulator.fleet`; the default
    fleet's are a proxy, GFXBench device entries) over the predicted profiles it lists."""
    from simulator.fleet import load_fleet

    f = load_fleet(fleet)
    shares = f.shares()
    on = np.zeros(len(w.tiers))
    for p in preds:
        on[p.tier] += shares.get(p.profile.id, 0.0)
    on /= max(float(on.sum()), 1e-12)
    return {"tier_share_players": {t.name: round(float(v), 4)
                                   for t, v in zip(w.tiers, on, strict=True)},
            "player_weights": {"fleet": f.name, "unit": f.unit, "proxy": f.proxy}}


def _r(x: float, nd: int = 1) -> float:
    return round(float(x), nd)


def skill(fit: dict[str, float | int | None],
          baseline: dict[str, float | int | None]) -> dict[str, object]:
    """The fit's leave-one-GPU-out median |error| against the constant predictor's."""
    f, b = fit["median_abs_pct"], baseline["median_abs_pct"]
    if f is None or b is None:
        return {"beats_constant_baseline": None, "median_abs_pct_fit": f,
                "median_abs_pct_baseline": b}
    return {"beats_constant_baseline": bool(f < b), "median_abs_pct_fit": f,
            "median_abs_pct_baseline": b}


def ranking(selection: Selection) -> list[dict[str, object]]:
    """Every candidate (the nested models and the naive guesses as candidates, kind "model" and
    "guess") and every baseline by leave-one-GPU-out median |error| (ties: the candidates in their
    order, then the baselines), with the chosen candidate marked; and, when computed, the
    selection itself left one GPU out (kind "selection", `job.nested_loo`): the chosen
    candidate's own error is the criterion it was chosen on, so it is optimistic by the choice."""
    rows = selection.fits[selection.chosen].rows
    entries = []
    for i, (name, f) in enumerate(selection.fits.items()):
        entries.append(({"name": name, "kind": "model" if f.model.guess is None else "guess",
                         "chosen": name == selection.chosen, **summary(f.loo_fps, rows)}, i))
    n = len(entries)
    for j, (name, v) in enumerate(selection.baselines.items()):
        entries.append(({"name": name, "kind": "baseline", "chosen": False,
                         "description": baselines.LABELS[name], **summary(v, rows)}, n + j))
    if selection.nested_fps is not None:
        entries.append(({"name": "selection", "kind": "selection", "chosen": False,
                         "description": NESTED_LABEL, **summary(selection.nested_fps, rows)},
                        n + len(selection.baselines)))

    def key(e: tuple[dict[str, object], int]) -> tuple[float, int]:
        m = e[0]["median_abs_pct"]
        return (float("inf") if m is None else float(m), e[1])  # type: ignore[arg-type]

    return [e for e, _ in sorted(entries, key=key)]


UNRELIABLE = ("NO MODEL COULD BE CHOSEN RELIABLY from so few GPUs: the selection, left one GPU "
              "out, is {nested:.1f} %, more than {points:g} point(s) worse than the best baseline ({best} "
              "{base:.1f} %); that baseline's error is the one to trust, not the chosen model's")
NESTED_LABEL = ("the selection itself, left one GPU out: each GPU predicted by the candidate "
                "chosen without it")


def versus_baselines(selection: Selection) -> dict[str, object]:
    """The chosen candidate against every baseline: it beats them only when it beats every one
    (a guess chosen ties its own baseline, so it does not); and the selection itself, left one GPU
    out, when computed."""
    rows = selection.fit.rows
    fit = summary(selection.fit.loo_fps, rows)["median_abs_pct"]
    per = {k: summary(v, rows)["median_abs_pct"] for k, v in selection.baselines.items()}
    known = {k: v for k, v in per.items() if v is not None}
    best = min(known, key=lambda k: known[k]) if known else None
    beats = None if fit is None or not known else all(float(fit) < float(v) for v in known.values())
    nested = None if selection.nested_fps is None else \
        summary(selection.nested_fps, rows)["median_abs_pct"]
    return {"beats_every_baseline": beats, "median_abs_pct_fit": fit,
            "best_baseline": best, "median_abs_pct_best_baseline": None if best is None else known[best],
            "beaten": sorted(k for k, v in known.items() if fit is not None and float(fit) < float(v)),
            "not_beaten": sorted(k for k, v in known.items() if fit is None or float(fit) >= float(v)),
            "chosen_is_guess": selection.fit.model.guess,
            "median_abs_pct_selection_nested": nested,
            "selection_nested_chose": selection.nested_chosen,
            "selection_reliable": selection.reliable,
            "trust": None if selection.reliable is None else
            "fit" if selection.reliable else "best_baseline"}


def build(ms: MeasurementSet, base: Workload, res: FitResult, workload: Workload,
          out: Path, preds: list[ProfilePrediction], seed: int,
          boot_tiers: np.ndarray | None = None, selection: Selection | None = None,
          soc_preds: list[SocPrediction] | None = None) -> dict[str, object]:
    """The whole report; `boot_tiers` (B, profiles) are the profiles' tiers under the bootstrap
    refits (`fleet.bootstrap_tiers`), None or empty without a bootstrap; `selection` the nested
    models and baselines `res` was chosen among (None: `res` alone, against the constant)."""
    rows = []
    base_preds = selection.baselines if selection is not None else {"constant": res.baseline_loo_fps}
    for i, (m, fit, loo, bl) in enumerate(zip(res.rows, res.fitted_fps, res.loo_fps,
                                              res.baseline_loo_fps, strict=True)):
        row = {
            "line": m.line, "gpu": m.gpu, "profile": m.profile.id,
            "profile_basis": m.profile_basis, "device": m.device,
            "soc": None if m.soc is None else m.soc.as_dict(),
            "resolution": list(m.resolution), "resolution_basis": m.resolution_basis,
            "tier": m.tier_name, "kind": m.kind, "minutes": m.minutes, "fps_cap": m.cap,
            "censored": m.censored, "measured_fps": m.fps,
            "fitted_fps": _r(fit, 2), "fitted_error_pct": _r(error_pct(fit, m), 2),
            "loo_fps": _r(loo, 2), "loo_error_pct": _r(error_pct(loo, m), 2),
            "baseline_loo_fps": _r(bl, 2), "baseline_loo_error_pct": _r(error_pct(bl, m), 2),
            "baselines_loo_fps": {k: _r(v[i], 2) for k, v in base_preds.items()},
        }
        if selection is not None:
            row["models_loo_fps"] = {k: _r(f.loo_fps[i], 2) for k, f in selection.fits.items()}
        rows.append(row)
    interval = res.interval()
    sol = res.solution
    factors = {}
    for i, k in enumerate(FACTORS):
        lo, hi = interval.get(k, (None, None))
        factors[k] = {
            "value": _r(getattr(res.factors, k), 4),
            "interval_68": None if lo is None else [_r(lo, 4), _r(hi, 4)],  # type: ignore[arg-type]
            "posterior_sd_log": _r(sol.posterior_sd[i], 4),
            "prior_sd_log": _r(sol.prior_sd[i], 4),
            "binds_rows": int(sol.binds[i]),
            "identified": bool(sol.identified[i]),
            # how many GPU-resampled refits identify it too: a factor one GPU alone pins is
            # identified in the refits that draw that GPU only
            "identified_in_bootstrap": None if not len(res.boot.x) else
            _r(res.boot.identified[:, i].mean(), 3),
        }
    identified = {k for k, f in factors.items() if f["identified"]}
    tiers = np.zeros((0, len(preds)), dtype=int) if boot_tiers is None else boot_tiers
    stable = tier_stability(preds, tiers)
    fleet = []
    for p, st in zip(preds, stable, strict=True):
        d = p.as_dict(workload)
        d["extrapolated"] = p.bound_by not in identified
        d["tier_stability"] = None if np.isnan(st) else _r(st, 3)
        fleet.append(d)
    fitted_err = summary(res.fitted_fps, res.rows)
    loo_err = summary(res.loo_fps, res.rows)
    baseline_err = summary(res.baseline_loo_fps, res.rows)
    warnings = list(ms.warnings)
    if fitted_err["median_abs_pct"] is not None and \
            float(fitted_err["median_abs_pct"]) > WARN_FITTED_MEDIAN_PCT:
        warnings.append(f"the fit misses its own rows by {fitted_err['median_abs_pct']} % on median "
                        f"(over {WARN_FITTED_MEDIAN_PCT:g} %, twice the scatter it assumes): the "
                        "model does not explain these figures, so read its predictions as rough")
    vs = skill(loo_err, baseline_err)
    if selection is not None:
        every = versus_baselines(selection)
        vs.update(every)
        if every["chosen_is_guess"] is not None:
            f = selection.fit
            form = summary(f.fitted_fps, res.rows if f.guess_fps is None else
                           [dataclasses.replace(m, fps=float(g), censored=False)
                            for m, g in zip(res.rows, f.guess_fps, strict=True)])
            warnings.append(
                f"the chosen model is the naive guess {selection.chosen!r}: no fitted model beats "
                "it by more than the standard error of the difference on these figures. The file "
                "written is its workload form (the benchmark's ladder at one level), which plays "
                f"the guess's own predictions of the measured rows within "
                f"{form['median_abs_pct']} % on median (max {form['max_abs_pct']} %)")
        if every["beats_every_baseline"] is False:
            warnings.append(
                f"leave one GPU out, the fit ({every['median_abs_pct_fit']} %) does not beat every "
                f"baseline: not {', '.join(every['not_beaten'])} (best: {every['best_baseline']}, "
                f"{every['median_abs_pct_best_baseline']} %)"
                + ("; nor the constant predictor (the other GPUs' median figure, capped)"
                   if vs["beats_constant_baseline"] is False else ""))
    elif vs["beats_constant_baseline"] is False:
        warnings.append(f"leave one GPU out, the fit ({vs['median_abs_pct_fit']} %) does not beat "
                        f"the constant predictor ({vs['median_abs_pct_baseline']} %: the other "
                        "GPUs' median figure, capped)")
    no_soc = sorted({m.gpu for m in res.rows if m.soc is None})
    if no_soc:
        warnings.append("no SoC the SoC table knows, so costed on the profile's own CPU and "
                        "clock (as the fleet is): " + ", ".join(no_soc))
    return {
        "game": ms.game,
        "measurements": ms.source,
        "base": base.name,
        "workload": {"name": workload.name, "path": str(out)},
        "gpus": ms.gpus,
        "rows": rows,
        "skipped": [{"line": s.line, "gpu": s.gpu, "reason": s.reason} for s in ms.skipped],
        "warnings": warnings,
        "factors": factors,
        "error": {"fitted": fitted_err,
                  "leave_one_gpu_out": loo_err,
                  "leave_one_gpu_out_by_profile_basis": by_basis(res.loo_fps, res.rows),
                  "constant_baseline_leave_one_gpu_out": baseline_err,
                  "baselines_leave_one_gpu_out": {k: summary(v, res.rows)
                                                  for k, v in base_preds.items()},
                  "skill": vs},
        "ranking": None if selection is None else ranking(selection),
        "model_selection": None if selection is None else {
            "chosen": selection.chosen, "description": res.model.description,
            "reason": selection.reason,
            "rule": "the one-standard-error rule (Breiman et al. 1984, section 3.4.3; Hastie, "
                    "Tibshirani and Friedman, The Elements of Statistical Learning, 2nd ed., "
                    "section 7.10), fixed a priori: of the candidates ordered simplest first (the "
                    "constant, the mean ratio guess, the fitted models by parameters, the nearest "
                    "phone's ratio: one level per GPU), the first whose leave-one-GPU-out median "
                    "|error| is within one standard error (GPUs resampled) of the lowest",
            "reliable": selection.reliable,
            "selection_nested": None if selection.nested_fps is None else {
                "description": NESTED_LABEL,
                "leave_one_gpu_out": summary(selection.nested_fps, res.rows),
                "chosen_without": selection.nested_chosen},
            "models": {k: {"description": f.model.description,
                           "parameters": len(ms.gpus) if f.model.per_gpu else f.model.parameters,
                           "guess": f.model.guess,
                           "leave_one_gpu_out": summary(f.loo_fps, res.rows),
                           "fitted": summary(f.fitted_fps, res.rows),
                           "factors": {n: _r(v, 4) for n, v in f.factors.as_dict().items()},
                           "frame_limit_fps": f.limit_fps,
                           "standard_error": None if k not in selection.se
                           else _r(selection.se[k], 2)}
                       for k, f in selection.fits.items()}},
        "fleet_socs": [p.as_dict(workload) for p in (soc_preds or [])],
        "loo_factors": {g: {k: _r(v, 4) for k, v in f.as_dict().items()}
                        for g, f in res.loo_factors.items()},
        "fleet": fleet,
        "tier_rule": RULE,
        "tier_share": tier_share(workload, preds),
        "tier_share_interval_68": {k: list(v) for k, v in
                                   tier_share_interval(workload, tiers).items()} or None,
        **player_share(workload, preds),
        "model": {
            "sigma_meas_log": solve.SIGMA_MEAS, "sigma_shape_log": solve.SIGMA_SHAPE,
            "sigma_level_log": solve.SIGMA_LEVEL, "sigma_cpu_log": solve.SIGMA_CPU,
            "censor_within_fps": CENSOR_FPS, "bootstrap_samples": len(res.boot.x),
            "bootstrap": "over GPUs (each drawn GPU brings all its rows)",
            "bootstrap_gpus_per_sample_median": None if not len(res.boot.x) else
            float(np.median(res.boot.gpus)),
            "thermal_passes": THERMAL_PASSES, "seed": seed,
        },
    }


_BASIS = {"benchmarks": "bench", "anchored": "anch", "specs": "specs", "scaled": "scaled"}


def _fmt_err(r: dict, key: str) -> str:
    pred = r["fitted_fps"] if key == "fitted_error_pct" else r["loo_fps"]
    if r["censored"] and pred >= r["measured_fps"] - CENSOR_FPS:
        return "held"  # a bound the prediction satisfies
    return f"{r[key]:+.1f}"


def text(rep: dict[str, object]) -> str:
    rows: list[dict] = rep["rows"]  # type: ignore[assignment]
    out = []
    title = rep["game"] or Path(str(rep["measurements"])).name
    out.append(f"{title}: {len(rows)} measurements on {len(rep['gpus'])} GPUs "  # type: ignore[arg-type]
               f"({rep['measurements']}), base {rep['base']}")
    skipped: list[dict] = rep["skipped"]  # type: ignore[assignment]
    if skipped:
        out.append(f"skipped {len(skipped)} rows: " + "; ".join(
            f"line {s['line']} {s['gpu']} ({s['reason']})" for s in skipped))
    warnings: list[str] = rep["warnings"]  # type: ignore[assignment]
    for w in warnings:
        out.append(f"warning: {w}")
    out.append("")
    out.append(f"{'line':>4} {'profile':17} {'basis':6} {'device':22} {'kind':9} {'tier':8} {'cap':>4} "
               f"{'meas.':>6} {'fitted':>6} {'err%':>6} {'LOO':>6} {'LOO%':>6}")
    for r in rows:
        kind = r["kind"] + (f" {r['minutes']:g}m" if r["minutes"] else "")
        cap = f"{r['fps_cap']:g}" if r["fps_cap"] else "-"
        meas = f"{r['measured_fps']:.1f}" + ("+" if r["censored"] else "")
        out.append(f"{r['line']:>4} {r['profile']:17} {_BASIS[r['profile_basis']]:6} "
                   f"{r['device'][:22]:22} {kind:9} "
                   f"{r['tier'][:8]:8} {cap:>4} {meas:>6} {r['fitted_fps']:6.1f} "
                   f"{_fmt_err(r, 'fitted_error_pct'):>6} {r['loo_fps']:6.1f} "
                   f"{_fmt_err(r, 'loo_error_pct'):>6}")
    out.append(f"(+ = at the frame cap: a lower bound, held when predicted within {CENSOR_FPS:g} "
               "FPS of it or above; basis = the profile's rates: bench = its own benchmark results, "
               "anch = one aggregator median, specs = specs alone, scaled = a sibling x cores)")
    err: dict[str, dict] = rep["error"]  # type: ignore[assignment]
    for label, key in (("fitted", "fitted"), ("leave-one-GPU-out", "leave_one_gpu_out")):
        e = err[key]
        med = "-" if e["median_abs_pct"] is None else f"{e['median_abs_pct']:.1f} %"
        mx = "-" if e["max_abs_pct"] is None else f"{e['max_abs_pct']:.1f} %"
        mean = "-" if e["mean_abs_pct"] is None else f"{e['mean_abs_pct']:.1f} %"
        out.append(f"{label:18} median |error| {med} (mean {mean}, max {mx}) over "
                   f"{e['rows']} rows; censored bounds held {e['censored_bounds_held']} of "
                   f"{e['censored_rows']}")
    b = err["constant_baseline_leave_one_gpu_out"]
    ranked: list[dict] | None = rep.get("ranking")  # type: ignore[assignment]
    if ranked:
        vs = err["skill"]
        sel: dict = rep["model_selection"]  # type: ignore[assignment]
        out.append(f"model chosen: {sel['chosen']} ({sel['description']}); {sel['reason']}")
        out.append("ranked by leave-one-GPU-out median |error| (every model and baseline left one "
                   "GPU out the same way; baselines capped at each row's cap):")
        for e in ranked:
            med = "-" if e["median_abs_pct"] is None else f"{e['median_abs_pct']:5.1f} %"
            mx = "-" if e["max_abs_pct"] is None else f"{e['max_abs_pct']:.1f} %"
            what = e.get("description") or (
                f"model, {sel['models'][e['name']]['parameters']} parameter(s)"
                if e["kind"] == "model" else "the baseline's guess as a candidate, written as the "
                "benchmark's ladder at one level")
            mark = "  <- chosen" if e["chosen"] else ""
            out.append(f"  {e['name']:14} {med} (max {mx:>8})  {what}{mark}")
        if vs["beats_every_baseline"] is not None:
            out.append("the fit beats every baseline" if vs["beats_every_baseline"] else
                       f"the fit does NOT beat every baseline (not {', '.join(vs['not_beaten'])})")
        if vs.get("median_abs_pct_selection_nested") is None:
            out.append("(the chosen model's error is the one it was chosen on, optimistic by the "
                       "choice: --nested judges the selection itself, left one GPU out)")
        elif vs.get("selection_reliable") is False:
            out.append(UNRELIABLE.format(
                nested=vs["median_abs_pct_selection_nested"], points=RELIABLE_WITHIN_POINTS,
                best=vs["best_baseline"],
                base=vs["median_abs_pct_best_baseline"]))
    elif b["median_abs_pct"] is not None:
        vs = err["skill"]
        verdict = "the fit beats it" if vs["beats_constant_baseline"] else \
            "the fit does NOT beat it"
        out.append(f"{'constant baseline':18} median |error| {b['median_abs_pct']:.1f} % (max "
                   f"{b['max_abs_pct']:.1f} %) over {b['rows']} rows, left one GPU out: each GPU "
                   f"predicted at the others' median figure, capped; {verdict}")
    basis: dict[str, dict] = err["leave_one_gpu_out_by_profile_basis"]
    out.append("  by profile basis: " + "; ".join(
        f"{_BASIS[b]} {e['median_abs_pct']:.1f} % over {e['rows']}" if e["rows"] else
        f"{_BASIS[b]} - (censored only)" for b, e in basis.items()))
    out.append("")
    model: dict[str, object] = rep["model"]  # type: ignore[assignment]
    out.append(f"factors (x the base's limits; 68 % interval of {model['bootstrap_samples']} "
               "refits on GPUs drawn with replacement, for the identified ones only; identified = "
               "binds some uncensored row and the data narrow it to under half its prior):")
    factors: dict[str, dict] = rep["factors"]  # type: ignore[assignment]
    for k, f in factors.items():
        iv = f["interval_68"]
        ivs = f"[{iv[0]:.2f}, {iv[1]:.2f}]" if iv else "-"
        how = "identified" if f["identified"] else (
            "not identified, binds no uncensored row: only bounded" if not f["binds_rows"]
            else "not identified: held by its prior")
        if f["identified_in_bootstrap"] is not None:
            how += f"; identified in {100 * f['identified_in_bootstrap']:.0f} % of the refits"
        out.append(f"  {k:4} {f['value']:8.2f} {ivs:>16}  sd(log) {f['posterior_sd_log']:.2f}  "
                   f"binds {f['binds_rows']:2} rows  {how}")
    out.append("")
    fleet: list[dict] = rep["fleet"]  # type: ignore[assignment]
    top = list(fleet[0]["peak_fps"])[-1] if fleet else ""
    out.append(f"every profile: {top} FPS cold / settled, the tier rule's target and tier (the "
               "talk's 1.3 x target margin on settled FPS: what `fidelity settings seed` serves), the "
               "share of bootstrap refits giving the same tier, what bounds it (* = a factor the "
               "data do not identify)")
    for p in fleet:
        flag = "" if p["holds_margin"] else " (below 1.3 x target even at the lowest tier)"
        st = "-" if p["tier_stability"] is None else f"{100 * p['tier_stability']:.0f} %"
        out.append(f"  {p['profile']:22} {p['peak_fps'][top]:7.1f} {p['settled_fps'][top]:7.1f} "
                   f"{p['target_fps']:4} {p['tier']:>9} {st:>6}  {p['bound_by']}"
                   f"{'*' if p['extrapolated'] else ''}{flag}")
    socs: list[dict] = rep.get("fleet_socs") or []  # type: ignore[assignment]
    apart = [p for p in socs if p["differs_from_profile"]]
    if socs:
        out.append(f"per SoC ({len(socs)} SoCs with a clock or CPU figure; {len(apart)} get another "
                   "tier or target than their GPU's profile, listed; the rest are in --json):")
        for p in apart:
            lvl = p["soc_level"]
            kept = f"; kept: {'; '.join(lvl['defaults_kept'])}" if lvl["defaults_kept"] else ""
            out.append(f"  {p['profile']:22} {p['soc'][:22]:22} {p['peak_fps'][top]:7.1f} "
                       f"{p['settled_fps'][top]:7.1f} {p['target_fps']:4} {p['tier']:>9}  "
                       f"{p['bound_by']} (GPU clock x{lvl['gpu_clock_ratio']:.2f}, CPU time "
                       f"x{lvl['cpu_time_ratio']:.2f}{kept})")
    share: dict[str, float] = rep["tier_share"]  # type: ignore[assignment]
    iv: dict[str, list[float]] | None = rep["tier_share_interval_68"]  # type: ignore[assignment]
    out.append("fleet on each tier (per GPU model; 68 % bootstrap interval): " + ", ".join(
        f"{k} {100 * v:.0f} %" + (f" [{100 * iv[k][0]:.0f}, {100 * iv[k][1]:.0f}]" if iv else "")
        for k, v in share.items()))
    players: dict[str, float] = rep["tier_share_players"]  # type: ignore[assignment]
    pw: dict[str, object] = rep["player_weights"]  # type: ignore[assignment]
    out.append(f"  by players (fleet {pw['fleet']!r}, weights: {pw['unit']}"
               f"{', a proxy' if pw['proxy'] else ''}): " + ", ".join(
                   f"{k} {100 * v:.0f} %" for k, v in players.items()))
    wl: dict[str, str] = rep["workload"]  # type: ignore[assignment]
    out.append(f"workload {wl['name']!r} written to {wl['path']}")
    return "\n".join(out)
