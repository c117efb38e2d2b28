"""The renderer: the arena of "Shading of Spellsouls" (GDC 2018) drawn with moderngl, headless through EGL,
at each quality tier, and what each tier costs and how it looks (the workload export the simulator
reads, in `contracts/`). It imports only `contracts`.

Top level, by role:
- GL plumbing: `context` (the EGL context), `shader_source` (`#include`/`#define` assembly of the
  `.glsl` files in `shaders/`), `texture_formats` (+ `es3_formats.toml`: what ES 3.0 allows of each
  texture), `camera` (matrices), `frame_size` (accepted output sizes).
- The arena and its tiers: `scene` (+ `arena.toml`), `geometry`, `textures`, `lightmap` (the static
  bake), `light_culling` (CPU tiles), `tiers` (+ `tiers.toml`), `variants` (each tier's programs) and
  `arena_renderer` (a frame per call, with per-pass figures).
- Measuring it: `op_cost` (a variant's operations for the cost model; `source_estimate` without the
  shader tools; both fill `stage_cost`), `image_metrics` (PSNR, SSIM), `comparisons` (technique
  against reference), `contact_sheet`, `workload_export`, `credits` (the CC-BY credit in pictures of
  the shared assets).
- Commands: `cli` (`tiers`, `render`, `workload export`), `crowd_cli` (`skin render`).
Sub-packages: `skinning` (GPU skinning), `vfx` (motion-vector flipbooks), `shader_stats` (compiler
statistics from glslang + SPIRV-Tools).

Why the roles above are not sub-packages too: the three that are each have their own shaders,
data and command, and can be used apart from the arena (the arena uses them as libraries), while
the top-level modules are one program read together: `arena_renderer` imports nearly every one of them, and the
measuring modules import the arena's. Folders for them would lengthen every import and the `.glsl`
and `.toml` paths beside them, and separate nothing that can be used apart; this map does what
the folders would.
"""
