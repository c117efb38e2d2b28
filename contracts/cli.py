"""CLI conventions shared by every subcommand group of the `fidelity` console script.

Bad input raises `UsageError`; the dispatcher (`fidelity.cli.main`) prints it as one line,
`fidelity CMD: error: ...`, and exits with `EXIT_USAGE` (2, as argparse does for its own errors).
A missing capability of the machine (no GL context, no shader tools) exits with `EXIT_UNAVAILABLE`.
"""

from __future__ import annotations

import os
import re
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

EXIT_OK = 0
EXIT_UNAVAILABLE = 1
EXIT_USAGE = 2

# GL_MAX_TEXTURE_SIZE of common mobile GPUs and of llvmpipe; larger frames are not a phone's
MAX_FRAME_SIDE = 8192


class UsageError(Exception):
    """Bad input from the user: reported as one line and exit status 2."""


class Unavailable(RuntimeError):
    """A capability this machine lacks (a GL context, the shader tools, a browser): reported as one
    line and exit status `EXIT_UNAVAILABLE`. Each room raises its own subclass; the dispatcher
    catches this base, so it need not import the room that raised it."""


def print_json(doc: object) -> None:
    """A command's `--json` answer: one indented document on stdout, nothing else."""
    import json

    sys.stdout.write(json.dumps(doc, indent=2) + "\n")


def parse_size(text: str, flag: str = "--size", max_side: int = MAX_FRAME_SIDE) -> tuple[int, int]:
    m = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", text)
    if not m:
        raise UsageError(f"{flag} {text!r}: expected WIDTHxHEIGHT, e.g. 1280x720")
    w, h = int(m.group(1)), int(m.group(2))
    if not (1 <= w <= max_side and 1 <= h <= max_side):
        raise UsageError(f"{flag} {text!r}: each side must be 1..{max_side} pixels")
    return w, h


def check_output(path: str, suffix: str = ".png") -> Path:
    """Fail before the work, not after, when the output cannot be written."""
    p = Path(path)
    if p.suffix.lower() != suffix:
        raise UsageError(f"{path!r}: expected a {suffix} file name")
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.is_dir():
        raise UsageError(f"{path!r}: directory {str(parent)!r} does not exist")
    if not os.access(parent, os.W_OK) or (p.exists() and not os.access(p, os.W_OK)):
        raise UsageError(f"{path!r}: not writable")
    return p


def writable_dir(path: Path, flag: str) -> Path:
    """An output directory, created if missing; UsageError if it cannot be written."""
    if path.exists() and not path.is_dir():
        raise UsageError(f"{flag} {str(path)!r}: exists and is not a directory")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"{flag} {str(path)!r}: cannot create the directory ({exc.strerror or exc})") from exc
    if not os.access(path, os.W_OK | os.X_OK):
        raise UsageError(f"{flag} {str(path)!r}: not a writable directory")
    return path


def progress_bar(label: str, total: float, unit: str = "step", enabled: bool = True, **kw: Any) -> Any:
    """A tqdm bar on stderr, shown only on a terminal (`disable=None`) and never when `enabled` is
    false (`--json`), so logs and piped JSON get no bar."""
    from tqdm import tqdm

    return tqdm(total=total, desc=label, unit=unit, file=sys.stderr, leave=False,
                disable=None if enabled else True, **kw)


@contextmanager
def progress(label: str, total: int, unit: str = "step",
             enabled: bool = True) -> Iterator[Callable[[int], None]]:
    """`with progress(...) as update: update(1)` over `total` steps."""
    with progress_bar(label, total, unit, enabled) as bar:
        yield bar.update


@contextmanager
def fraction_progress(label: str, enabled: bool = True) -> Iterator[Callable[[float], None]]:
    """Progress as a fraction 0..1 of the work (the simulator reports its own)."""
    with progress_bar(label, 1000, "‰", enabled,
                      bar_format="{desc}: {percentage:3.0f}%|{bar}| {elapsed}<{remaining}") as bar:
        state = {"n": 0}

        def update(frac: float) -> None:
            n = int(frac * 1000)
            if n > state["n"]:
                bar.update(n - state["n"])
                state["n"] = n

        yield update
