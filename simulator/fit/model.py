"""The parameterisation: a game = the base workload's tier ladder x four factors.

Each pass of each tier keeps the base's relative costs (what the renderer measured per tier), and
the game scales the roofline's limits as a whole:

- `alu`: FLOPs per fragment and per vertex (heavier materials, more lights),
- `tex`: texel fetches per fragment (more layers, bigger filters),
- `mem`: DRAM bytes per fragment (more render targets, overdraw of blended VFX, bigger textures),
- `cpu`: CPU-side frame time (game logic, animation, submission).

These are the model's own axes: on a given GPU a pass costs the largest of its ALU, texture and
DRAM times (ALU and texture scale with the clock, DRAM does not), so phones with different balances
of FLOPs, texels and bandwidth, and thermal throttling (which slows only the clocked limits), see
the factors differently. A handful of phones of similar balance cannot tell them apart: the fit
regularises the *shape* (each GPU factor's log-deviation from their geometric mean) toward the base,
leaves their common *level* (how much heavier the game is) to the data, and holds the CPU factor
near the base unless a CPU-bound row says otherwise (`solve`).

Written out, the factors multiply `alu_flops` and `vertex_flops`, `tex_fetches`, `bytes` of every
pass and set `Workload.cpu_scale`, so the simulator costs the fitted file exactly as the fit did.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from contracts.workload import Workload
from device_profiles.model import GpuProfile
from simulator.cost_model import CostParams, cpu_frame_ms, pass_times
from simulator.fit.measurements import Measurement

FACTORS = ("alu", "tex", "mem", "cpu")
GPU_FACTORS = 3  # the first three act on the GPU
BIND_MARGIN = 1.05
BIND_SHARE = 0.2


@dataclass(frozen=True)
class Factors:
    alu: float = 1.0
    tex: float = 1.0
    mem: float = 1.0
    cpu: float = 1.0

    def log(self) -> np.ndarray:
        return np.log([self.alu, self.tex, self.mem, self.cpu])

    @classmethod
    def from_log(cls, x: np.ndarray) -> Factors:
        a, t, m, c = (float(v) for v in np.exp(x))
        return cls(a, t, m, c)

    def as_dict(self) -> dict[str, float]:
        return {k: getattr(self, k) for k in FACTORS}


@dataclass(frozen=True)
class Model:
    """One of the nested models the fit chooses among: the four log factors are `expand` @ the
    model's free parameters, so a simpler model is a richer one with factors tied or fixed."""

    name: str
    description: str
    expand: np.ndarray  # (4, k)
    ladder: str = "base"  # "base": the base workload's tiers; "benchmark": `benchmark_ladder`
    # rows that state no cap are capped at a fitted frame limit (the game's own limiter, which a
    # published figure often does not state): profiled over `job.limit_candidates`
    limit: bool = False
    # a naive guess as a candidate (`baselines.NAMES`): its leave-one-GPU-out predictions are the
    # guess's own, and its workload is the ladder at the one level that plays the guess's
    # predictions of the measured rows (`job.guess_fit`)
    guess: str | None = None
    per_gpu: bool = False  # one level per measured GPU (the nearest phone's): `parameters` is 1

    @property
    def parameters(self) -> int:
        return int(self.expand.shape[1]) + int(self.limit)

    @property
    def free(self) -> np.ndarray:
        """(4,) whether each factor moves in this model."""
        return np.abs(self.expand).sum(axis=1) > 0


