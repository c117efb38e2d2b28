"""bench/gpu_device.sh, the GPU benches on a lent device machine: what can be checked without one
(the device machine is never a test dependency)."""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "bench" / "gpu_device.sh"


def test_every_wheel_it_carries_is_pinned_in_the_lock() -> None:
    """The device machine reaches no registry: `prepare` downloads each package at the lock's pin,
    and a package the lock no longer pins would make it ask for `name==` (and fail there)."""
    text = SCRIPT.read_text()
    wheels = re.search(r'^WHEELS="([^"]*)"', text, re.M)
    assert wheels is not None
    lock = (ROOT / "requirements.lock").read_text()
    names = wheels.group(1).split()
    assert {"moderngl", "glcontext", "pygltflib", "pydantic"} <= set(names)
    unpinned = [n for n in names if not re.search(rf"^{re.escape(n)}==\S", lock, re.M | re.I)]
    assert unpinned == []


def test_a_wrong_verb_gets_a_usage_line_and_run_says_to_prepare_first(tmp_path: Path) -> None:
    p = subprocess.run(["bash", str(SCRIPT), "bogus"], capture_output=True, text=True, timeout=30)
    assert p.returncode == 2 and p.stderr.startswith("usage: bench/gpu_device.sh prepare|run")
    copy = tmp_path / "repo"  # a checkout without .device: `run` names the step that makes it
    (copy / "bench").mkdir(parents=True)
    shutil.copy(SCRIPT, copy / "bench" / "gpu_device.sh")
    p = subprocess.run(["bash", str(copy / "bench" / "gpu_device.sh"), "run"], capture_output=True,
                       text=True, timeout=30)
    assert p.returncode == 2 and "run 'bench/gpu_device.sh prepare' here first" in p.stderr
