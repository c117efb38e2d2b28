"""GPU skinning from baked animation textures (the talk's "one float per instance").

The package owns the whole path from a skinned glTF 2.0 character to skinned vertices: the loader
(`gltf`), generated rigs and a low-poly unit that need no assets (`rigs`, `models`), the exact reference
evaluator (`reference`, `dualquat`), the animation-texture bake (`bake`), the CPU mirror of the shader
(`mirror`), the GPU programs, texture upload, transform-feedback read-back and instanced draw (`gpu`),
the CPU-skinning baseline (`cpu_skinning`), the tier knobs -> crowd passes entry point of the arena
(`crowd`), the accuracy measurement (`accuracy`) and the `fidelity skin` command (`cli`).
"""
