"""Subcommands of the simulator: devices, simulate, fleet, calibrate, predict."""

from __future__ import annotations

import argparse
import difflib
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from contracts.cli import UsageError, check_output, fraction_progress, parse_size, print_json
from device_profiles import get_profile, load_profiles, match
from device_profiles.model import GpuProfile
from device_profiles.store import DEFAULT_ID, profiles_dir
from simulator.workload import DEFAULT_GAME

if TYPE_CHECKING:  # scipy's and numpy's imports cost half a second of every command's start
    from governors import Prior
    from simulator.calibration import FitReport
    from simulator.run import RunConfig

BENCHMARK_NAMES = ("manhattan30", "manhattan31", "trex")
# the OpenGL ES version each GFXBench test needs (T-Rex is an ES 2.0 test, Manhattan 3.1 an ES 3.1 one)
BENCHMARK_GLES = {"manhattan30": "3.0", "manhattan31": "3.1", "trex": "2.0"}


def _governors() -> list[str]:
    from governors import REGISTRY

    return sorted(REGISTRY)


def resolve_device(text: str, allow_unsupported: bool = False) -> GpuProfile:
    """A profile id, or a GL_RENDERER string the one resolver (device_profiles.match) maps to a
    supported GPU. The conservative default is not a device: an unknown string is a usage error, and
    so is an OpenGL ES 2.0-only GPU, which cannot run the game."""
    ids = [p.id for p in load_profiles()]
    if text in ids:
        profile = get_profile(text)
        if not profile.supported and not allow_unsupported:
            raise UsageError(f"{text}: unsupported GPU: {profile.unsupported_reason}")
        return profile
    m = match(text)
    if m.kind != "default":
        if m.profile is not None and allow_unsupported:
            return m.profile
        if not m.supported:
            raise UsageError(f"{text!r} -> {m.profile_id}: unsupported GPU: {m.reason}")
        assert m.profile is not None
        return m.profile
    close = difflib.get_close_matches(text.lower(), ids, n=5, cutoff=0.5)
    hint = f"; close matches: {', '.join(close)}" if close else "; see `fidelity devices`"
    raise UsageError(f"unknown device {text!r}{hint}")


def how_matched(text: str) -> dict[str, str]:
    """How the one resolver matched a --device (a profile id is an `exact` match by id): every
    entry point says it, so a derived or neighbouring profile is never read as the GPU itself."""
    m = match(text)
    return {"match": m.kind, "via": m.via}


def resolve_devices(spec: str) -> list[GpuProfile]:
    if spec == "all":  # every GPU that can run the game
        return [p for p in load_profiles() if p.id != DEFAULT_ID and p.supported]
    return [resolve_device(s.strip()) for s in spec.split(",") if s.strip()]


def check_governor(name: str) -> str:
    names = _governors()
    if name in names:
        return name
    close = difflib.get_close_matches(name, names, n=3, cutoff=0.4)
    hint = f"; close matches: {', '.join(close)}" if close else ""
    raise UsageError(f"unknown governor {name!r} (choose from {', '.join(names)}){hint}")


def check_workload(name: str) -> str:
    """A game name, a reference benchmark name, or a workload .toml file; UsageError when unusable."""
    from pydantic import ValidationError

    from simulator.workload import game_workload

    try:
        game_workload(name)
    except FileNotFoundError as exc:
        raise UsageError(f"--workload {name!r}: no such workload (give {DEFAULT_GAME}, arena, a "
                         "benchmark name or a .toml file)") from exc
    except (ValidationError, ValueError, OSError) as exc:
        raise UsageError(f"--workload {name!r}: not a valid workload file: {exc}") from exc
    return name


def check_tier(name: str | None, workload: str = DEFAULT_GAME) -> str | None:
    if name is None:
        return None
    from simulator.workload import game_workload

    tiers = [t.name for t in game_workload(workload).tiers]
    if name not in tiers:
        raise UsageError(f"unknown tier {name!r} (choose from {', '.join(tiers)})")
    return name


# -- devices -----------------------------------------------------------------------------
def _match_lines(args: argparse.Namespace) -> list[str]:
    strings = list(args.match or [])
    if args.match_file:
        try:
            text = sys.stdin.read() if args.match_file == "-" else Path(args.match_file).read_text()
        except OSError as exc:
            raise UsageError(f"--match-file {args.match_file!r}: {exc.strerror}") from exc
        strings += [line for line in text.splitlines()  # blank lines and # comments skipped
                    if line.strip() and not line.lstrip().startswith("#")]
    return strings


