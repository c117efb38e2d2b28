"""Every benchmark's figures as JSON: `python bench/X.py ... --json PATH` runs the bench as it always
runs (same arguments, same printed tables, same exit status) and also writes PATH:

    {"bench": "governors", "title": <the docstring's first line>, "argv": [...],
     "date": <UTC, ISO 8601>, "machine": {...}, "commit": <git HEAD, "+dirty" when changed>,
     "exit_status": 0, "seconds": <wall time>, "figures": [{"name", "value", "unit", "note"}],
     "verdicts": [{"name", "verdict", "detail"}], "output": [<every line the bench printed>]}

`figures` are the headline figures a bench names with `figure(...)` where it prints them; `output`
is everything it printed, so no figure exists only on a terminal. `verdicts` are its targets, each
judged with `verdict(...)`: PASS, MISS, or NO VERDICT where this machine cannot judge it (a GPU
target on a CPU rasterizer: the reason names the machine). A MISS makes the run's exit status 1
(with or without --json); a NO VERDICT does not. `bench/run_all.py` (`make bench`) runs every bench
and tabulates the verdicts of all. `bench/measured.py` turns the
latest run's files (`bench/latest/*.json`, committed) into the docs' Measured page.
"""

from __future__ import annotations

import io
import json
import os
import platform
import subprocess
import sys
import time
from collections.abc import Callable
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "bench" / "latest"
_FIGURES: list[dict[str, Any]] = []
_VERDICTS: list[dict[str, str]] = []
PASS, MISS, NO_VERDICT = "PASS", "MISS", "NO VERDICT"


def figure(name: str, value: float | int | str | None, unit: str = "", note: str = "") -> None:
    """A headline figure of this run (printed by the bench as well): kept for the JSON."""
    if isinstance(value, float):
        value = float(f"{value:.4g}")
    _FIGURES.append({"name": name, "value": value, "unit": unit, "note": note})


def verdict(name: str, passed: bool | None, detail: str = "", *, cannot_judge: str = "") -> bool:
    """One target's verdict, printed as one line and kept for the JSON and the exit status.

    `name` states the target ("low >= 3x cheaper than ultra"), `detail` what this run measured
    ("5.93x"). `passed=None` is NO VERDICT: this machine cannot judge the target, and
    `cannot_judge` must say why, naming the machine ("GL_RENDERER llvmpipe (...) is a CPU
    rasterizer"). Returns whether the target was met (False for NO VERDICT)."""
    if passed is None:
        if not cannot_judge:
            raise ValueError(f"NO VERDICT on {name!r} needs the reason this machine cannot judge it")
        state, detail = NO_VERDICT, "; ".join(x for x in (detail, f"not judged here: {cannot_judge}") if x)
    else:
        state = PASS if passed else MISS
    _VERDICTS.append({"name": name, "verdict": state, "detail": detail})
    print(f"{state:<10}  {name}" + (f"  ({detail})" if detail else ""), flush=True)
    return bool(passed)


def verdicts() -> list[dict[str, str]]:
    """The verdicts recorded so far in this process."""
    return list(_VERDICTS)


def exit_status(rc: int) -> int:
    """The bench's own exit status, made 1 when a target was missed and it said 0."""
    return 1 if rc == 0 and any(v["verdict"] == MISS for v in _VERDICTS) else rc


def machine() -> dict[str, Any]:
    cpu = ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"cpu": cpu or platform.processor(), "cores": os.cpu_count(), "system": platform.platform(),
            "python": platform.python_version()}


def commit() -> str:
    try:
        head = subprocess.run(["git", "rev-parse", "--short=12", "HEAD"], cwd=ROOT, capture_output=True,
                              text=True, timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=ROOT,
                               capture_output=True, text=True, timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return head + ("+dirty" if dirty else "")


class _Tee(io.TextIOBase):
    def __init__(self, out: Any) -> None:
        self.out, self.buf = out, io.StringIO()

    def write(self, s: str) -> int:
        self.buf.write(s)
        return self.out.write(s)

    def flush(self) -> None:
        self.out.flush()

    def isatty(self) -> bool:
        return False


def pop_json_arg(argv: list[str]) -> tuple[Path | None, list[str]]:
    """`--json PATH` (or `--json=PATH`) taken out of argv; the rest is the bench's own."""
    out: Path | None = None
    rest: list[str] = []
    it = iter(argv)
    for a in it:
        if a == "--json":
            nxt = next(it, None)
            if nxt is None:
                raise SystemExit("--json needs a PATH")
            out = Path(nxt)
        elif a.startswith("--json="):
            out = Path(a.split("=", 1)[1])
        else:
            rest.append(a)
    return out, rest


def run(main: Callable[..., Any], file: str, *, takes_argv: bool = False) -> int:
    """Run a bench's `main` as its `if __name__ == "__main__"` did, writing `--json PATH` too."""
    path, rest = pop_json_arg(sys.argv[1:])
    sys.argv[1:] = rest
    if path is None:
        rc = main(rest) if takes_argv else main()
        return exit_status(int(rc or 0))
    tee = _Tee(sys.stdout)
    t0 = time.perf_counter()
    rc_: Any = 0
    failure: BaseException | None = None
    sys.stdout = tee  # type: ignore[assignment]
    try:
        rc_ = main(rest) if takes_argv else main()
    except SystemExit as exc:
        rc_ = exc.code
    except Exception as exc:  # a run that failed is a run too: its JSON says how, then it raises
        import traceback

        tee.buf.write("".join(traceback.format_exception(exc)))
        rc_, failure = 1, exc
    finally:
        sys.stdout = tee.out
    rc = exit_status(rc_ if isinstance(rc_, int) else (0 if rc_ is None else 1))
    doc_ = sys.modules["__main__"].__doc__ or ""
    name = Path(file).stem
    doc = {"bench": name, "title": doc_.strip().split("\n\n")[0].replace("\n", " "),
           "argv": [f"bench/{name}.py", *rest], "date": datetime.now(UTC).isoformat(timespec="seconds"),
           "machine": machine(), "commit": commit(), "exit_status": rc,
           "seconds": round(time.perf_counter() - t0, 1), "figures": list(_FIGURES),
           "verdicts": list(_VERDICTS),
           "output": tee.buf.getvalue().rstrip("\n").split("\n")}
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(doc, indent=1) + "\n")
    print(f"wrote {path}", file=sys.stderr)
    if failure is not None:
        raise failure
    return rc


# A bench imports this file as `results` (bench/ is its sys.path[0]) or as `bench.results`; both names
# are this one module, so the figures and verdicts recorded under either reach `run`.
sys.modules.setdefault("results", sys.modules[__name__])
sys.modules.setdefault("bench.results", sys.modules[__name__])
