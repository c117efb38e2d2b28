"""Skinned rigs made in code and exported as .glb through pygltflib, so that everything (tests, the
arena's unit, the demo) runs without the shared assets and goes through the same loader as real files.

- `twist_rig`: a cylinder on two joints, the tip twisting about the axis to 90 and 180 degrees and on
  round to 360 (the candy-wrapper case, and quaternions that cross hemispheres);
- `chain_rig`: a three-joint tube in two primitives with LINEAR rotations, a STEP translation, a
  non-uniform scale along the bone, weights stored unnormalised, and a second CUBICSPLINE clip;
- `unit_rig`: the low-poly animated unit (9 joints, clips "walk" 1 s and "idle" 2 s, about 1.8 tall,
  facing +Z) the arena uses when CesiumMan is not there.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pygltflib

from renderer.skinning import gltf
from renderer.skinning.reference import trs_matrices

FLOAT, USHORT, UINT = 5126, 5123, 5125
_TYPES = {1: "SCALAR", 2: "VEC2", 3: "VEC3", 4: "VEC4", 16: "MAT4"}


@dataclass
class RigNode:
    name: str
    parent: int = -1
    translation: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rotation: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)
    scale: tuple[float, float, float] = (1.0, 1.0, 1.0)


@dataclass
class RigChannel:
    node: int
    path: str
    times: np.ndarray
    values: np.ndarray  # (k, c); CUBICSPLINE (k, 3, c): in-tangent, value, out-tangent
    interpolation: str = "LINEAR"


@dataclass
class RigPrimitive:
    positions: np.ndarray
    normals: np.ndarray
    uvs: np.ndarray
    joints: np.ndarray  # (n, 4) indices into Rig.joints
    weights: np.ndarray  # (n, 4), written as given (normalising is the loader's job)
    indices: np.ndarray


@dataclass
class Rig:
    name: str
    nodes: list[RigNode]
    joints: list[int]
    primitives: list[RigPrimitive]
    clips: dict[str, list[RigChannel]] = field(default_factory=dict)
    skinned: bool = True

    def bind_globals(self) -> np.ndarray:
        """(nodes, 4, 4) rest transforms in scene space (the bind pose the inverse bind matrices undo)."""
        local = trs_matrices(np.array([n.translation for n in self.nodes], float),
                             np.array([n.rotation for n in self.nodes], float),
                             np.array([n.scale for n in self.nodes], float))
        out = np.empty_like(local)
        for i, n in enumerate(self.nodes):  # parents precede children in every rig here
            out[i] = local[i] if n.parent < 0 else out[n.parent] @ local[i]
        return out


def quat_axis(axis: tuple[float, float, float], degrees: np.ndarray | float) -> np.ndarray:
    """Rotations about `axis` (x, y, z, w), one per angle."""
    a = np.radians(np.atleast_1d(np.asarray(degrees, float)))[:, None] / 2.0
    ax = np.asarray(axis, float) / np.linalg.norm(axis)
    return np.concatenate([np.sin(a) * ax, np.cos(a)], axis=1)


# -- export -----------------------------------------------------------------------------------
class _Blob:
    def __init__(self) -> None:
        self.data = bytearray()
        self.views: list[pygltflib.BufferView] = []
        self.accessors: list[pygltflib.Accessor] = []

    def add(self, array: np.ndarray, component: int, target: int | None = None, minmax: bool = False) -> int:
        dtype = {FLOAT: np.float32, USHORT: np.uint16, UINT: np.uint32}[component]
        arr = np.ascontiguousarray(array, dtype=dtype)
        arr2 = arr.reshape(arr.shape[0], -1)
        while len(self.data) % 4:
            self.data.append(0)
        self.views.append(pygltflib.BufferView(buffer=0, byteOffset=len(self.data), byteLength=arr.nbytes,
                                               target=target))
        self.data += arr.tobytes()
        acc = pygltflib.Accessor(bufferView=len(self.views) - 1, componentType=component, count=arr2.shape[0],
                                 type=_TYPES[arr2.shape[1]])
        if minmax:
            acc.min, acc.max = arr2.min(0).tolist(), arr2.max(0).tolist()
        self.accessors.append(acc)
        return len(self.accessors) - 1


def export_glb(rig: Rig) -> bytes:
    """The rig as a .glb image: its nodes, one mesh node bound to one skin, and one animation per clip."""
    blob = _Blob()
    prims = []
    for p in rig.primitives:
        attrs = pygltflib.Attributes(
            POSITION=blob.add(p.positions, FLOAT, pygltflib.ARRAY_BUFFER, minmax=True),
            NORMAL=blob.add(p.normals, FLOAT, pygltflib.ARRAY_BUFFER),
            TEXCOORD_0=blob.add(p.uvs, FLOAT, pygltflib.ARRAY_BUFFER))
        if rig.skinned:
            attrs.JOINTS_0 = blob.add(p.joints, USHORT, pygltflib.ARRAY_BUFFER)
            attrs.WEIGHTS_0 = blob.add(p.weights, FLOAT, pygltflib.ARRAY_BUFFER)
        prims.append(pygltflib.Primitive(attributes=attrs, indices=blob.add(
            p.indices, UINT, pygltflib.ELEMENT_ARRAY_BUFFER), material=len(prims)))
    nodes = [pygltflib.Node(name=n.name, translation=list(n.translation), rotation=list(n.rotation),
                            scale=list(n.scale), children=[c for c, m in enumerate(rig.nodes) if m.parent == i])
             for i, n in enumerate(rig.nodes)]
    mesh_node = pygltflib.Node(name=f"{rig.name}_mesh", mesh=0, skin=0 if rig.skinned else None)
    nodes.append(mesh_node)
    skins = []
    if rig.skinned:
        ibm = np.linalg.inv(rig.bind_globals()[rig.joints])
        skins.append(pygltflib.Skin(joints=list(rig.joints), inverseBindMatrices=blob.add(
            ibm.transpose(0, 2, 1).reshape(-1, 16), FLOAT)))  # column-major
    animations = []
    for name, channels in rig.clips.items():
        samplers, chans = [], []
        for ch in channels:
            values = np.asarray(ch.values, float).reshape(-1, gltf.PATHS[ch.path])
            samplers.append(pygltflib.AnimationSampler(
                input=blob.add(np.asarray(ch.times, float)[:, None], FLOAT, minmax=True),
                output=blob.add(values, FLOAT), interpolation=ch.interpolation))
            target = pygltflib.AnimationChannelTarget(node=ch.node, path=ch.path)
            chans.append(pygltflib.AnimationChannel(sampler=len(samplers) - 1, target=target))
        animations.append(pygltflib.Animation(name=name, samplers=samplers, channels=chans))
    roots = [i for i, n in enumerate(rig.nodes) if n.parent < 0] + [len(nodes) - 1]
    doc = pygltflib.GLTF2(
        asset=pygltflib.Asset(generator="fidelity renderer.skinning.rigs", version="2.0"),
        scene=0, scenes=[pygltflib.Scene(nodes=roots)], nodes=nodes,
        meshes=[pygltflib.Mesh(name=rig.name, primitives=prims)], skins=skins, animations=animations,
        materials=[pygltflib.Material(name=f"m{i}") for i in range(len(prims))],
        accessors=blob.accessors, bufferViews=blob.views, buffers=[pygltflib.Buffer(byteLength=len(blob.data))])
    doc.set_binary_blob(bytes(blob.data))
    return b"".join(doc.save_to_bytes())


def load(rig: Rig) -> gltf.SkinnedModel:
    """Through the loader, exactly like a file."""
    return gltf.load_bytes(export_glb(rig), rig.name)


# -- geometry ---------------------------------------------------------------------------------
def tube(p0: tuple[float, ...], p1: tuple[float, ...], radius: float, rings: int = 8, sides: int = 12,
         caps: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A capped cylinder p0 -> p1: positions, normals, uvs, fraction along the axis, triangle indices."""
    a, b = np.asarray(p0, float), np.asarray(p1, float)
    d = (b - a) / np.linalg.norm(b - a)
    ref = np.array([0.0, 0.0, 1.0]) if abs(d[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    e1 = np.cross(d, ref)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(d, e1)
    ang = np.linspace(0.0, 2.0 * math.pi, sides, endpoint=False)
    radial = np.cos(ang)[:, None] * e1 + np.sin(ang)[:, None] * e2  # (sides, 3)
    f = np.linspace(0.0, 1.0, rings + 1)
    pos = (a + f[:, None, None] * (b - a) + radius * radial[None]).reshape(-1, 3)
    nrm = np.broadcast_to(radial, (rings + 1, sides, 3)).reshape(-1, 3)
    uv = np.stack(np.meshgrid(ang / (2 * math.pi), f), -1).reshape(-1, 2)
    frac = np.repeat(f, sides)
    idx = []
    for r in range(rings):
        for s in range(sides):
            i0, i1 = r * sides + s, r * sides + (s + 1) % sides
            idx += [i0, i1, i0 + sides, i1, i1 + sides, i0 + sides]
    parts = [(pos, nrm, uv, frac, np.asarray(idx))]
    if caps:
        for end, sign, fr in ((a, -1.0, 0.0), (b, 1.0, 1.0)):
            base = sum(p[0].shape[0] for p in parts)
            cp = np.vstack([end, end + radius * radial])
            cn = np.tile(sign * d, (sides + 1, 1))
            cuv = np.vstack([[0.5, 0.5], 0.5 + 0.5 * np.stack([np.cos(ang), np.sin(ang)], -1)])
            ci = []
            for s in range(sides):
                j0, j1 = 1 + s, 1 + (s + 1) % sides
                ci += [0, j1, j0] if sign < 0 else [0, j0, j1]
            parts.append((cp, cn, cuv, np.full(sides + 1, fr), base + np.asarray(ci)))
    return (np.vstack([p[0] for p in parts]), np.vstack([p[1] for p in parts]),
            np.vstack([p[2] for p in parts]), np.concatenate([p[3] for p in parts]),
            np.concatenate([p[4] for p in parts]))


def _primitive(parts: list[tuple[tuple, np.ndarray, np.ndarray]], weight_scale: float = 1.0) -> RigPrimitive:
    """Merge (tube, joints (n, 4), weights (n, 4)) parts into one primitive."""
    pos, nrm, uv, jnt, wgt, idx = [], [], [], [], [], []
    base = 0
    for (p, n, u, _, i), j, w in parts:
        pos.append(p)
        nrm.append(n)
        uv.append(u)
        jnt.append(j)
        wgt.append(w * weight_scale)
        idx.append(i + base)
        base += p.shape[0]
    return RigPrimitive(np.vstack(pos), np.vstack(nrm), np.vstack(uv), np.vstack(jnt), np.vstack(wgt),
                        np.concatenate(idx))


def _two(frac_weight: np.ndarray, a: int, b: int) -> tuple[np.ndarray, np.ndarray]:
    """Influences (a with 1 - w, b with w) as (n, 4) joints and weights."""
    n = frac_weight.size
    j = np.zeros((n, 4), int)
    j[:, 0], j[:, 1] = a, b
    w = np.zeros((n, 4))
    w[:, 0], w[:, 1] = 1.0 - frac_weight, frac_weight
    return j, w


def _smoothstep(e0: float, e1: float, x: np.ndarray) -> np.ndarray:
    t = np.clip((x - e0) / (e1 - e0), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


# -- the rigs ---------------------------------------------------------------------------------
TWIST_RADIUS = 0.25


def twist_rig() -> Rig:
    """Cylinder y = 0..2 on joints base (y = 0) and tip (y = 1); the ring at y = 1 is weighted 0.5/0.5.

    Clip "twist": the tip turns about +Y by 0, 90, 180 degrees at t = 0, 1, 2 s and on to 270, 360 at
    t = 3, 4 s (LINEAR, so tau = 1 and tau = 2 are exactly 90 and 180 degrees).
    """
    t = tube((0, 0, 0), (0, 2, 0), TWIST_RADIUS, rings=20, sides=24, caps=False)
    j, w = _two(_smoothstep(0.5, 1.5, t[0][:, 1]), 0, 1)
    nodes = [RigNode("base"), RigNode("tip", parent=0, translation=(0.0, 1.0, 0.0))]
    angles = np.array([0.0, 90.0, 180.0, 270.0, 360.0])
    clip = [RigChannel(1, "rotation", np.arange(5.0), quat_axis((0, 1, 0), angles))]
    return Rig("twist", nodes, [0, 1], [_primitive([(t, j, w)])], {"twist": clip})


def chain_rig(skinned: bool = True, animated: bool = True) -> Rig:
    """Tube x = 0..3 on joints j0 (x = 0), j1 (x = 1), j2 (x = 2), split into two primitives at x = 1.5.

    Clip "bend" (2 s): j1 about Z to 60 degrees and j2 about Y to -45 (LINEAR), j0 lifted by 0.2 at
    t = 1 (STEP), j2 scaled (1.5, 0.8, 0.8) along its bone (LINEAR). Clip "wave" (1 s): CUBICSPLINE
    rotation of j1 about Y and translation of j0. The second primitive's weights are stored x 1.7.
    """
    nodes = [RigNode("j0"), RigNode("j1", 0, (1.0, 0.0, 0.0)), RigNode("j2", 1, (1.0, 0.0, 0.0))]
    halves = []
    for x0, x1, k in ((0.0, 1.5, 1.0), (1.5, 3.0, 1.7)):
        t = tube((x0, 0, 0), (x1, 0, 0), 0.2, rings=12, sides=12, caps=False)
        x = t[0][:, 0]
        w1 = _smoothstep(0.7, 1.3, x)
        w2 = _smoothstep(1.7, 2.3, x)
        jnt = np.zeros((x.size, 4), int)
        wgt = np.zeros((x.size, 4))
        jnt[:, :3] = [0, 1, 2]
        wgt[:, 0], wgt[:, 1], wgt[:, 2] = 1.0 - w1, w1 - w2, w2
        halves.append(_primitive([(t, jnt, wgt)], weight_scale=k))
    clips: dict[str, list[RigChannel]] = {}
    if animated:
        t3 = np.array([0.0, 1.0, 2.0])
        clips["bend"] = [
            RigChannel(1, "rotation", t3, quat_axis((0, 0, 1), [0.0, 60.0, 0.0])),
            RigChannel(2, "rotation", t3, quat_axis((0, 1, 0), [0.0, -45.0, 0.0])),
            RigChannel(0, "translation", t3, np.array([[0, 0, 0], [0, 0.2, 0], [0, 0, 0]], float), "STEP"),
            RigChannel(2, "scale", t3, np.array([[1, 1, 1], [1.5, 0.8, 0.8], [1, 1, 1]], float)),
        ]
        tw = np.array([0.0, 0.5, 1.0])
        rot = quat_axis((0, 1, 0), [0.0, 40.0, 0.0])
        rot_tan = np.zeros_like(rot)  # flat ends and a flat top: an ease in and out
        trans = np.array([[0, 0, 0], [0, 0.3, 0], [0, 0, 0]], float)
        trans_tan = np.array([[0, 0.5, 0], [0, 0, 0], [0, -0.5, 0]], float)
        clips["wave"] = [
            RigChannel(1, "rotation", tw, np.stack([rot_tan, rot, rot_tan], axis=1), "CUBICSPLINE"),
            RigChannel(0, "translation", tw, np.stack([trans_tan, trans, trans_tan], axis=1), "CUBICSPLINE"),
        ]
    return Rig("chain", nodes, [0, 1, 2], halves, clips, skinned=skinned)


# (name, parent, bind position in scene space)
UNIT_JOINTS = (
    ("hips", -1, (0.0, 0.95, 0.0)), ("spine", 0, (0.0, 1.1, 0.0)), ("head", 1, (0.0, 1.5, 0.0)),
    ("arm.L", 1, (0.24, 1.42, 0.0)), ("arm.R", 1, (-0.24, 1.42, 0.0)),
    ("leg.L", 0, (0.1, 0.92, 0.0)), ("shin.L", 5, (0.1, 0.5, 0.0)),
    ("leg.R", 0, (-0.1, 0.92, 0.0)), ("shin.R", 7, (-0.1, 0.5, 0.0)),
)
# (from, to, radius, joint, joint its root end blends with)
UNIT_PARTS = (
    ((0, 0.82, 0), (0, 1.1, 0), 0.17, 0, 0), ((0, 1.1, 0), (0, 1.46, 0), 0.2, 1, 0),
    ((0, 1.48, 0), (0, 1.8, 0), 0.12, 2, 1),
    ((0.26, 1.42, 0), (0.3, 0.9, 0), 0.06, 3, 1), ((-0.26, 1.42, 0), (-0.3, 0.9, 0), 0.06, 4, 1),
    ((0.1, 0.9, 0), (0.1, 0.5, 0), 0.08, 5, 0), ((0.1, 0.5, 0), (0.1, 0.04, 0), 0.065, 6, 5),
    ((-0.1, 0.9, 0), (-0.1, 0.5, 0), 0.08, 7, 0), ((-0.1, 0.5, 0), (-0.1, 0.04, 0), 0.065, 8, 7),
)


def unit_rig() -> Rig:
    """The low-poly unit: tubes for pelvis, torso, head, arms, thighs and shins on 9 joints."""
    nodes = []
    for name, parent, pos in UNIT_JOINTS:
        rel = np.subtract(pos, UNIT_JOINTS[parent][2]) if parent >= 0 else np.asarray(pos)
        nodes.append(RigNode(name, parent, tuple(float(v) for v in rel)))
    parts = []
    for p0, p1, r, joint, parent in UNIT_PARTS:
        t = tube(p0, p1, r, rings=4, sides=10)
        # the root quarter of a limb bends with its parent: 0.5/0.5 at the joint, own joint by f = 0.3
        own = np.clip(0.5 + t[3] / 0.6, 0.5, 1.0) if parent != joint else np.ones_like(t[3])
        parts.append((t, *_two(1.0 - own, joint, parent)))
    # a 1 s walk cycle keyed every 1/12 s from sines, so it loops seamlessly
    walk_t = np.linspace(0.0, 1.0, 13)
    phase = 2.0 * math.pi * walk_t
    swing = 25.0 * np.sin(phase)
    knee = 20.0 + 15.0 * np.sin(phase + math.pi / 2)
    hips = np.array(UNIT_JOINTS[0][2]) + np.outer(0.015 * (1.0 - np.cos(2.0 * phase)), [0, 1, 0])
    walk = [
        RigChannel(5, "rotation", walk_t, quat_axis((1, 0, 0), swing)),
        RigChannel(7, "rotation", walk_t, quat_axis((1, 0, 0), -swing)),
        RigChannel(6, "rotation", walk_t, quat_axis((1, 0, 0), knee)),
        RigChannel(8, "rotation", walk_t, quat_axis((1, 0, 0), 40.0 - knee)),
        RigChannel(3, "rotation", walk_t, quat_axis((1, 0, 0), -0.8 * swing)),
        RigChannel(4, "rotation", walk_t, quat_axis((1, 0, 0), 0.8 * swing)),
        RigChannel(1, "rotation", walk_t, quat_axis((0, 1, 0), swing / 5.0)),
        RigChannel(0, "translation", walk_t, hips),
    ]
    idle_t = np.array([0.0, 1.0, 2.0])
    idle = [
        RigChannel(1, "rotation", idle_t, quat_axis((1, 0, 0), [0.0, 4.0, 0.0])),
        RigChannel(2, "rotation", idle_t, quat_axis((0, 1, 0), [-10.0, 10.0, -10.0])),
        RigChannel(3, "rotation", idle_t, quat_axis((0, 0, 1), [2.0, 6.0, 2.0])),
        RigChannel(4, "rotation", idle_t, quat_axis((0, 0, 1), [-2.0, -6.0, -2.0])),
    ]
    return Rig("unit", nodes, list(range(len(nodes))), [_primitive(parts)], {"walk": walk, "idle": idle})