def cmd_devices(args: argparse.Namespace) -> int:
    strings = _match_lines(args)
    if strings:
        matches = [match(t, args.device_model or "") for t in strings]
        if args.json:
            out = [m.as_dict() for m in matches]
            print_json(out[0] if len(out) == 1 and not args.match_file else out)
            return 0
        for t, m in zip(strings, matches, strict=True):
            name = m.profile.name if m.profile is not None else m.unsupported_class.name  # type: ignore[union-attr]
            tail = "" if m.supported else f"  UNSUPPORTED: {m.reason}"
            config = f"; configuration: {m.configuration}" if m.configuration else ""
            print(f"{t!r} -> {m.profile_id} ({name}), match: {m.kind} ({m.via}){config}{tail}")
        return 0
    rows = []
    for p in load_profiles():
        cal = p.calibration
        rows.append({
            "id": p.id,
            "name": p.name,
            "vendor": p.vendor,
            "series": p.series,
            "segment": p.segment,
            "gles": p.gles,
            "supported": p.supported,
            "anchored": p.anchor is not None,
            "anchored_on_pooled_median": p.anchor is not None and p.anchor.pooled,
            "assumed_figures": assumed_figures(p),
            "fp32_gflops": p.fp32_gflops.value,
            "max_clock_mhz": p.max_clock_mhz.value,
            "device": p.device.name,
            "renderer_strings": p.renderer_strings,
            "predicted_manhattan30_fps": cal.predicted_fps.get("manhattan30") if cal else None,
            "predicted_manhattan31_fps": cal.predicted_fps.get("manhattan31") if cal else None,
        })
    if args.json:
        print_json(rows)
        return 0
    print(f"{'id':22} {'seg':4} {'GLES':4} {'GFLOPS':>7} {'MHz':>5} {'M3.0 fps':>8}  note  "
          "asm  device")
    for r in rows:
        m30 = r["predicted_manhattan30_fps"]
        m30s = f"{m30:8.1f}" if isinstance(m30, float) else f"{'-':>8}"
        note = ("unsup" if not r["supported"] else "anch*" if r["anchored_on_pooled_median"]
                else "anch" if r["anchored"] else "")
        assumed = len(r["assumed_figures"])  # type: ignore[arg-type]
        print(f"{r['id']:22} {r['segment']:4} {r['gles']:4} {r['fp32_gflops']:7.0f} "
              f"{r['max_clock_mhz']:5.0f} {m30s}  {note:5} {assumed or '':>3}  {r['device']}")
    low = sum(1 for r in rows if r["segment"] != "high" and r["id"] != DEFAULT_ID)
    print(f"{len(rows)} profiles ({low} low/mid-range, {sum(1 for r in rows if r['anchored'])} "
          f"anchored on a benchmark result, {sum(1 for r in rows if not r['supported'])} "
          "unsupported: OpenGL ES 2.0 only)")
    pooled = sum(1 for r in rows if r["anchored_on_pooled_median"])
    print(f"anch* = anchored on a median that names no core count and may mix configurations "
          f"({pooled} profiles); asm = figures that are assumptions, not in the figures tables "
          f"(commonly cited clocks, anchor shapes: {sum(1 for r in rows if r['assumed_figures'])} "
          "profiles)")
    return 0


def assumed_figures(p: GpuProfile) -> list[str]:
    """Which figures of a profile are assumptions rather than sourced or derived from a source."""
    from device_profiles.model import ASSUMPTION

    names = ["fp32_gflops", "fp16_ratio", "texel_rate_gtexels", "bandwidth_gbs", "max_clock_mhz"]
    out = [n for n in names if getattr(p, n).source_type == ASSUMPTION]
    if p.anchor is not None and p.anchor.shape_source_type == ASSUMPTION:
        out.append("anchor shape")
    return out


