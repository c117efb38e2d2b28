"""The docs site's generated parts (fidelity/docs_site.py, bench/measured.py, bench/results.py):
the CLI reference covers every subcommand as `--help` prints it, the HTTP reference every operation
of the OpenAPI document, the Measured page every bench's latest JSON; and nothing a user reads
(README, docs, --help) speaks of development history. `.ci/run` builds the site itself
(`mkdocs build --strict`)."""

from __future__ import annotations

import importlib.util
import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from fidelity.docs_site import api_markdown, cli_markdown, expand_markers, openapi

ROOT = Path(__file__).resolve().parents[1]
HISTORY = re.compile(r"\bissues? #?\d+|\bthe issue\b|\bthis round\b|\bthe audit\b|\blast round\b", re.I)


def _bench_module(name: str) -> object:
    spec = importlib.util.spec_from_file_location(f"bench_{name}", ROOT / "bench" / f"{name}.py")
    assert spec and spec.loader
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def doc() -> dict:
    return openapi()


def test_the_cli_reference_is_every_subcommand_s_help() -> None:
    from fidelity.cli import build_parser
    from fidelity.docs_site import _subparsers

    md = cli_markdown()
    paths: list[list[str]] = []

    def walk(p: object, path: list[str]) -> None:
        for name, sub, _ in _subparsers(p):  # type: ignore[arg-type]
            paths.append([*path, name])
            walk(sub, [*path, name])

    walk(build_parser(), ["fidelity"])
    assert len(paths) > 25
    for path in paths:
        assert f"# `{' '.join(path)}`" in md, path
    assert "usage: fidelity play" in md and "--gpu STRING" in md


def test_no_development_history_where_users_read() -> None:
    texts = {"--help (every subcommand)": cli_markdown(), "README.md": (ROOT / "README.md").read_text()}
    texts |= {str(p.relative_to(ROOT)): p.read_text() for p in (ROOT / "docs").rglob("*.md")}
    texts["the generated HTTP API page"] = api_markdown()
    texts["the generated Measured page"] = _bench_module("measured").measured_markdown()  # type: ignore[attr-defined]
    found = {name: HISTORY.findall(t) for name, t in texts.items()}
    assert {k: v for k, v in found.items() if v} == {}
    assert "%%" not in texts["--help (every subcommand)"]


def test_the_api_reference_lists_every_operation(doc: dict) -> None:
    md = api_markdown(doc)
    ops = [(m.upper(), p) for p, item in doc["paths"].items()
           for m in item if m in ("get", "post", "put", "delete")]
    assert len(ops) > 15
    for method, path in ops:
        assert f"## `{method} {path}`" in md
    assert "### SessionReportIn" in md and "`frame_time_histogram`" in md


def test_the_protocol_page_s_generated_parts(doc: dict) -> None:
    page = expand_markers((ROOT / "docs" / "client-protocol.md").read_text(), doc)
    assert "<!--" not in page  # every marker expanded
    for field in doc["components"]["schemas"]["SessionReportIn"]["properties"]:
        assert f"| `{field}` |" in page, field
    assert "`POST /v1/analytics/sessions`:" in page and "| 409 |" in page and "| 304 |" in page
    from contracts.frame_histogram import FRAME_TIME_EDGES_MS

    assert ", ".join(f"{e:g}" for e in FRAME_TIME_EDGES_MS) in page


def _make_bench_names() -> list[str]:
    """The benches `make bench` runs (bench/run_all.py: every script of bench/ that is a bench)."""
    assert "bench/run_all.py" in (ROOT / "Makefile").read_text().split("\nbench:", 1)[1].split("\n\n", 1)[0]
    return _bench_module("run_all").benches()  # type: ignore[attr-defined,no-any-return]


