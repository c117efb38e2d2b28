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
  shader tools), `image_metrics` (PSNR, SSIM), `comparisons` (technique against reference),
  `contact_sheet`, `workload_export`, `credits` (the CC-BY credit in pictures of the shared assets).
- Commands: `cli` (`tiers`, `render`, `workload export`), `crowd_cli` (`skin render`).
Sub-packages: `skinning` (GPU skinning), `vfx` (motion-vector flipbooks), `shader_stats` (compiler
statistics from glslang + SPIRV-Tools).
"""
