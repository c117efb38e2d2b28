"""Start-up of the `fidelity` console script: `fidelity --version` and `fidelity devices --match X`
against `python -c pass` (the interpreter's own start-up, the floor) in the same run.

Each command runs `--reps` times (default 15), all interleaved so that load on the machine
falls on all of them alike; the figures are medians of wall time (what a user waits) and of the
child's CPU time (user + system: what the command itself costs, less sensitive to other load).
Targets (on wall time): `fidelity --version` <= 0.15 s, `fidelity devices --match X` <= 0.4 s.
Exit status 1 when a target is missed.

`fidelity devices --match X` reads the profiles from the on-disk cache of validated data
(`device_profiles.profile_cache`, in `$XDG_CACHE_HOME`), as every call after the first one with the
same profile files does; the target is judged on it. Its first call (a new install, a changed profile
file, FIDELITY_PROFILES's copy) parses and validates the files and writes the cache: the row "no
cache" runs it each time in an empty XDG_CACHE_HOME of its own, printed beside it, unjudged.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.results import figure, verdict

FIDELITY = str(Path(sys.executable).with_name("fidelity"))
COMMANDS: dict[str, list[str]] = {
    "python -c pass": [sys.executable, "-c", "pass"],
    "fidelity --version": [FIDELITY, "--version"],
    "fidelity devices --match X": [FIDELITY, "devices", "--match", "Adreno (TM) 330"],
    "fidelity devices --match X, no cache": [FIDELITY, "devices", "--match", "Adreno (TM) 330"],
}
COLD = "fidelity devices --match X, no cache"  # each run in an empty XDG_CACHE_HOME
TARGETS_S = {"fidelity --version": 0.15, "fidelity devices --match X": 0.4}


def once(cmd: list[str], cold: bool = False) -> tuple[float, float]:
    """(wall s, CPU s) of one run of `cmd`, its output discarded; a failure stops the bench. `cold`:
    in an empty cache folder of its own."""
    with tempfile.TemporaryDirectory(prefix="cli-startup-") as empty:
        env = {**os.environ, "XDG_CACHE_HOME": empty} if cold else None
        return _once(cmd, env)


def _once(cmd: list[str], env: dict[str, str] | None) -> tuple[float, float]:
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env)
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    proc.returncode = os.waitstatus_to_exitcode(status)
    err = proc.stderr.read().decode() if proc.stderr else ""
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} exited {proc.returncode}: {err.strip()[-500:]}")
    return wall, usage.ru_utime + usage.ru_stime


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--reps", type=int, default=15, help="runs of each command (default 15)")
    args = ap.parse_args()
    if args.reps < 1:
        ap.error("--reps must be >= 1")
    for name, cmd in COMMANDS.items():  # warm the page cache, the bytecode and data caches: not measured
        once(cmd, name == COLD)
    load_before = os.getloadavg()[0]
    wall: dict[str, list[float]] = {name: [] for name in COMMANDS}
    cpu: dict[str, list[float]] = {name: [] for name in COMMANDS}
    for _ in range(args.reps):
        for name, cmd in COMMANDS.items():
            w, c = once(cmd, name == COLD)
            wall[name].append(w)
            cpu[name].append(c)
    load = max(load_before, os.getloadavg()[0])
    print(f"== CLI start-up: median of {args.reps} runs each, interleaved; {os.cpu_count()} cores, "
          f"load average {load:.2f} (1 min) during the run")
    base = statistics.median(wall["python -c pass"])
    print(f"{'command':37} {'wall s':>8} {'x python':>9} {'CPU s':>8} {'min wall':>9} {'max wall':>9}")
    for name in COMMANDS:
        w, c = statistics.median(wall[name]), statistics.median(cpu[name])
        print(f"{name:37} {w:8.3f} {w / base:9.1f} {c:8.3f} {min(wall[name]):9.3f} {max(wall[name]):9.3f}")
        figure(f"{name}: wall", w, "s", f"median of {args.reps}; python -c pass {base:.3f} s in the same run")
        figure(f"{name}: CPU", c, "s", f"median of {args.reps}, user + system")
    missed = 0
    for name, target in TARGETS_S.items():
        w = statistics.median(wall[name])
        missed += not verdict(f"{name}: median wall <= {target} s", w <= target,
                              f"{w:.3f} s, {w - base:+.3f} s over python -c pass; CPU "
                              f"{statistics.median(cpu[name]):.3f} s; load average {load:.2f}")
    if missed and load > (os.cpu_count() or 1):
        print(f"(the machine was loaded: load average {load:.2f} on {os.cpu_count()} cores; the CPU "
              "column is the commands' own cost)")
    return 1 if missed else 0

if __name__ == "__main__":
    from bench import results  # the same run, and its figures as JSON with --json PATH

    sys.exit(results.run(main, __file__))