# -- simulate / fleet --------------------------------------------------------------------
def _config(args: argparse.Namespace) -> RunConfig:
    if args.minutes <= 0 or args.minutes > 24 * 60:
        raise UsageError("--minutes must be in (0, 1440]")
    from simulator.run import RunConfig

    workload = check_workload(args.workload)
    return RunConfig(
        workload=workload,
        governor=check_governor(args.governor),
        minutes=args.minutes,
        seed=args.seed,
        ambient_c=args.ambient,
        start_c=args.start_temp,
        tier=check_tier(args.tier, workload),
        target_fps=args.target,
        onscreen=args.onscreen,
        buffering=args.buffering,
        composition=args.composition,
    )


def cmd_simulate(args: argparse.Namespace) -> int:
    from simulator.run import simulate_many, summarize

    profile = resolve_device(args.device)
    cfg = _config(args)
    plot = check_output(args.plot) if args.plot else None  # before the run: a bad folder fails at once
    priors = {profile.id: _prior(args.prior, cfg.workload)} if args.prior else None
    with fraction_progress(f"{profile.id} {cfg.governor}", args.minutes >= 10 and not args.json) as update:
        runs = simulate_many([profile], cfg, priors, progress=update)
    result = {**summarize(runs[0], cfg), **how_matched(args.device)}
    if plot:
        from simulator.plot import plot_run

        plot_run(runs[0], result, plot)
    if args.json:
        print_json(result)
    else:
        s = result["summary"]
        assert isinstance(s, dict)
        print(f"device {result['device']} (match: {result['match']}, {result['via']})  "
              f"governor {result['governor']}  seed {result['seed']}")
        print(f"stable FPS {result['stable_fps']} (at tier {result['stable_tier']})  "
              f"target {result['target_fps']}  "
              f"chosen tier {result['chosen_tier']}")
        print("phases: " + ", ".join(
            f"{p['name']} {p['start_s']}-{p['end_s']} s" for p in result["phases"]))  # type: ignore[union-attr]
        for k, v in s.items():
            print(f"  {k:24} {v}")
        if args.plot:
            print(f"plot written to {args.plot}")
    return 0


def _prior(text: str, workload: str = DEFAULT_GAME) -> Prior:
    """`TIER:TARGET`, e.g. `high:30`: the settings a server handed out for this GPU."""
    from governors import Prior
    from simulator.workload import game_workload

    tier, _, target = text.partition(":")
    check_tier(tier, workload)
    if target not in ("30", "60"):
        raise UsageError(f"--prior {text!r}: expected TIER:30 or TIER:60")
    return Prior(game_workload(workload).tier_index(tier), int(target))


def _fleet_weights(spec: str) -> Any:
    """`default`, a fleet name, or a fleet .toml file (simulator.fleet); UsageError when unusable."""
    from pydantic import ValidationError

    from simulator.fleet import fleet_path, load_fleet

    path = fleet_path(spec)
    if not path.is_file():
        raise UsageError(f"--weights {spec!r}: no such fleet file (give default or a .toml file)")
    try:
        fleet = load_fleet(spec)
        fleet.profiles()
    except ValidationError as exc:  # pydantic's dump is many lines: one line per contract.cli
        errs = exc.errors()
        what = "; ".join(f"{'.'.join(str(x) for x in e['loc']) or 'file'}: {e['msg']}"
                         for e in errs[:3]) + (f" (and {len(errs) - 3} more)" if len(errs) > 3 else "")
        raise UsageError(f"--weights {spec!r}: not a valid fleet file: {what}") from exc
    except (ValueError, OSError) as exc:
        line = " ".join(str(exc).split())
        raise UsageError(f"--weights {spec!r}: not a valid fleet file: {line}") from exc
    return fleet


def fleet_summary(results: list[dict[str, object]], shares: dict[str, float]) -> dict[str, object]:
    """Fleet figures per GPU model (each model once) and weighted by players."""
    from simulator.fleet import per_model, tier_spread, weighted
    from simulator.workload import game_workload

    def metric(name: str) -> dict[str, float]:
        return {str(r["device"]): float(r["summary"][name]) for r in results}  # type: ignore[index]

    out: dict[str, object] = {}
    for m in ("on_target_pct", "battery_drain_pct_per_h", "mean_quality", "max_temp_c"):
        vals = metric(m)
        out[m] = {"per_model": round(per_model(vals.values()), 2),
                  "player_weighted": round(weighted(vals, shares), 2)}
    tiers = {str(r["device"]): str(r["chosen_tier"]) for r in results}
    out["tiers"] = tier_spread(tiers, shares, [t.name for t in game_workload().tiers])
    return out


