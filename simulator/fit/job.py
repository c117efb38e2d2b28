"""One fit from start to end: the rows' design, the fit alternating with the thermal simulation,
leave-one-GPU-out (with the baselines it must beat, `baselines`), the bootstrap over GPUs; and the
choice among the nested models (`select`)."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from contracts.workload import Workload
from simulator.cost_model import CostParams
from simulator.fit import baselines, solve, trajectory
from simulator.fit.measurements import Measurement
from simulator.fit.model import (
    CHOICES,
    FACTORS,
    FULL,
    Design,
    Factors,
    Model,
    benchmark_ladder,
    design,
    peak_weights,
)

THERMAL_PASSES = 2  # refits after re-simulating the sessions (Genshin: factors move < 1 % after the first)
CANDIDATES = 3  # cold-start optima followed through the thermal alternation


@dataclass(frozen=True)
class FitResult:
    rows: list[Measurement]
    design: Design
    weights: np.ndarray  # (R, S) time at each DVFS step, at the fitted factors
    solution: solve.Solution
    fitted_fps: np.ndarray  # (R,)
    loo_fps: np.ndarray  # (R,) each GPU's rows predicted by the fit without that GPU
    loo_factors: dict[str, Factors]  # per held-out profile id
    boot: solve.Bootstrap  # refits on resampled GPUs
    baseline_loo_fps: np.ndarray  # (R,) the constant predictor, left one GPU out (`constant_loo`)
    model: Model = FULL
    limit_fps: float | None = None  # the fitted frame limit of rows without a cap (`Model.limit`)
    loo_limits: dict[str, float] = dataclasses.field(default_factory=dict)
    # a guess's own predictions of the rows from every row, which its written form was fitted to
    # (`guess_fit`); None for a fitted model
    guess_fps: np.ndarray | None = None

    @property
    def factors(self) -> Factors:
        return Factors.from_log(self.solution.x)

    def interval(self, lo: float = 16.0, hi: float = 84.0) -> dict[str, tuple[float, float]]:
        """Bootstrap percentile interval (68 % by default) of each factor the fit identifies. A
        factor the data do not identify has none: its refits only say where the prior and the
        starting point left it (the CPU factor of a GPU-bound game came out [1.00, 1.00]), which
        is no statement about the game."""
        if not len(self.boot.x):
            return {}
        q = np.exp(np.percentile(self.boot.x, [lo, hi], axis=0))
        return {k: (float(q[0, i]), float(q[1, i])) for i, k in enumerate(FACTORS)
                if self.solution.identified[i]}


def _arrays(rows: list[Measurement]) -> tuple[np.ndarray, np.ndarray]:
    return np.array([m.fps for m in rows]), np.array([m.censored for m in rows])


def constant_loo(rows: list[Measurement]) -> np.ndarray:
    """The trivial predictor a fit must beat, left one GPU out like the fit: each GPU's rows are
    predicted as min(their cap, the median of the other GPUs' figures), whatever the GPU. On a
    capped game where most phones sit near the cap this is hard to beat (Genshin: 60 FPS for every
    row is within 18 % on median)."""
    return baselines.constant(rows)


def limit_candidates(rows: list[Measurement]) -> list[float]:
    """The frame limits a `limit` model profiles over: none, and every uncensored figure (the
    level a game's frame limiter puts its figures at: a limiter the source did not state, or a
    stated cap that phones able to hold it still average under, by frame pacing and spikes)."""
    free = sorted({round(m.fps, 1) for m in rows if not m.censored})
    return [np.inf, *free]


def with_limit(d: Design, rows: list[Measurement], limit: float) -> Design:
    """The design with every uncensored row's cap at most `limit` (a row at its stated cap is a
    bound at that cap, whatever the limit)."""
    cap = np.array([m.cap if m.censored and m.cap is not None else
                    (limit if m.cap is None else min(m.cap, limit)) for m in rows], dtype=float)
    return dataclasses.replace(d, cap=cap)


def steps(rows: list[Measurement], bootstrap: int) -> int:
    """Units of work `fit_rows` reports to `progress`."""
    return 1 + THERMAL_PASSES + len({m.profile.id for m in rows}) + bootstrap


def fit_rows(rows: list[Measurement], base: Workload, params: CostParams, *, seed: int = 0,
             bootstrap: int = 200, progress: Callable[[int], None] | None = None,
             model: Model = FULL) -> FitResult:
    d = design(rows, base, params)
    fps, cens = _arrays(rows)
    limits = limit_candidates(rows) if model.limit else [np.inf]

    def at_limit(w: np.ndarray, counts: np.ndarray | None = None, x0: np.ndarray | None = None,
                 ) -> tuple[float, Design, solve.Solution]:
        """The frame limit (of the rows that state no cap) that fits best, profiled over
        `limits`, with its design and solution."""
        found = []
        for lim in limits:
            dl = with_limit(d, rows, lim)
            found.append((solve.solve(dl, w, fps, cens, counts, x0=x0, model=model), lim, dl))
        sol, lim, dl = min(found, key=lambda t: t[0].cost)
        return lim, dl, sol

    if model.limit:
        limit, d, _ = at_limit(peak_weights(d))
    else:
        limit = np.inf

    def weights_at(gpu: np.ndarray, cpu: np.ndarray) -> np.ndarray:
        return trajectory.step_weights(rows, d, gpu, cpu, base, params, seed)

    tick = progress or (lambda n: None)
    # The thermal side moves with the factors (a CPU-bound game leaves the GPU idle and cool, a
    # GPU-bound one throttles), so the cheapest optimum on cold starts alone need not stay the
    # cheapest once the sessions are simulated at it (Genshin: a CPU-bound game at x4.8 won on
    # cold clocks, and lost to the GPU-bound one, 47.2 against 39.5, once each was costed on its
    # own thermal trajectory). Each of the CANDIDATES cheapest cold optima is followed through the
    # alternation (searching again on the sessions it simulates), and the cheapest at the end,
    # each costed on its own trajectory, wins.
    cold = solve.local_optima(d, peak_weights(d), fps, cens, model=model)[:CANDIDATES]
    tick(1)
    best: tuple[solve.Solution, np.ndarray] | None = None
    for k, sol in enumerate(cold):
        w = peak_weights(d)
        for _ in range(THERMAL_PASSES):
            w = weights_at(d.gpu_ms(sol.x), d.frame_cpu_ms(sol.x))
            sol = solve.solve(d, w, fps, cens, x0=sol.x, model=model)
            if k == 0:
                tick(1)
        if best is None or sol.cost < best[0].cost:
            best = (sol, w)
    assert best is not None
    sol, w = best
    if model.limit:  # the limit again, on the simulated sessions
        limit, d, sol = at_limit(w, x0=sol.x)

    # leave one GPU out: refit without its rows, then simulate its sessions with that fit
    groups = sorted({m.profile.id for m in rows})
    loo_x: dict[str, np.ndarray] = {}
    loo_d: dict[str, Design] = {}
    loo_limit: dict[str, float] = {}
    gpu_loo = np.zeros_like(d.cfrac)
    cpu_loo = np.zeros(len(rows))
    for g in groups:
        held = np.array([m.profile.id == g for m in rows])
        if held.all():
            x, dg, lim = np.zeros(len(FACTORS)), d, limit  # nothing left to fit on: the base
        elif model.limit:
            lim, dg, s_g = at_limit(w, counts=(~held).astype(float))
            x = s_g.x
        else:
            dg, lim = d, limit
            x = solve.solve(d, w, fps, cens, counts=(~held).astype(float), model=model).x
        loo_x[g], loo_d[g], loo_limit[g] = x, dg, lim
        gpu_loo[held] = d.gpu_ms(x)[held]
        cpu_loo[held] = d.frame_cpu_ms(x)[held]
        tick(1)
    w_loo = weights_at(gpu_loo, cpu_loo)
    by_gpu = {g: loo_d[g].predict(x, w_loo) for g, x in loo_x.items()}
    loo = np.array([by_gpu[m.profile.id][i] for i, m in enumerate(rows)])

    res = FitResult(rows=rows, design=d, weights=w, solution=sol,
                    fitted_fps=d.predict(sol.x, w), loo_fps=loo,
                    loo_factors={g: Factors.from_log(x) for g, x in loo_x.items()},
                    boot=solve.bootstrap(d, w, fps, cens, np.zeros(0, dtype=int), sol.x, 0, seed,
                                         model=model),
                    baseline_loo_fps=constant_loo(rows), model=model,
                    limit_fps=None if not np.isfinite(limit) else float(limit),
                    loo_limits={g: float(v) for g, v in loo_limit.items()})
    return with_bootstrap(res, bootstrap, seed, tick) if bootstrap else res


def guess_fit(rows: list[Measurement], base: Workload, params: CostParams, model: Model, *,
              seed: int = 0) -> FitResult:
    """A naive guess (`model.guess`, one of `baselines.NAMES`) as a candidate model. Left one GPU
    out it predicts exactly as the baseline does. Its workload form is `base` (the benchmark's
    ladder) at the one level (`model.expand`) that plays the guess's predictions of the measured
    rows from every row (`baselines.predict(..., leave_out=False)`) best, on the rows' own
    simulated sessions, as a fit plays measured figures: the file a studio gets when it takes the
    guess. Nothing in it is fitted to the figures themselves, so no factor is identified and it
    has no bootstrap; `fitted_fps` are what the file plays on the rows (beside `guess_fps`, what
    the guess says), so the report shows how far the file is from the guess and from the data."""
    assert model.guess is not None
    d = design(rows, base, params)
    target = baselines.predict(model.guess, rows, params, leave_out=False)
    free = np.zeros(len(rows), dtype=bool)  # the guess's figures are targets, not bounds
    sol = solve.solve(d, peak_weights(d), target, free, model=model)
    w = peak_weights(d)
    for _ in range(THERMAL_PASSES):
        w = trajectory.step_weights(rows, d, d.gpu_ms(sol.x), d.frame_cpu_ms(sol.x), base, params,
                                    seed)
        sol = solve.solve(d, w, target, free, x0=sol.x, model=model)
    sol = dataclasses.replace(sol, free=np.zeros(len(FACTORS), dtype=bool))
    fps, cens = _arrays(rows)
    return FitResult(rows=rows, design=d, weights=w, solution=sol, fitted_fps=d.predict(sol.x, w),
                     loo_fps=baselines.predict(model.guess, rows, params), loo_factors={},
                     boot=solve.bootstrap(d, w, fps, cens, np.zeros(0, dtype=int), sol.x, 0, seed,
                                          model=model),
                     baseline_loo_fps=constant_loo(rows), model=model, guess_fps=target)


def with_bootstrap(res: FitResult, samples: int, seed: int,
                   progress: Callable[[int], None] | None = None) -> FitResult:
    """The fit with `samples` bootstrap refits of its model (over GPUs) at its thermal weights (a
    guess has none: nothing in it is fitted to the figures)."""
    if res.model.guess is not None:
        if progress is not None:
            progress(samples)
        return res
    fps, cens = _arrays(res.rows)
    groups = sorted({m.profile.id for m in res.rows})
    group_of = np.array([groups.index(m.profile.id) for m in res.rows])
    boot = solve.bootstrap(res.design, res.weights, fps, cens, group_of, res.solution.x, samples,
                           seed, progress, model=res.model)
    return dataclasses.replace(res, boot=boot)


# -- choosing among the nested models --------------------------------------------------------
SELECTION_BOOTSTRAP = 1000  # GPU resamples of the LOO errors for each candidate's standard error
# the selection, left one GPU out, further than this above the best baseline's median |error|
# (points): no model could be chosen reliably from so few GPUs, and the baseline is the figure to
# trust (the bench's tolerance, issue 27's done-when)
RELIABLE_WITHIN_POINTS = 1.0


def loo_abs_errors(preds: np.ndarray, rows: list[Measurement]) -> np.ndarray:
    """|error| % of each uncensored row's prediction (NaN for censored rows, which the medians
    leave out, as the report's do)."""
    return np.array([np.nan if m.censored else abs(100.0 * (float(p) / m.fps - 1.0))
                     for p, m in zip(preds, rows, strict=True)])


