"""The docs' Measured page from the latest run's JSON (`bench/latest/*.json`, written by each
bench's `--json PATH`, see bench/results.py): per bench, the date, the machine, the commit and the
command of its run, its headline figures and everything it printed. `mkdocs build` calls
`measured_markdown()` (fidelity/docs_hooks.py); run as a script it prints the page, or with
`--readme` rewrites README.md's headline block (between `<!-- measured:begin -->` and
`<!-- measured:end -->`) from the same files. A hand-written docs page quotes a bench's latest
output where it discusses it (`expand_quotes`: `<!-- bench table NAME -->`, its first table;
`<!-- bench lines NAME REGEX -->`, the lines matching REGEX), so no figure there is typed. Nothing
here is a figure of its own.

    python bench/measured.py [--results DIR] [--readme]
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "bench" / "latest"
# the figures the README quotes: (bench, figure name)
README_FIGURES: list[tuple[str, str]] = [
    ("calibration", "cost model, leave-one-out median |error|"),
    ("calibration", "cost model, leave-one-out max |error|"),
    ("fleet_throughput", "simulated device-frames per second"),
    ("fleet_throughput", "engine over the previous (numpy) engine"),
    ("service_load", "postgresql ingest"),
]
BEGIN, END = "<!-- measured:begin -->", "<!-- measured:end -->"


def load(results: Path = RESULTS) -> list[dict[str, Any]]:
    return [json.loads(p.read_text()) for p in sorted(results.glob("*.json"))]


def _value(f: dict[str, Any]) -> str:
    v = f["value"]
    if isinstance(v, float) and v.is_integer() and abs(v) >= 1000:
        v = int(v)  # a rate counted in whole reports: 16,270, not 16270.0
    return f"{v:,}" if isinstance(v, int) and not isinstance(v, bool) else str(v)


def measured_markdown(results: Path = RESULTS) -> str:
    runs = load(results)
    out = ["# Measured\n",
           "Every figure on this page comes from a benchmark's own JSON (`bench/<name>.py --json PATH`), "
           "the latest committed run of each (`bench/latest/`), turned into this page by "
           "`bench/measured.py` when the docs are built. Each bench measures against a baseline in the same "
           "run (the machines are shared and noisy), so the ratios travel better than the absolute figures. "
           "A bench run in a quick mode says so in its command.\n"]
    if not runs:
        return "\n".join([*out, "No bench results are committed yet.\n"])
    machines = sorted({f"{r['machine']['cpu']}, {r['machine']['cores']} cores" for r in runs})
    out.append(f"Machine{'s' if len(machines) > 1 else ''}: {'; '.join(machines)}.\n")
    out.append("| bench | date (UTC) | commit | options | exit |")
    out.append("| --- | --- | --- | --- | --- |")
    for r in runs:
        opts = " ".join(r["argv"][1:])
        out.append(f"| [{r['bench']}](#{r['bench']}) | {r['date'][:16].replace('T', ' ')} | `{r['commit']}` | "
                   f"{f'`{opts}`' if opts else 'defaults'} | {r['exit_status']} |")
    out.append("")
    for r in runs:
        out.append(f"## {r['bench']}\n")
        out.append(f"{r['title']}\n")
        m = r["machine"]
        out.append(f"`{' '.join(r['argv'])}` on {r['date'].replace('T', ' ')}, {m['cpu']} "
                   f"({m['cores']} cores), {m['system']}, Python {m['python']}; commit `{r['commit']}`; "
                   f"{r['seconds']} s; exit status {r['exit_status']}.\n")
        if r["figures"]:
            out.append("| figure | value | note |\n| --- | --- | --- |")
            out += [f"| {f['name']} | {_value(f)} {f['unit']} | {f['note']} |" for f in r["figures"]]
            out.append("")
        out.append("??? note \"everything it printed\"\n")
        out.append("    ```text")
        out += [f"    {line}" for line in r["output"]]
        out.append("    ```\n")
    return "\n".join(out)


QUOTE = re.compile(r"<!-- bench (table|lines) (\w+)(?: (.+?))? -->")


def _latest(bench: str, results: Path) -> dict[str, Any]:
    path = results / f"{bench}.json"
    if not path.exists():
        raise SystemExit(f"bench/latest has no run of {bench}")
    return dict(json.loads(path.read_text()))


def _source(r: dict[str, Any]) -> str:
    opts = " ".join(r["argv"][1:])
    return (f"*`{r['argv'][0]}{' ' + opts if opts else ''}`, its latest run (`bench/latest/{r['bench']}.json`: "
            f"commit `{r['commit']}`, {r['date'][:10]}, exit status {r['exit_status']}).*")


def quote(kind: str, bench: str, pattern: str | None = None, results: Path = RESULTS) -> str:
    """What a docs page shows of a bench's latest output: its first markdown table (`table`), or
    the lines matching `pattern` (`lines`, as printed), with the run they come from."""
    r = _latest(bench, results)
    lines: list[str] = r["output"]
    if kind == "table":
        start = next((i for i, x in enumerate(lines) if x.startswith("|")), None)
        if start is None:
            raise SystemExit(f"{bench}'s latest output has no table")
        end = next((i for i in range(start, len(lines)) if not lines[i].startswith("|")), len(lines))
        return "\n".join([*lines[start:end], "", _source(r)])
    got = [x for x in lines if pattern and re.search(pattern, x)]
    if not got:
        raise SystemExit(f"no line of {bench}'s latest output matches {pattern!r}")
    return "\n".join(["```text", *got, "```", "", _source(r)])


def expand_quotes(markdown: str, results: Path = RESULTS) -> str:
    return QUOTE.sub(lambda m: quote(m.group(1), m.group(2), m.group(3), results), markdown)


def readme_block(results: Path = RESULTS) -> str:
    runs = {r["bench"]: r for r in load(results)}
    lines = [BEGIN]
    for bench, name in README_FIGURES:
        r = runs.get(bench)
        f = next((f for f in (r or {}).get("figures", []) if f["name"] == name), None)
        if r is None or f is None:
            raise SystemExit(f"bench/latest has no figure {name!r} of {bench}")
        lines.append(f"- {name}: **{_value(f)} {f['unit']}**".rstrip() + f" ({bench}, {r['date'][:10]})")
    lines.append(END)
    return "\n".join(lines)


def rewrite_readme(readme: Path = ROOT / "README.md", results: Path = RESULTS) -> bool:
    text = readme.read_text()
    new = re.sub(re.escape(BEGIN) + r".*?" + re.escape(END), lambda _m: readme_block(results), text, flags=re.S)
    if new != text:
        readme.write_text(new)
    return new != text


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--results", type=Path, default=RESULTS)
    ap.add_argument("--readme", action="store_true", help="rewrite README.md's headline figures")
    args = ap.parse_args(argv)
    if args.readme:
        print("README.md", "rewritten" if rewrite_readme(results=args.results) else "unchanged")
    else:
        print(measured_markdown(args.results))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