def cmd_fleet(args: argparse.Namespace) -> int:
    from simulator.run import simulate_many, summarize

    fleet = _fleet_weights(args.weights) if args.weights else None
    if fleet is not None and args.devices == "all":
        profiles = fleet.profiles()
    else:
        profiles = resolve_devices(args.devices)
    if fleet is not None:
        shares = fleet.shares()
        missing = [p.id for p in profiles if p.id not in shares]
        if missing:
            raise UsageError(f"--weights {args.weights!r} has no weight for {', '.join(missing)}")
    else:
        shares = {p.id: 1.0 / len(profiles) for p in profiles} if profiles else {}
    if not profiles:
        raise UsageError("--devices selects no device")
    cfg = _config(args)
    with fraction_progress(f"fleet of {len(profiles)} ({cfg.governor})", not args.json) as update:
        runs = simulate_many(profiles, cfg, progress=update)
    results = [summarize(r, cfg) for r in runs]
    if args.json:
        if fleet is None:
            print_json(results)
        else:
            print_json({"fleet": {"name": fleet.name, "unit": fleet.unit, "proxy": fleet.proxy,
                             "provenance": fleet.provenance},
                   "shares": {k: round(v, 5) for k, v in shares.items()},
                   "devices": results, "summary": fleet_summary(results, shares)})
        return 0
    share_col = f" {'players%':>8}" if fleet is not None else ""
    print(f"{'device':22} {'stable FPS @ tier':>18} {'target':>6} {'tier':>9} {'on-target%':>10} "
          f"{'batt %/h':>8} {'max C':>6} {'changes':>7}{share_col}")
    for r in results:
        s = r["summary"]
        assert isinstance(s, dict)
        stable = r["stable_fps"]
        stable_s = (f"{stable:7.1f} @ {r['stable_tier']:>8}" if isinstance(stable, float)
                    else f"{'-':>18}")
        share_s = f" {100 * shares[str(r['device'])]:8.2f}" if fleet is not None else ""
        print(f"{r['device']:22} {stable_s} {r['target_fps']:6} {r['chosen_tier']:>9} "
              f"{s['on_target_pct']:10.1f} {s['battery_drain_pct_per_h']:8.1f} "
              f"{s['max_temp_c']:6.1f} {s['quality_changes']:7}{share_s}")
    if fleet is not None:
        summary = fleet_summary(results, shares)
        print(f"\nfleet {fleet.name!r}: {len(results)} GPU models; weights: {fleet.unit}"
              + (" (a proxy for player shares)" if fleet.proxy else ""))
        print(f"{'':24} {'per model':>10} {'by players':>10}")
        for m in ("on_target_pct", "battery_drain_pct_per_h", "mean_quality", "max_temp_c"):
            v = summary[m]
            assert isinstance(v, dict)
            print(f"{m:24} {v['per_model']:10.2f} {v['player_weighted']:10.2f}")
        tiers = summary["tiers"]
        assert isinstance(tiers, dict)
        print("tier settled on: " + ", ".join(
            f"{t} {v['models']} models / {v['players_pct']:.1f} % of players" for t, v in tiers.items()))
    return 0


