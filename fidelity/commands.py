"""The subcommands of `fidelity` as light declarations: each one's name and one-line help, in the
order `fidelity --help` lists them, under the group (one package's `register`) that builds its
arguments. The dispatcher (`fidelity.cli`) builds the top-level parser from this table and imports
only the group of the command being run: a subcommand's module (numpy, scipy, FastAPI, moderngl)
is paid for by that subcommand alone. `tests/test_cli.py` checks this table against the parser
the groups build, so a help text changed in its group and not here fails there."""

from __future__ import annotations

# (group, ((command, help), ...)); the groups' loaders are in fidelity.cli (_GROUPS)
COMMANDS: tuple[tuple[str, tuple[tuple[str, str], ...]], ...] = (
    ("simulator", (
        ("devices", "list the GPU profiles, or match GL_RENDERER strings"),
        ("simulate", "simulate one device with one governor"),
        ("fleet", "simulate every device (or a list) with one governor, or against a server"),
        ("calibrate", "fit the cost model to GFXBench results"),
        ("predict", "predict a GFXBench offscreen result, or a game's FPS per tier and its tier, for a device"),
    )),
    ("service", (
        ("serve", "run the quality service (uvicorn); migrates the database first"),
        ("db", "database maintenance"),
        ("analytics", "analytics maintenance"),
        ("settings", "per-GPU settings"),
    )),
    ("demo", (
        ("demo", "end-to-end: server, seeding, a closed-loop fleet, dashboard; the rollouts story "
         "(staged rollouts, one promoted, one reverted, with their evidence) or the fleet story "
         "(every GPU, two mis-seeded ones corrected)"),
    )),
    ("dashboard", (
        ("dashboard", "the dashboard's web pages"),
    )),
    ("renderer", (
        ("tiers", "the renderer's quality tiers and their knobs"),
        ("render", "render the arena headless (EGL): a PNG, per-pass figures, a contact sheet"),
        ("workload", "the measured tier workload the simulator reads"),
    )),
    ("vfx", (
        ("vfx", "flipbook VFX with motion vectors: bake sheets, measure the quality gain"),
    )),
    ("skin", (
        ("skin", "GPU skinning: bake animation textures, their sizes and accuracy"),
    )),
    ("shader-stats", (
        ("shader-stats", "per-tier shader instruction statistics from glslang/SPIRV-Tools"),
    )),
    ("client", (
        ("play", "the arena as a game on this machine's GL, the quality governor live"),
    )),
)


def group_of(command: str) -> str | None:
    """The group that registers `command`; None for a name that is no command."""
    for group, commands in COMMANDS:
        if any(name == command for name, _ in commands):
            return group
    return None
