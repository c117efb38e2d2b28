"""Flipbook VFX with motion vectors (Spellsouls, GDC 2018: "spritesheets! ...at low FPS they stutter").

The package owns the whole chain for one effect: a high-frame-rate source simulation that keeps its own
flow (`source`), the baker that turns it into a colour flipbook and a motion-vector sheet with a JSON of
metadata (`bake`), the CPU reference of the runtime methods (step, cross-fade, the talk's motion-vector
interpolation and a symmetric variant, `interpolate`) that `renderer/shaders/flipbook.glsl` mirrors, the
measurement against the source's ground truth (`compare`), and the `fidelity vfx` subcommands (`cli`).
Placing effects in a scene belongs to the renderer.
"""