# -- calibrate / predict -----------------------------------------------------------------
def cmd_calibrate(args: argparse.Namespace) -> int:
    from simulator.calibrate_job import calibrate_and_write
    from simulator.cost_model import TREND_YEAR

    before = _snapshot() if args.write else {}
    report = calibrate_and_write(write=args.write, loo=True)
    after = _snapshot() if args.write else {}
    changed = [str(path) for path, data in after.items() if before.get(path) != data]
    if args.json:
        print_json({"summary": report.as_dict(), "params": report.params.to_dict(),
               "points": report.rows, "cross_checks": list(report.cross_checks),
               "every_row": list(report.every_row), "every_row_summary": report.every_row_summary(),
               "every_row_summary_without_anchored": report.every_row_summary(exclude_anchored=True),
               "pooled_medians": list(report.mixes),
               "by_family": report.groups("family"), "by_source": report.groups("source"),
               "unfitted": report_unfitted(report), "written": args.write, "files_changed": changed})
        return 0
    if args.report:
        print(f"fitting points ({len(report.rows)}; every published row is further down):")
        print(f"{'device':18} {'benchmark':12} {'source':9} {'n':>4} {'weight':>6} {'published':>9} "
              f"{'predicted':>9} {'err%':>6} {'LOO pred':>8} {'LOO err%':>8}")
        for r in report.rows:
            n = "" if r["samples"] is None else str(r["samples"])
            print(f"{r['device']:18} {r['benchmark']:12} {r['source']:9} {n:>4} {r['weight']:6.2f} "
                  f"{r['published_fps']:9.1f} {r['predicted_fps']:9.1f} {r['error_pct']:6.1f} "
                  f"{r['loo_predicted_fps']:8.1f} {r['loo_error_pct']:8.1f}")
        print("\ncross-checks (not fitted: medians of fewer than 3 entries, or weight 0):")
        for r in report.cross_checks:
            print(f"  {r['device']:18} {r['benchmark']:12} n={r['samples']!s:4} published "
                  f"{r['published_fps']:7.1f} predicted {r['predicted_fps']:7.1f} ({r['error_pct']:+.1f} %)")
        for key in ("family", "source"):
            print(f"\nper {key}: points, median/max |error| % fitted, leave-one-out")
            for name, g in report.groups(key).items():
                f, lo = g["fitted"], g.get("loo", {})
                print(f"  {name:12} {g['points']:3}  {f['median_abs_err_pct']:5.1f} / "
                      f"{f['max_abs_err_pct']:5.1f}   {lo.get('median_abs_err_pct', float('nan')):5.1f} / "
                      f"{lo.get('max_abs_err_pct', float('nan')):5.1f}")
        from simulator.calibration import every_row_lines

        print("")
        print("\n".join(every_row_lines(report)))
        print("\nGPUs without a fitted result (predicted from specs; anchored ones marked):")
        anchored = {p.id for p in load_profiles() if p.anchor is not None}
        for u in report_unfitted(report):
            mark = " (anchored)" if u["device"] in anchored else ""
            print(f"  {u['device']:22} " + "  ".join(
                f"{b} {u[b]:.1f}" for b in BENCHMARK_NAMES) + mark)
    from simulator.calibration import target_lines

    s = report.as_dict()
    print(f"\n{s['points']} fitting points (not every published row: see --report); |error| median "
          f"{s['median_abs_err_pct']:.1f} % / max {s['max_abs_err_pct']:.1f} % fitted, median "
          f"{s['median_abs_err_loo_pct']:.1f} % / max {s['max_abs_err_loo_pct']:.1f} % leave-one-out")
    print("\n".join(target_lines(report)))
    p = report.params
    print(f"global: alu_util {p.alu_util:.3f}  tex_util {p.tex_util:.3f}  bw_util {p.bw_util:.3f}  "
          f"draw_us {p.draw_us:.2f}  scales " + ", ".join(
              f"{k} {v:.2f}" for k, v in sorted(p.bench_scale.items()))
          + "  source factor " + ", ".join(f"{k} {v:.3f}" for k, v in sorted(p.source_factor.items())))
    print("series efficiency: " + ", ".join(f"{k} {v:.2f}" for k, v in sorted(p.efficiency.items()))
          + f"; x {p.year_trend:.3f} per year of release from {TREND_YEAR}")
    if args.write:
        from simulator.cost_model import CALIBRATION_FILE

        where = f"{CALIBRATION_FILE} and the profiles in {profiles_dir()}"
        print(f"written: {where}; {len(changed)} file(s) changed" + "".join(f"\n  {c}" for c in changed))
    else:
        print("nothing written (--write stores the fit in the profiles and the cost model)")
    return 0


def _snapshot() -> dict[Path, bytes]:
    """The bytes of every file `calibrate --write` may rewrite, to say which it changed."""
    from simulator.cost_model import CALIBRATION_FILE

    files = [CALIBRATION_FILE, *sorted(profiles_dir().glob("*.toml"))]
    return {f: f.read_bytes() for f in files if f.is_file()}


def report_unfitted(report: FitReport) -> list[dict[str, object]]:
    from simulator.cost_model import benchmark_fps
    from simulator.workload import reference_workloads

    fitted = {r["device"] for r in report.rows}
    refs = reference_workloads()
    out = []
    for p in load_profiles():
        if p.id in fitted:
            continue
        row: dict[str, object] = {"device": p.id}
        for b in BENCHMARK_NAMES:
            row[b] = round(benchmark_fps(p, refs[b], report.params), 2)
        out.append(row)
    return out