def _median(e: np.ndarray) -> float:
    v = e[~np.isnan(e)]
    return float(np.median(v)) if len(v) else float("nan")


def _resampled_medians(e: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """The median of `e` (R,) repeated `counts` (B, R) times, per resample (B,), NaN rows left
    out; NaN where a resample holds none: `np.median` of each multiset, without building it."""
    ok = ~np.isnan(e)
    order = np.argsort(np.where(ok, e, np.inf), kind="stable")
    v = np.where(ok, e, 0.0)[order]
    w = np.where(ok, counts, 0)[:, order]
    cw = np.cumsum(w, axis=1)
    n = cw[:, -1]
    lo = (cw > ((n - 1) // 2)[:, None]).argmax(axis=1)
    hi = (cw > (n // 2)[:, None]).argmax(axis=1)
    return np.where(n > 0, 0.5 * (v[lo] + v[hi]), np.nan)


def gpu_resample_counts(rows: list[Measurement], seed: int = 0,
                        samples: int = SELECTION_BOOTSTRAP) -> np.ndarray:
    """(B, R): how many times each row is in each of `samples` resamples of the GPUs with
    replacement, each drawn GPU bringing all its rows, as the fit's own bootstrap draws them (a
    GPU's rows share its profile's error)."""
    gpus = sorted({m.profile.id for m in rows})
    of = np.array([gpus.index(m.profile.id) for m in rows])
    rng = np.random.default_rng(seed)
    drawn = np.array([np.bincount(rng.integers(0, len(gpus), len(gpus)), minlength=len(gpus))
                      for _ in range(samples)])
    return drawn[:, of]


def median_se(e: np.ndarray, counts: np.ndarray) -> float:
    """Standard error of the median of the |errors| `e` (R,) over the left-out GPUs: the standard
    deviation of the median over the GPU resamples `counts` (`gpu_resample_counts`). A median is
    no mean of per-GPU errors, so it has no closed-form standard error; the bootstrap over the
    folds is the textbook estimate of one (Efron and Tibshirani, An Introduction to the Bootstrap,
    1993; ESL section 7.11)."""
    meds = _resampled_medians(np.asarray(e, dtype=float), counts)
    meds = meds[np.isfinite(meds)]
    return float(np.std(meds, ddof=1)) if len(meds) > 1 else float("inf")


@dataclass(frozen=True)
class Selection:
    fits: dict[str, FitResult]  # every candidate's fit, by name (CHOICES order)
    chosen: str
    reason: str
    scores: dict[str, float]  # leave-one-GPU-out median |error| %, per model
    se: dict[str, float]  # each candidate's standard error of its score, over the left-out GPUs
    baselines: dict[str, np.ndarray]  # every baseline's leave-one-GPU-out prediction, by name
    baseline_scores: dict[str, float]
    bases: dict[str, Workload]  # the ladder each model scales, by name
    # the selection itself left one GPU out (`nested_loo`): each GPU's rows predicted by the
    # candidate a selection without that GPU chose; None when not computed
    nested_fps: np.ndarray | None = None
    nested_chosen: dict[str, str] | None = None

    @property
    def fit(self) -> FitResult:
        return self.fits[self.chosen]

    @property
    def base(self) -> Workload:
        return self.bases[self.chosen]

    @property
    def nested_score(self) -> float | None:
        """The selection's own leave-one-GPU-out median |error| (`nested_loo`), when computed."""
        if self.nested_fps is None:
            return None
        return _median(loo_abs_errors(self.nested_fps, self.fit.rows))

    @property
    def reliable(self) -> bool | None:
        """Whether the selection, judged left one GPU out, comes within RELIABLE_WITHIN_POINTS of
        the best baseline or better (None when not judged, `nested`). False: on these GPUs no
        model could be chosen reliably, and the best baseline's error is the figure to trust."""
        nested = self.nested_score
        known = [v for v in self.baseline_scores.values() if np.isfinite(v)]
        if nested is None or not np.isfinite(nested) or not known:
            return None
        return bool(nested <= min(known) + RELIABLE_WITHIN_POINTS)


def choose(errs: dict[str, np.ndarray], rows: list[Measurement], seed: int = 0,
           ) -> tuple[str, str, dict[str, float]]:
    """The one-standard-error rule on each candidate's leave-one-GPU-out |errors| (`errs`, in
    `model.CHOICES` order: simplest first): (chosen, why, each candidate's standard error).

    Each candidate's error is its median |error| % over the uncensored rows, each GPU predicted
    without its own rows; its standard error is over the left-out GPUs (`median_se`, every
    candidate on the same resamples). The chosen candidate is the simplest whose error is within
    one standard error of the lowest error (the lowest's own standard error): the
    "one-standard-error rule" of Breiman, Friedman, Olshen and Stone, Classification and
    Regression Trees (1984), section 3.4.3, and Hastie, Tibshirani and Friedman, The Elements of
    Statistical Learning, 2nd ed. (2009), section 7.10. Why: on a few GPUs the differences
    between candidates' errors are mostly noise of which GPUs were measured, the lowest of eight
    noisy errors is optimistic, and a simpler candidate within that noise predicts a new phone no
    worse on average while being less able to follow the noise. Fixed a priori (the rule, the
    order of `model.CHOICES`, one standard error), with nothing after it: no candidate is taken
    for scoring lowest, and the baselines play no part beyond being candidates."""
    names = list(errs)
    scores = {k: _median(e) for k, e in errs.items()}
    counts = gpu_resample_counts(rows, seed)
    se = {k: median_se(e, counts) for k, e in errs.items()}

    def score(k: str) -> float:
        return scores[k] if np.isfinite(scores[k]) else float("inf")

    best = min(names, key=lambda k: (score(k), names.index(k)))
    bound = score(best) + se[best]
    chosen = next(k for k in names if score(k) <= bound)
    within = [k for k in names if score(k) <= bound]
    reason = (f"one-standard-error rule: lowest error {best} {scores[best]:.1f} % (standard error "
              f"{se[best]:.1f} points over the left-out GPUs), so candidates at or under "
              f"{bound:.1f} % are within one standard error: {', '.join(within)}; the simplest of "
              f"them is {chosen} ({scores[chosen]:.1f} %)")
    return chosen, reason, se


def select(rows: list[Measurement], base: Workload, params: CostParams, *, seed: int = 0,
           bootstrap: int = 100, progress: Callable[[int], None] | None = None,
           models: tuple[Model, ...] = CHOICES, nested: bool = False) -> Selection:
    """Fit every candidate (the naive guesses and the nested models, `model.CHOICES`), judge each
    by its leave-one-GPU-out median |error| and its standard error over the left-out GPUs, and
    choose by the one-standard-error rule (`choose`): the simplest candidate within one standard
    error of the lowest error. The choice is made on the rows' own errors, so the chosen model's
    error is optimistic by the choice: `nested` also judges the selection itself left one GPU out
    (`nested_loo`); where that misses the best baseline by more than RELIABLE_WITHIN_POINTS, no
    model can be chosen reliably from these GPUs (`reliable`). The chosen model alone gets the
    bootstrap."""
    from simulator.run import REFERENCE_GPU

    bases = {m.name: benchmark_ladder(base, params, REFERENCE_GPU) if m.ladder == "benchmark"
             else base for m in models}
    ticking = next((m for m in models if m.guess is None), None)
    fits = {m.name: guess_fit(rows, bases[m.name], params, m, seed=seed) if m.guess is not None
            else fit_rows(rows, bases[m.name], params, seed=seed, bootstrap=0, model=m,
                          progress=progress if m is ticking else None) for m in models}
    if ticking is None and progress is not None:
        progress(steps(rows, 0))
    errs = {k: loo_abs_errors(f.loo_fps, rows) for k, f in fits.items()}
    scores = {k: _median(e) for k, e in errs.items()}
    base_preds = baselines.all_baselines(rows, params)
    base_scores = {k: _median(loo_abs_errors(v, rows)) for k, v in base_preds.items()}
    chosen, reason, se = choose(errs, rows, seed)
    fits[chosen] = with_bootstrap(fits[chosen], bootstrap, seed, progress) if bootstrap \
        else fits[chosen]
    sel = Selection(fits, chosen, reason, scores, se, base_preds, base_scores, bases)
    if nested:
        preds, picked = nested_loo(sel, base, params, seed=seed, models=models)
        sel = dataclasses.replace(sel, nested_fps=preds, nested_chosen=picked)
    return sel


def nested_loo(sel: Selection, base: Workload, params: CostParams, *, seed: int = 0,
               models: tuple[Model, ...] = CHOICES) -> tuple[np.ndarray, dict[str, str]]:
    """The selection judged as the fit's models are, left one GPU out: for each GPU, the whole
    selection (every candidate, its own leave-one-GPU-out errors, the one-standard-error rule) is
    run on the
    other GPUs' rows, and the candidate it chooses, fitted without that GPU (its leave-one-GPU-out
    prediction in `sel`), predicts that GPU's rows. So the held-out GPU never helps choose the
    model that predicts it. With two GPUs or fewer left there is nothing to choose on: `sel`'s
    choice. Returns the predictions (R,) and the candidate chosen without each GPU."""
    rows = sel.fit.rows
    gpus = np.array([m.profile.id for m in rows])
    out = np.empty(len(rows))
    picked: dict[str, str] = {}
    for g in sorted(set(gpus.tolist())):
        held = gpus == g
        rest = [m for m, h in zip(rows, held, strict=True) if not h]
        name = sel.chosen
        if len({m.profile.id for m in rest}) > 2:
            name = select(rest, base, params, seed=seed, bootstrap=0, models=models).chosen
        picked[g] = name
        out[held] = sel.fits[name].loo_fps[held]
    return out, picked


def select_steps(rows: list[Measurement], bootstrap: int) -> int:
    """Units of work `select` reports to `progress` (the first model's fit and the bootstrap)."""
    return steps(rows, bootstrap)
