"""`make bench`: run every bench, each to its end whatever the others did, then one table of every
target's verdict (from each bench's JSON, bench/results.py) and an exit status that follows it:
1 when any target was missed or any bench failed (a non-zero exit, or no JSON written), else 0.
A NO VERDICT (a target this machine cannot judge, e.g. a GPU target on llvmpipe) fails nothing.

    python bench/run_all.py [--results DIR] [BENCH ...]   # BENCH: a name (skinning) or a script path
    python bench/run_all.py --summarize DIR               # the table of JSON files already written

Each bench runs with its defaults and `--json DIR/<name>.json` (default DIR: out/bench; the
committed latest runs are bench/latest, refreshed by `--results bench/latest`).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
FAILED = "FAILED"  # a bench that exited non-zero on its own, or wrote no JSON: not a target's verdict


def benches() -> list[str]:
    """Every bench of bench/: a script that runs its main through `results.run` (a bench added
    later is run too, with no list to keep)."""
    return [p.stem for p in sorted((ROOT / "bench").glob("*.py"))
            if "results.run(main, __file__" in p.read_text() and p.name != Path(__file__).name]


def script_of(bench: str) -> Path:
    path = Path(bench)
    if path.suffix == ".py":
        return path if path.is_absolute() else Path.cwd() / path
    return ROOT / "bench" / f"{bench}.py"


def run_one(script: Path, results: Path) -> Path:
    out = results / f"{script.stem}.json"
    out.unlink(missing_ok=True)  # a JSON left by an earlier run must not stand in for this one
    print(f"\n=== {script.stem}: {script.relative_to(ROOT) if script.is_relative_to(ROOT) else script}",
          flush=True)
    t0 = time.perf_counter()
    rc = subprocess.run([sys.executable, str(script), "--json", str(out)], cwd=ROOT).returncode
    print(f"=== {script.stem}: exit {rc} in {time.perf_counter() - t0:.0f} s", flush=True)
    if not out.is_file():  # killed before results.run could write it: the table still says so
        out.write_text(json.dumps({"bench": script.stem, "exit_status": rc, "verdicts": [],
                                   "no_json": True}) + "\n")
    return out


def rows_of(doc: dict[str, Any]) -> list[tuple[str, str, str, str]]:
    """(bench, verdict, target, detail) rows of one run."""
    name, rc = str(doc.get("bench", "?")), int(doc.get("exit_status", 1))
    rows = [(name, str(v["verdict"]), str(v["name"]), str(v.get("detail", "")))
            for v in doc.get("verdicts", [])]
    missed = any(r[1] == "MISS" for r in rows)
    if doc.get("no_json"):
        rows.append((name, FAILED, "the bench wrote no JSON", f"exit {rc}"))
    elif rc != 0 and not missed:  # crashed, or a bench that judges its targets without `verdict`
        rows.append((name, FAILED, "the bench's exit status", f"exit {rc} (see its output above)"))
    elif not rows:
        rows.append((name, "-", "(no target stated)", f"exit {rc}"))
    return rows


def summary(docs: list[dict[str, Any]]) -> tuple[list[str], int]:
    """The table's lines and the exit status it gives."""
    rows = [r for d in docs for r in rows_of(d)]
    width = max([len(r[0]) for r in rows] + [5])
    lines = [f"{'bench':<{width}}  {'verdict':<10}  target (this run)"]
    for bench, state, target, detail in rows:
        lines.append(f"{bench:<{width}}  {state:<10}  {target}" + (f"  ({detail})" if detail else ""))
    count = {s: sum(r[1] == s for r in rows) for s in ("PASS", "MISS", "NO VERDICT", FAILED)}
    lines.append(", ".join(f"{n} {s}" for s, n in count.items()) + f" over {len(docs)} benches")
    return lines, int(count["MISS"] > 0 or count[FAILED] > 0)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("benches", nargs="*", metavar="BENCH", help="names or script paths (default: every bench)")
    ap.add_argument("--results", type=Path, default=ROOT / "out" / "bench", help="where the JSON goes")
    ap.add_argument("--summarize", type=Path, metavar="DIR", help="only the table of DIR/*.json")
    args = ap.parse_args(argv)
    if args.summarize is not None:
        files = sorted(args.summarize.glob("*.json"))
        if not files:
            ap.error(f"no bench JSON in {args.summarize}")
    else:
        scripts = [script_of(b) for b in (args.benches or benches())]
        if missing := [str(s) for s in scripts if not s.is_file()]:
            ap.error(f"no such bench: {', '.join(missing)} (benches: {', '.join(benches())})")
        args.results.mkdir(parents=True, exist_ok=True)
        files = [run_one(s, args.results) for s in scripts]
    lines, rc = summary([json.loads(f.read_text()) for f in files])
    print("\n=== verdicts", *lines, sep="\n")
    return rc


if __name__ == "__main__":
    sys.exit(main())