def cmd_predict(args: argparse.Namespace) -> int:
    from simulator.cost_model import benchmark_fps
    from simulator.run import params
    from simulator.workload import reference_workloads

    display_flags = [f for f, v in (("--resolution", args.resolution), ("--refresh", args.refresh),
                                    ("--buffering", args.buffering),
                                    ("--composition", args.composition)) if v is not None]
    if display_flags and not args.onscreen:
        verb = "describes" if len(display_flags) == 1 else "describe"
        raise UsageError(f"{', '.join(display_flags)} {verb} the display: give --onscreen too")
    if args.onscreen and args.benchmark is None:
        raise UsageError("--onscreen presents a benchmark: give --benchmark (a game's FPS per tier "
                         "is already on the device's display)")
    if args.workload is not None:
        workload = check_workload(args.workload)
        if args.device == "all":
            return _predict_fleet(resolve_devices("all"), workload, args)
        return _predict_workload(resolve_device(args.device), workload, args)
    if args.device == "all":
        raise UsageError("--device all: give one device for --benchmark (all is for --workload)")
    profile = resolve_device(args.device, allow_unsupported=True)  # a benchmark, not the game
    how = how_matched(args.device)
    need = BENCHMARK_GLES[args.benchmark]
    if float(profile.gles) < float(need):  # the test would not start on it: no number to predict
        raise UsageError(f"{profile.id} supports OpenGL ES {profile.gles} only; {args.benchmark} "
                         f"needs OpenGL ES {need} ({profile.gles_basis})")
    fps = benchmark_fps(profile, reference_workloads()[args.benchmark], params())
    out: dict[str, object] = {"device": profile.id, **how, "benchmark": args.benchmark,
                              "predicted_fps": round(fps, 2)}
    if args.onscreen:
        from simulator.present import Display, benchmark_onscreen

        res = (parse_size(args.resolution, "--resolution") if args.resolution
               else profile.device.resolution)
        hz = profile.device.refresh_hz if args.refresh is None else args.refresh
        if not 1 <= hz <= 1000:
            raise UsageError(f"--refresh {hz:g}: expected a display refresh rate in Hz, 1..1000")
        display = Display(res, float(hz), args.buffering or "triple", args.composition or "gpu")
        on = benchmark_onscreen(profile, reference_workloads()[args.benchmark], params(), display)
        out["onscreen"] = on.as_dict()
    if args.json:
        print_json(out)
        return 0
    print(f"{profile.id} {args.benchmark} offscreen 1080p: {fps:.1f} fps (predicted); "
          f"match: {how['match']} ({how['via']})")
    if args.onscreen:
        d = on.display
        print(f"onscreen {d.resolution[0]}x{d.resolution[1]} at {d.refresh_hz:g} Hz, {d.buffering} "
              f"buffered, {d.composition} composition: {on.fps:.1f} fps (render {on.render_ms:.2f} ms "
              f"+ composition {on.composition_ms:.2f} ms a frame, presented on vsync); naive baseline "
              f"(offscreen x pixel ratio, capped at the refresh) {on.naive_fps:.1f} fps")
    return 0


def _predictions(profiles: list[GpuProfile], workload: str, seed: int) -> list[dict[str, Any]]:
    """Per profile: the tier rule's answer with its figures (`simulator.tier_rule`) and, beside
    it, the talk's algorithm as played once (labelled `talk`)."""
    from simulator.run import params
    from simulator.tier_rule import RULE, choose_tiers, talk_played
    from simulator.workload import game_workload

    w = game_workload(workload)
    preds = choose_tiers(w, profiles, params(), seed)
    talk = talk_played(workload, profiles, seed)
    out = []
    for pred, t in zip(preds, talk, strict=True):
        d: dict[str, Any] = {"device": pred.profile.id, "workload": w.name, **pred.as_dict(w),
                             "rule": RULE, "talk": t.as_dict()}
        d.pop("profile")
        out.append(d)
    return out