def test_every_bench_has_its_latest_run_as_json_and_the_measured_page_shows_it() -> None:
    names = _make_bench_names()
    assert len(names) >= 10
    measured = _bench_module("measured")
    page = measured.measured_markdown()  # type: ignore[attr-defined]
    for name in names:
        run = json.loads((ROOT / "bench" / "latest" / f"{name}.json").read_text())
        assert run["bench"] == name and run["argv"][0] == f"bench/{name}.py"
        assert run["date"] and run["commit"] and run["machine"]["cores"] and run["output"]
        assert f"## {name}\n" in page and f"`{run['commit']}`" in page
        assert all(f"    {line}" in page for line in run["output"][:5])
    # the README's headline figures are these files' (python bench/measured.py --readme), not typed
    block = measured.readme_block()  # type: ignore[attr-defined]
    assert block in (ROOT / "README.md").read_text() and block.count("\n- ") >= 2


def test_pages_quote_bench_output_from_the_latest_runs(tmp_path: Path) -> None:
    """A page that discusses a bench's figures quotes its latest output (`<!-- bench table|lines
    NAME ... -->`, expanded as the site is built): the real-games table and the calibration's
    baselines are the JSON's lines, and a quote of a run that is not there stops the build."""
    measured = _bench_module("measured")
    runs = {n: json.loads((ROOT / "bench" / "latest" / f"{n}.json").read_text())
            for n in ("real_games", "calibration")}
    game = measured.expand_quotes((ROOT / "docs" / "your-game.md").read_text())  # type: ignore[attr-defined]
    model = measured.expand_quotes((ROOT / "docs" / "model.md").read_text())  # type: ignore[attr-defined]
    assert "<!-- bench" not in game + model
    table = [x for x in runs["real_games"]["output"] if x.startswith("|")]
    assert len(table) >= 5 and all(x in game for x in table)
    assert all(x in game for x in runs["real_games"]["output"] if x.startswith(("PASS", "MISS")))
    assert f"`{runs['real_games']['commit']}`" in game
    assert all(x in model for x in runs["calibration"]["output"] if x.startswith("  gflops"))
    with pytest.raises(SystemExit, match="no run of nonesuch"):
        measured.expand_quotes("<!-- bench table nonesuch -->", tmp_path)  # type: ignore[attr-defined]


def test_every_bench_script_takes_json() -> None:
    """A bench added later writes JSON too: every script of bench/ runs its main through
    `results.run` (bench/measured.py, which reads them, and bench/run_all.py, which runs them, are
    the scripts that are no bench)."""
    scripts = [p for p in sorted((ROOT / "bench").glob("*.py"))
               if 'if __name__ == "__main__":' in p.read_text() and p.name not in ("measured.py", "run_all.py")]
    assert len(scripts) >= 10
    assert [p.name for p in scripts if "results.run(main, __file__" not in p.read_text()] == []


def test_a_bench_run_with_json_writes_what_it_printed(tmp_path: Path) -> None:
    script = tmp_path / "tiny.py"
    script.write_text(
        '"""A tiny bench: two figures."""\n'
        "import sys\n"
        f"sys.path.insert(0, {str(ROOT / 'bench')!r})\n"
        "import results\n"
        "def main():\n"
        "    print('ratio 2.5x'); results.figure('ratio', 2.5, 'x', 'against the loop')\n"
        "    return 3\n"
        "sys.exit(results.run(main, __file__))\n")
    out = tmp_path / "r" / "tiny.json"
    p = subprocess.run([sys.executable, str(script), "--json", str(out)], capture_output=True, text=True,
                       timeout=60)
    assert p.returncode == 3 and p.stdout == "ratio 2.5x\n"  # the bench's own behaviour, kept
    doc = json.loads(out.read_text())
    assert doc["output"] == ["ratio 2.5x"] and doc["exit_status"] == 3
    assert doc["title"] == "A tiny bench: two figures."
    assert doc["figures"] == [{"name": "ratio", "value": 2.5, "unit": "x", "note": "against the loop"}]
    assert re.fullmatch(r"[0-9a-f]{12}(\+dirty)?|unknown", doc["commit"])
    # and without --json it writes nothing
    p = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=60)
    assert p.returncode == 3 and sorted(x.name for x in (tmp_path / "r").iterdir()) == ["tiny.json"]
