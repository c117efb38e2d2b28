"""Bench verdicts (bench/results.py `verdict`) and `make bench`'s runner (bench/run_all.py): a missed
target fails the bench's run and the whole run's summary; a target this machine cannot judge does not."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
RUNNER = ROOT / "bench" / "run_all.py"


def tiny_bench(path: Path, body: str, rc: int = 0) -> Path:
    """A synthetic bench that judges its targets with the shared helper, as every bench does."""
    path.write_text(
        '"""A tiny bench: targets judged."""\n'
        "import sys\n"
        f"sys.path.insert(0, {str(ROOT / 'bench')!r})\n"
        "import results\n"
        "def main():\n"
        f"{body}"
        f"    return {rc}\n"
        "sys.exit(results.run(main, __file__))\n")
    return path


MISSED = ("    results.verdict('speed-up >= 5x', 2.5 >= 5, '2.50x')\n"
          "    results.verdict('no bytes lost', True)\n")
CANNOT = ("    results.verdict('GPU path >= 5x the CPU path', None, '3.1x',"
          " cannot_judge='GL_RENDERER llvmpipe is a CPU rasterizer')\n"
          "    results.verdict('no bytes lost', True)\n")


def run(*args: object) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, *map(str, args)], capture_output=True, text=True, timeout=120,
                          cwd=ROOT)


def test_a_missed_target_exits_1_and_says_miss(tmp_path: Path) -> None:
    bench = tiny_bench(tmp_path / "missing.py", MISSED)
    p = run(bench)  # without --json too
    assert p.returncode == 1, p.stderr
    assert p.stdout.splitlines() == ["MISS        speed-up >= 5x  (2.50x)", "PASS        no bytes lost"]
    p = run(bench, "--json", tmp_path / "r" / "missing.json")
    assert p.returncode == 1
    doc = json.loads((tmp_path / "r" / "missing.json").read_text())
    assert doc["exit_status"] == 1
    assert doc["verdicts"] == [{"name": "speed-up >= 5x", "verdict": "MISS", "detail": "2.50x"},
                               {"name": "no bytes lost", "verdict": "PASS", "detail": ""}]


def test_no_verdict_names_the_machine_and_exits_0(tmp_path: Path) -> None:
    p = run(tiny_bench(tmp_path / "gpu.py", CANNOT))
    assert p.returncode == 0, p.stderr
    first = p.stdout.splitlines()[0]
    assert first.startswith("NO VERDICT  GPU path >= 5x the CPU path")
    assert "llvmpipe is a CPU rasterizer" in first
    # a NO VERDICT without its reason is a bench's bug, not a quiet pass
    p = run(tiny_bench(tmp_path / "bad.py", "    results.verdict('x', None)\n"))
    assert p.returncode == 1 and "needs the reason" in p.stderr


def test_the_bench_own_failure_status_is_kept(tmp_path: Path) -> None:
    assert run(tiny_bench(tmp_path / "three.py", "    results.verdict('ok', True)\n", rc=3)).returncode == 3


def test_the_runner_runs_every_bench_and_its_summary_follows_the_verdicts(tmp_path: Path) -> None:
    missing = tiny_bench(tmp_path / "missing.py", MISSED)
    cannot = tiny_bench(tmp_path / "gpu.py", CANNOT)
    crash = tiny_bench(tmp_path / "crash.py", "    raise RuntimeError('boom')\n")
    fine = tiny_bench(tmp_path / "fine.py", "    results.verdict('fine', True, '1.0x')\n")
    out = tmp_path / "results"
    # the missed target comes first: the benches after it still run
    p = run(RUNNER, "--results", out, missing, cannot, crash, fine)
    assert p.returncode == 1, p.stderr
    table = p.stdout.split("=== verdicts\n", 1)[1].splitlines()
    assert table[0].split() == ["bench", "verdict", "target", "(this", "run)"]
    rows = [list(re.match(r"(\S+) +(PASS|MISS|NO VERDICT|FAILED) ", line).groups())  # type: ignore[union-attr]
            for line in table[1:-1]]
    assert rows == [["missing", "MISS"], ["missing", "PASS"], ["gpu", "NO VERDICT"], ["gpu", "PASS"],
                    ["crash", "FAILED"], ["fine", "PASS"]]
    assert table[-1] == "3 PASS, 1 MISS, 1 NO VERDICT, 1 FAILED over 4 benches"
    assert sorted(f.name for f in out.iterdir()) == ["crash.json", "fine.json", "gpu.json", "missing.json"]
    # what passes, or cannot be judged here, passes the run
    p = run(RUNNER, "--results", tmp_path / "ok", cannot, fine)
    assert p.returncode == 0, p.stdout
    assert p.stdout.rstrip().endswith("2 PASS, 0 MISS, 1 NO VERDICT, 0 FAILED over 2 benches")
    # and the table of runs already written, without running them again
    p = run(RUNNER, "--summarize", tmp_path / "ok")
    assert p.returncode == 0 and "=== gpu" not in p.stdout and "fine        PASS" not in p.stdout
    assert "NO VERDICT  GPU path >= 5x the CPU path" in p.stdout


def test_a_typo_gets_a_usage_line() -> None:
    p = run(RUNNER, "no_such_bench")
    assert p.returncode == 2 and "no such bench" in p.stderr and "Traceback" not in p.stderr


# measures where a batch's CPU goes, phase by phase, and judges nothing (bench/service_load.py
# holds the ingest target)
FIGURES_ONLY = {"ingest_cpu"}


def _every_bench() -> list[str]:
    sys.path.insert(0, str(ROOT / "bench"))
    try:
        from run_all import benches
    finally:
        sys.path.remove(str(ROOT / "bench"))
    return [b for b in benches() if b not in FIGURES_ONLY]


@pytest.mark.parametrize("name", _every_bench())
def test_the_benches_judge_their_targets_with_the_helper(name: str) -> None:
    """Every bench `make bench` runs prints its targets through `verdict` (no bare PASS/FAIL), so
    the summary table holds them (bench/rollouts_attack.py printed one line of its own, and the
    table had nothing of it)."""
    text = (ROOT / "bench" / f"{name}.py").read_text()
    assert "verdict(" in text
    assert "'FAIL'" not in text and '"FAIL"' not in text