def _predict_workload(profile: GpuProfile, workload: str, args: argparse.Namespace) -> int:
    """A game on one device: each tier's cold and settled FPS, the tier rule's tier and target,
    and the talk's algorithm as played beside it."""
    from governors.targets import MARGIN
    from simulator.workload import game_workload

    w = game_workload(workload)
    d = _predictions([profile], workload, args.seed)[0]
    how = how_matched(args.device)
    out = {"device": profile.id, **how, **{k: v for k, v in d.items() if k != "device"}}
    if args.json:
        print_json(out)
        return 0
    print(f"{profile.id} ({profile.device.name}, {profile.device.resolution[0]}x"
          f"{profile.device.resolution[1]}) playing {w.name}: predicted FPS per tier; "
          f"match: {how['match']} ({how['via']})")
    print(f"  {'tier':9} {'cold':>7} {'settled':>7}")
    for t in w.tiers:
        print(f"  {t.name:9} {d['peak_fps'][t.name]:7.1f} {d['settled_fps'][t.name]:7.1f}")
    print(f"tier rule: {d['tier']} at {d['target_fps']} FPS"
          + ("" if d["holds_margin"] else f" (no tier holds {MARGIN:g} x the target once settled)")
          + f"; bound by {d['bound_by']} (what `fidelity settings seed` serves this GPU)")
    print(_talk_line(d["talk"]))
    return 0


def _talk_line(t: dict[str, Any]) -> str:
    if t["stable_fps"] is None:
        return (f"the talk's algorithm, played once ({t['minutes']:g} simulated min): never stable, "
                f"still on {t['tier']}")
    return (f"the talk's algorithm, played once ({t['minutes']:g} simulated min): stable at "
            f"{t['stable_fps']:.1f} FPS after {t['stable_at_s']:.0f} s, target {t['target_fps']}, "
            f"capped on {t['tier']} (measured before the device settled: not served)")


def _predict_fleet(profiles: list[GpuProfile], workload: str, args: argparse.Namespace) -> int:
    """A game on every profile that can run it: the tier rule's table, the talk's beside it."""
    from simulator.workload import game_workload

    w = game_workload(workload)
    rows = _predictions(profiles, workload, args.seed)
    if args.json:
        print_json(rows)
        return 0
    top = w.tiers[-1].name
    print(f"{len(rows)} profiles playing {w.name}: {top} FPS cold / settled, the tier rule's target "
          "and tier (what `fidelity settings seed` serves), and the talk's algorithm played once")
    print(f"  {'device':22} {'cold':>7} {'settled':>7} {'target':>6} {'tier':>9}   "
          f"{'talk':>14}")
    for d in rows:
        t = d["talk"]
        talk = f"{t['tier']}@{t['target_fps']}" if t["stable_fps"] is not None else f"{t['tier']}@-"
        print(f"  {d['device']:22} {d['peak_fps'][top]:7.1f} {d['settled_fps'][top]:7.1f} "
              f"{d['target_fps']:6} {d['tier']:>9}{'' if d['holds_margin'] else '!'}  {talk:>14}")
    print("(! = no tier holds 1.3 x the target once settled: the lowest is given)")
    return 0


def _sim_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--governor", default="fidelity",
                   help="fidelity | talk | fixed | fixed-capped | feedback | headroom")
    p.add_argument("--tier", default=None, help="tier for the fixed governors (default: top)")
    p.add_argument("--target", type=int, default=30, choices=(30, 60),
                   help="target FPS of the governors that do not choose one (default 30)")
    p.add_argument("--minutes", type=float, default=20.0, help="session length (default 20)")
    p.add_argument("--ambient", type=float, default=25.0, help="ambient temperature, C")
    p.add_argument("--start-temp", type=float, default=None,
                   help="device temperature at start, C (default: ambient)")
    p.add_argument("--seed", type=int, default=0, help="seed of the simulation (default 0)")
    p.add_argument("--workload", default=DEFAULT_GAME,
                   help=f"the game: {DEFAULT_GAME} (the measured arena weighted as the talk's game), "
                   "arena (as measured by the renderer), a benchmark name, or a workload .toml file in "
                   f"the same format (e.g. from `fidelity workload fit`) (default {DEFAULT_GAME})")
    p.add_argument("--onscreen", action="store_true",
                   help="present every frame to the device's display: each waits for a vsync (with "
                   "--buffering) and the GPU composes it (--composition); default: frames the "
                   "governor does not cap are presented when done, as offscreen")
    p.add_argument("--buffering", choices=("triple", "double"), default="triple",
                   help="--onscreen swap chain (default triple, Android's BufferQueue)")
    p.add_argument("--composition", choices=("gpu", "overlay"), default="gpu",
                   help="--onscreen composition: by the GPU (default) or a free overlay")
    p.add_argument("--json", action="store_true", help="print JSON")