# simplest first: one level on the reference benchmark's ladder (scaling a benchmark ratio, in
# workload form), then nested on the base's ladder: one level on every GPU limit, that level and
# the CPU-side time, the four roofline factors
MODELS = (
    Model("benchmark", "the reference benchmark's passes (GFXBench Manhattan 3.1 offscreen 1080p) "
          "at each tier's cost relative to the top tier on the reference GPU, x one factor: the "
          "benchmark-ratio guess in workload form", np.array([[1.0], [1.0], [1.0], [0.0]]),
          "benchmark"),
    Model("benchmark+limit", "the benchmark model, and a frame limit fitted for the rows that "
          "state no cap (the game's own limiter)", np.array([[1.0], [1.0], [1.0], [0.0]]),
          "benchmark", limit=True),
    Model("level", "the base's tier ladder x one factor on every GPU limit (ALU, texture, DRAM); "
          "CPU as the base", np.array([[1.0], [1.0], [1.0], [0.0]])),
    Model("level+cpu", "one factor on every GPU limit and one on the CPU-side frame time",
          np.array([[1.0, 0.0], [1.0, 0.0], [1.0, 0.0], [0.0, 1.0]])),
    Model("full", "four factors: ALU, texture, DRAM and CPU-side frame time", np.eye(4)),
)
FULL = MODELS[-1]
_LEVEL = np.array([[1.0], [1.0], [1.0], [0.0]])
_FORM = ("; written as the reference benchmark's ladder (as the benchmark model's) at the one "
         "level that plays this guess's predictions of the measured phones")
# the naive guesses as candidates of the selection, so that the chosen model is never worse than
# the best of them on the data it is chosen on: each predicts a phone from the other phones'
# figures as `baselines` does, and is written as a workload whose level follows the benchmark ratio
GUESSES = (
    Model("guess-constant", "guess: every phone at the other phones' median figure, capped"
          + _FORM, _LEVEL, "benchmark", guess="constant"),
    Model("guess-mean-ratio", "guess: the geometric mean over the other phones of their figure x "
          "the predicted reference-benchmark ratio, capped" + _FORM, _LEVEL, "benchmark",
          guess="mean_ratio"),
)
# ... and the nearest phone's ratio: one level per measured phone, so the least parsimonious
GUESS_NEAREST = Model("guess-nearest-ratio", "guess: the nearest measured phone's figure x the "
                      "predicted reference-benchmark ratio, capped" + _FORM, _LEVEL, "benchmark",
                      guess="nearest_ratio", per_gpu=True)
# Every candidate of the selection, simplest first: the one-standard-error rule (`job.choose`)
# takes the first in this order within one standard error of the lowest error, so the order is
# the rule's whole notion of complexity, fixed here before any figure is looked at:
# 1. guess-constant: one number (the median figure), the same for every phone.
# 2. guess-mean-ratio: one number (the geometric-mean level) spread over the phones by a ratio the
#    cost model fixes; nothing fitted to the figures beyond that level, no simulated physics.
# 3. the fitted models by their number of free parameters, ties broken by nesting (each model
#    after the ones it contains, the benchmark ladder first: it is the ratio guess in workload
#    form): benchmark (1), level (1), benchmark+limit (2), level+cpu (2), full (4).
# 4. guess-nearest-ratio last: it copies one measured phone per prediction, a 1-nearest-neighbour
#    rule, whose effective number of parameters is N/k = one per measured GPU (Hastie, Tibshirani,
#    Friedman, The Elements of Statistical Learning, 2nd ed., sections 2.3.2 and 7.6): at least
#    four on any set the bench fits, so after the four-parameter full model.
CHOICES = (*GUESSES, MODELS[0], MODELS[2], MODELS[1], MODELS[3], MODELS[4], GUESS_NEAREST)
assert [m.name for m in CHOICES] == [
    "guess-constant", "guess-mean-ratio", "benchmark", "level", "benchmark+limit", "level+cpu",
    "full", "guess-nearest-ratio"]


def model_named(name: str) -> Model:
    for m in CHOICES:
        if m.name == name:
            return m
    raise KeyError(name)


