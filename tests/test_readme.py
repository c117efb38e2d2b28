"""README.md as a new user meets it: short, every link leads somewhere, and the studio's path in
five steps runs as written, in order, on a fresh clone (the set-up's `.venv` lent to it: building
one is `make`'s job, tested by every run of `make test`): measure (the example file), fit, seed,
serve, link the client. The only change to the commands: port 8000 becomes a free one, since tests
run side by side."""

from __future__ import annotations

import os
import re
import subprocess
from pathlib import Path

from .servers import free_port

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
START, END = "<!-- --8<-- [start:studio-path] -->", "<!-- --8<-- [end:studio-path] -->"


def _studio_path() -> str:
    text = README.read_text()
    block = text.split(START, 1)[1].split(END, 1)[0]
    m = re.search(r"```sh\n(.*?)```", block, re.S)
    assert m, "the five steps are one ```sh block between the snippet markers"
    return m.group(1)


def test_the_readme_is_short_and_its_links_lead_somewhere() -> None:
    text = README.read_text()
    assert len(text.splitlines()) <= 260
    first = text.split("\n\n")[1]  # what fidelity is and for whom, first
    assert "GPU" in first and "studio" in first
    assert text.index("make demo") < text.index("## A studio's path")
    for target in re.findall(r"\]\(([^)#:]+)(?:#[^)]*)?\)", text):
        assert (ROOT / target).exists(), target


def test_the_studio_s_five_steps_run_as_written_on_a_fresh_clone(tmp_path: Path) -> None:
    script = _studio_path()
    steps = [line for line in script.splitlines() if re.match(r"# \d\. ", line)]
    assert [s[2] for s in steps] == list("12345")
    assert "examples/my_phones.csv" in script and "workload fit" in script and "settings seed" in script

    clone = tmp_path / "clone"
    subprocess.run(["git", "clone", "--quiet", str(ROOT), str(clone)], check=True, timeout=120)
    (clone / ".venv").symlink_to(ROOT / ".venv")
    port = str(free_port())
    body = script.replace("8000", port)
    runner = clone / "studio-path.sh"
    runner.write_text("set -euo pipefail\ntrap 'kill $(jobs -p) 2>/dev/null || true' EXIT\n" + body)
    env = {k: v for k, v in os.environ.items() if not k.startswith("FIDELITY_")}
    p = subprocess.run(["bash", str(runner)], cwd=clone, env=env, capture_output=True, text=True, timeout=900)
    assert p.returncode == 0, (p.stdout[-3000:], p.stderr[-3000:])
    out = p.stdout
    assert (clone / "out" / "my_game.toml").is_file()  # the fit wrote the game
    assert re.search(r"seeded \d+ of \d+ GPUs", out), out[-2000:]
    assert '"status"' in out  # /readyz answered
    last = out.strip().splitlines()[-1]
    assert re.match(r"report \w+: delivered \['\w+'\], pending 0$", last), out[-2000:]
    assert (clone / "out" / "game-state" / "install_id").is_file()
