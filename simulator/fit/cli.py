"""`fidelity workload fit`: registered into the `workload` group (which the renderer owns for
`workload export`) by the dispatcher, so neither side imports the other."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from contracts.cli import UsageError, check_output, parse_size, progress


def cmd_fit(args: argparse.Namespace) -> int:
    from contracts.workload import write_workload
    from simulator.cli import check_workload
    from simulator.fit import report
    from simulator.fit.fleet import bootstrap_tiers, predict_socs
    from simulator.fit.gpu import fleet_profiles
    from simulator.fit.job import select, steps
    from simulator.fit.measurements import check_informative, read_measurements
    from simulator.fit.model import FACTORS, scaled_workload
    from simulator.run import params
    from simulator.tier_rule import choose_tiers
    from simulator.workload import game_workload

    out = check_output(args.out, ".toml")
    plot = check_output(args.plot) if args.plot else None
    if not 0 <= args.bootstrap <= 10_000:
        raise UsageError("--bootstrap must be 0..10000")
    if args.session_minutes is not None and not 0 < args.session_minutes <= 24 * 60:
        raise UsageError("--session-minutes must be in (0, 1440]")
    base = game_workload(check_workload(args.base))
    res = parse_size(args.resolution, "--resolution") if args.resolution else None
    ms = read_measurements(Path(args.measurements), base, game=args.game, setting=args.setting,
                           tier=args.tier, resolution=res, session_minutes=args.session_minutes)
    check_informative(ms, len(FACTORS))
    with progress("fitting", steps(ms.rows, args.bootstrap), "fit", enabled=not args.json) as bar:
        sel = select(ms.rows, base, params(), seed=args.seed, bootstrap=args.bootstrap,
                     progress=bar, nested=args.nested)
    fit = sel.fit
    ladder = sel.base  # the base's ladder, or the benchmark's costed as it
    f = fit.factors
    loo = report.summary(fit.loo_fps, fit.rows)
    name = args.name or out.stem
    what = ms.game or Path(args.measurements).name
    provenance = (
        f"fitted by `fidelity workload fit` to {len(ms.rows)} measured FPS figures on "
        f"{len(ms.gpus)} GPUs ({what}, {args.measurements}): model {sel.chosen!r} "
        f"({fit.model.description}), the {ladder.name} tier ladder with its "
        f"limits scaled by alu x{f.alu:.3g}, tex x{f.tex:.3g}, mem x{f.mem:.3g}, cpu x{f.cpu:.3g}; "
        f"leave-one-GPU-out median |error| {loo['median_abs_pct']} % (max {loo['max_abs_pct']} %) "
        f"over {loo['rows']} uncensored rows."
        + ("" if fit.limit_fps is None else
           f" The fit capped the rows that state no cap at a frame limit of {fit.limit_fps:g} FPS "
           "(the game's own limiter); a workload file holds no limit, so the simulator plays "
           "this file uncapped unless a target caps it.")
        + f" Base: {ladder.provenance}"
    )
    workload = scaled_workload(ladder, f, name, f"{what}, costed as {ladder.description}",
                               provenance)
    write_workload(workload, out, header="Written by `fidelity workload fit`: an ordinary "
                   "workload (simulate, fleet, predict, settings seed take it).")
    preds = choose_tiers(workload, fleet_profiles(), params(), args.seed)
    boot_tiers = bootstrap_tiers(ladder, preds, fit.boot.x, params())
    soc_preds = predict_socs(workload, preds, params(), args.seed)
    rep = report.build(ms, base, fit, workload, out, preds, args.seed, boot_tiers,
                       selection=sel, soc_preds=soc_preds)
    if plot is not None:
        from simulator.fit.plot import plot_fit

        plot_fit(rep, plot)
        rep["plot"] = str(plot)
    if args.json:
        for w in rep["warnings"]:  # type: ignore[attr-defined]
            print(f"fidelity workload fit: warning: {w}", file=sys.stderr)
        sys.stdout.write(json.dumps(rep, indent=2) + "\n")
    else:
        print(report.text(rep))
        if plot is not None:
            print(f"plot written to {plot}")
    return 0


def register(workload_sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = workload_sub.add_parser(
        "fit", help="fit a game's cost to FPS measured on a few phones; predict every profile",
        description="Fit a game as the base workload's tier ladder x factors to measured FPS: "
        "nested models (one level on every GPU limit; that and the CPU; ALU, texture, DRAM and "
        "CPU apart) and the naive guesses a studio would try first (the constant, the nearest "
        "measured phone and the mean over the phones scaled by the reference benchmark), chosen "
        "among by leave-one-GPU-out error with the one-standard-error rule (the simplest within "
        "one standard error of the lowest) and ranked beside the guesses as "
        "baselines; report the factors with a bootstrap interval "
        "(over GPUs) and every profile's (and SoC's) predicted FPS and tier; write the chosen "
        "model as a workload file.")
    p.add_argument("--measurements", required=True, metavar="CSV",
                   help="rows of gpu, device (a phone, a SoC or WxH), soc, resolution, tier, "
                   "avg_fps, sustained_fps, minutes, fps_cap; or the shared table of published "
                   "results (with --game)")
    p.add_argument("--out", required=True, metavar="TOML", help="the fitted workload file")
    p.add_argument("--base", default="arena", help="base workload: arena (default), a "
                   "benchmark name or a workload .toml")
    p.add_argument("--name", help="workload name (default: the --out file name)")
    p.add_argument("--game", help="the game's rows of a shared results table")
    p.add_argument("--setting", help="keep the rows whose setting contains this text")
    p.add_argument("--tier", help="the base's tier played where a row names none (default: top)")
    p.add_argument("--resolution", metavar="WxH",
                   help="render resolution of rows that state none (default: the profile's "
                   "reference device)")
    p.add_argument("--session-minutes", type=float, default=None, metavar="M",
                   help="session length of rows that state none (default: none, so their average "
                   "is compared with the cold start)")
    p.add_argument("--bootstrap", type=int, default=100, help="bootstrap resamples (default 100)")
    p.add_argument("--seed", type=int, default=0, help="seed of the bootstrap and the simulations (default 0)")
    p.add_argument("--nested", action="store_true",
                   help="also judge the selection itself left one GPU out (the whole selection "
                   "rerun without each GPU: about as many times slower as there are GPUs)")
    p.add_argument("--plot", metavar="PNG", help="predicted vs measured, per GPU")
    p.add_argument("--json", action="store_true", help="print the whole report as JSON")
    p.set_defaults(func=cmd_fit)