@dataclass(frozen=True)
class Design:
    """Every measurement's tier on its GPU, costed by the base workload at the row's resolution
    and stacked (passes and DVFS steps padded) so a prediction is a few array operations."""

    alu: np.ndarray  # (R, P) seconds at the top clock
    tex: np.ndarray
    mem: np.ndarray
    draw: np.ndarray
    cpu_ms: np.ndarray  # (R,) base CPU ms
    cfrac: np.ndarray  # (R, S) clock fraction of each DVFS step (padded with the top step)
    steps: np.ndarray  # (R,) real DVFS steps of each row
    cap: np.ndarray  # (R,) frame cap, inf when none

    def gpu_ms(self, x: np.ndarray) -> np.ndarray:
        """GPU ms at each row's DVFS steps, (..., R, S), for log factors `x` (..., 4); the
        padding repeats the top step."""
        e = np.exp(np.asarray(x, dtype=float))[..., None, None, None]
        a, t, m = e[..., 0, :, :, :], e[..., 1, :, :, :], e[..., 2, :, :, :]
        cf = self.cfrac[:, :, None]
        gpu = np.maximum(np.maximum(a * self.alu[:, None, :], t * self.tex[:, None, :]) / cf,
                         m * self.mem[:, None, :])
        return (gpu + self.draw[:, None, :] / cf).sum(axis=-1) * 1e3

    def frame_cpu_ms(self, x: np.ndarray) -> np.ndarray:
        """CPU ms of each row's frame, (..., R)."""
        return np.exp(np.asarray(x, dtype=float)[..., GPU_FACTORS, None]) * self.cpu_ms

    def step_fps(self, x: np.ndarray) -> np.ndarray:
        """Uncapped FPS at each DVFS step, (..., R, S)."""
        return 1000.0 / np.maximum(self.gpu_ms(x), self.frame_cpu_ms(x)[..., None])

    def predict(self, x: np.ndarray, weights: np.ndarray) -> np.ndarray:
        """FPS of each row, (..., R): the time at each DVFS step (`weights`, (R, S), rows sum to
        1) x min(cap, FPS at that step)."""
        return (weights * np.minimum(self.step_fps(x), self.cap[:, None])).sum(axis=-1)

    def binding_rows(self, x: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
        """(R, 4) whether each factor binds each row, at the row's mean clock over its window
        (`weights`; the top clock without): CPU time over the GPU's, or passes bound by that limit
        (5 % over the other two: a tie at a kink says nothing) making at least BIND_SHARE of the
        row's GPU time."""
        e = np.exp(np.asarray(x, dtype=float))
        c = np.ones(len(self.cpu_ms)) if weights is None else (weights * self.cfrac).sum(axis=1)
        c = c[:, None]
        lim = np.stack([e[0] * self.alu / c, e[1] * self.tex / c, e[2] * self.mem])  # (3, R, P)
        gpu_s = lim.max(axis=0) + self.draw / c  # (R, P)
        total = gpu_s.sum(axis=1)
        out = np.zeros((len(total), len(FACTORS)), dtype=bool)
        for k in range(GPU_FACTORS):
            others = np.delete(lim, k, axis=0).max(axis=0)
            bound = lim[k] >= BIND_MARGIN * others
            out[:, k] = (np.where(bound, gpu_s, 0.0).sum(axis=1) >= BIND_SHARE * total)
        cpu = e[GPU_FACTORS] * self.cpu_ms * 1e-3
        out[:, GPU_FACTORS] = cpu >= BIND_MARGIN * total
        out[:, :GPU_FACTORS] &= ~out[:, GPU_FACTORS, None]
        return out

    def subset(self, keep: np.ndarray) -> Design:
        return Design(*(getattr(self, k)[keep] for k in self.__dataclass_fields__))


def design(rows: list[Measurement], base: Workload, params: CostParams) -> Design:
    """The rows costed by the base at each row's resolution, or at the base's own where it fixes
    one (a benchmark renders offscreen at 1080p whatever the phone's screen, as the simulator
    costs it)."""
    return _design([(m.profile, m.tier, base.resolution or m.resolution, m.cap) for m in rows],
                   base, params)


def ladder_design(profiles: list[GpuProfile], base: Workload, params: CostParams) -> Design:
    """Every tier of every profile (profile-major: row p * tiers + t), uncapped, at the resolution
    the simulator costs a workload at (`cost_model.tier_table_ms`): the fleet's side of the fit."""
    return _design([(p, t, base.resolution or p.device.resolution, None)
                    for p in profiles for t in range(len(base.tiers))], base, params)


def _design(rows: list[tuple[GpuProfile, int, tuple[int, int], float | None]], base: Workload,
            params: CostParams) -> Design:
    costed = [pass_times(p, base.tiers[t], res, params) for p, t, res, _ in rows]
    n_pass = max(len(c.alu) for c in costed)
    n_step = max(len(p.dvfs_mhz) for p, *_ in rows)

    def stack(col: str) -> np.ndarray:
        out = np.zeros((len(rows), n_pass))
        for i, c in enumerate(costed):
            v = getattr(c, col)
            out[i, : len(v)] = v  # an empty pass costs nothing under max()
        return out

    cfrac = np.ones((len(rows), n_step))
    for i, (p, *_) in enumerate(rows):
        clocks = np.asarray(p.dvfs_mhz, dtype=float)
        cfrac[i, : len(clocks)] = clocks / clocks[-1]
    return Design(
        alu=stack("alu"), tex=stack("tex"), mem=stack("mem"), draw=stack("draw"),
        cpu_ms=np.array([cpu_frame_ms(p, base.tiers[t], base.cpu_scale) for p, t, *_ in rows]),
        cfrac=cfrac,
        steps=np.array([len(p.dvfs_mhz) for p, *_ in rows]),
        cap=np.array([np.inf if cap is None else cap for *_, cap in rows]),
    )


def peak_weights(d: Design) -> np.ndarray:
    """All the time at the top DVFS step: the cold start."""
    w = np.zeros_like(d.cfrac)
    w[np.arange(len(w)), d.steps - 1] = 1.0
    return w


def scaled_workload(base: Workload, f: Factors, name: str, description: str,
                    provenance: str) -> Workload:
    """The base's tiers with every pass's limits scaled by `f`: an ordinary workload."""
    doc = base.model_dump()
    doc.update(name=name, description=description, provenance=provenance,
               cpu_scale=base.cpu_scale * f.cpu)
    for tier in doc["tiers"]:
        for p in tier["passes"]:
            p["alu_flops"] *= f.alu
            p["vertex_flops"] *= f.alu
            p["tex_fetches"] *= f.tex
            p["bytes"] *= f.mem
    return Workload.model_validate(doc)


BENCHMARK = "manhattan31"


def benchmark_ladder(base: Workload, params: CostParams, reference_gpu: str) -> Workload:
    """The base's tiers costed as the reference benchmark: each tier is the benchmark's passes with
    their work x the tier's GPU time over the top tier's on the reference GPU (at its reference
    device, top clock), at the benchmark's fixed resolution; the tier keeps its name, quality and
    knobs (render_scale 1: the ratio already holds the tier's pixels) and its draw calls (spread
    over the benchmark's passes as they draw), so the CPU side is the base's. Scaled by one factor,
    it predicts every GPU at (its predicted benchmark FPS) x (the measured level): the ratio
    baselines' guess as a workload the simulator plays."""
    from device_profiles import get_profile
    from simulator.workload import reference_workloads

    ref = get_profile(reference_gpu)
    bench = reference_workloads()[BENCHMARK]
    res = base.resolution or ref.device.resolution
    secs = [float(pass_times(ref, t, res, params).seconds(np.ones(1))[0]) for t in base.tiers]
    passes = bench.tiers[0].passes
    bench_draws = max(sum(p.draw_calls for p in passes), 1)
    doc = base.model_dump()
    doc.update(name=f"{base.name}-as-{BENCHMARK}", resolution=list(bench.resolution or (1920, 1080)),
               description=f"{base.description}; costed as {BENCHMARK}",
               provenance=f"the {base.name} ladder's relative tier costs on {reference_gpu}, "
               f"each tier the {BENCHMARK} passes scaled by it. Base: {base.provenance}")
    for tier, s, t in zip(doc["tiers"], secs, base.tiers, strict=True):
        r = s / secs[-1]
        draws = sum(p.draw_calls for p in t.passes)
        tier["render_scale"] = 1.0
        tier["passes"] = [dict(p.model_dump(), alu_flops=p.alu_flops * r,
                               vertex_flops=p.vertex_flops * r, tex_fetches=p.tex_fetches * r,
                               bytes=p.bytes * r,
                               draw_calls=round(draws * p.draw_calls / bench_draws))
                          for p in passes]
    return Workload.model_validate(doc)