def register(sub: argparse._SubParsersAction) -> dict[str, argparse.ArgumentParser]:  # type: ignore[type-arg]
    parsers: dict[str, argparse.ArgumentParser] = {}
    p = sub.add_parser("devices", help="list the GPU profiles, or match GL_RENDERER strings")
    p.add_argument("--match", metavar="GL_RENDERER", action="append",
                   help="show which profile a string gets, and how (repeatable)")
    p.add_argument("--match-file", metavar="FILE",
                   help="match every line of FILE ('-' = stdin); --json prints a list")
    p.add_argument("--device-model", default=None,
                   help="device model, to pick among configurations reporting one string")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.set_defaults(func=cmd_devices)

    p = sub.add_parser("simulate", help="simulate one device with one governor")
    p.add_argument("--device", required=True, help="profile id or GL_RENDERER string")
    _sim_args(p)
    p.add_argument("--plot", metavar="PNG",
                   help="write FPS/clock/temperature/battery plot (its folder must exist)")
    p.add_argument("--prior", metavar="TIER:TARGET", default=None,
                   help="start from these settings, as handed out by the server (fidelity governor)")
    p.set_defaults(func=cmd_simulate)

    p = parsers["fleet"] = sub.add_parser(
        "fleet", help="simulate every device (or a list) with one governor, or against a server")
    p.add_argument("--devices", default="all", help="all, or comma-separated ids/strings")
    p.add_argument("--weights", default=None, metavar="FILE|default",
                   help="player-weighted fleet (simulator/data/fleet_default.toml or a file of that "
                   "format): its GPUs, per-model and player-weighted summaries")
    _sim_args(p)
    p.set_defaults(func=cmd_fleet)

    p = sub.add_parser("calibrate", help="fit the cost model to GFXBench results")
    p.add_argument("--report", action="store_true", help="per-GPU published vs predicted table")
    p.add_argument("--write", action="store_true",
                   help="store the fit: rewrite every profile's calibration and the cost model's parameters "
                   "(in the package; default: fit and report only)")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.set_defaults(func=cmd_calibrate)

    p = sub.add_parser("predict", help="predict a GFXBench offscreen result, or a game's FPS per "
                       "tier and its tier, for a device")
    p.add_argument("--device", required=True,
                   help="profile id or GL_RENDERER string; with --workload also `all` (every GPU "
                   "that can run the game)")
    what = p.add_mutually_exclusive_group(required=True)
    what.add_argument("--benchmark", choices=BENCHMARK_NAMES, help="GFXBench offscreen test")
    what.add_argument("--workload", help="a game: arena or a workload .toml (e.g. from "
                      "`fidelity workload fit`): cold and thermally settled FPS per tier, the tier "
                      "and target the tier rule gives (what `fidelity settings seed` serves), and "
                      "the talk's algorithm played once beside it")
    p.add_argument("--seed", type=int, default=0, help="seed of the settling simulation")
    p.add_argument("--onscreen", action="store_true",
                   help="also the benchmark's onscreen result: rendered at the display's resolution, "
                   "presented on its vsync, composed by the GPU (see --buffering, --composition)")
    p.add_argument("--resolution", metavar="WxH", default=None,
                   help="display resolution for --onscreen (default: the profile's reference device)")
    p.add_argument("--refresh", metavar="HZ", type=float, default=None,
                   help="display refresh rate for --onscreen (default: the reference device's)")
    p.add_argument("--buffering", choices=("triple", "double"), default=None,
                   help="--onscreen swap chain (default triple: Android's BufferQueue queues a frame "
                   "ahead; double: each frame waits for the flip, whole vsyncs only)")
    p.add_argument("--composition", choices=("gpu", "overlay"), default=None,
                   help="--onscreen: the GPU composes the frame to the display (default; one read and "
                   "one write of it through memory) or the display controller scans it out (free)")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.set_defaults(func=cmd_predict)
    return parsers
