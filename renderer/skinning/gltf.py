"""Skinned glTF 2.0 loading (.glb/.gltf through pygltflib) into plain numpy data.

What is read: every primitive of every mesh node bound to the (one) skin, with JOINTS_0/WEIGHTS_0
(JOINTS_1/WEIGHTS_1 folded into the 4 strongest influences), the skin's joints and inverse bind
matrices, the node hierarchy and rest transforms, and every animation's translation/rotation/scale
channels with LINEAR, STEP or CUBICSPLINE interpolation. Influences are sorted strongest first (the DQ
sign fix pivots on the first one) and normalised to sum 1. Anything the pipeline cannot honour
raises GltfError with a message naming the file and the part.
"""

from __future__ import annotations

import base64
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np
import pygltflib

INTERPOLATIONS = ("LINEAR", "STEP", "CUBICSPLINE")
PATHS = {"translation": 3, "rotation": 4, "scale": 3}
_COMPONENTS = {5120: np.int8, 5121: np.uint8, 5122: np.int16, 5123: np.uint16, 5125: np.uint32,
               5126: np.float32}
_WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
TRIANGLES = 4


class GltfError(ValueError):
    """The file is not a skinned, animated glTF this pipeline can bake; the message says why."""


@dataclass(frozen=True)
class Node:
    name: str
    parent: int  # -1 for a scene root
    translation: np.ndarray  # (3,)
    rotation: np.ndarray  # (4,) x, y, z, w
    scale: np.ndarray  # (3,)
    matrix: np.ndarray | None  # (4, 4) when the node is given as a matrix (then it may not be animated)


@dataclass(frozen=True)
class Channel:
    node: int
    path: str  # translation | rotation | scale
    interpolation: str  # LINEAR | STEP | CUBICSPLINE
    times: np.ndarray  # (k,) seconds, increasing
    values: np.ndarray  # (k, c); CUBICSPLINE: (k, 3, c) as in-tangent, value, out-tangent


@dataclass(frozen=True)
class Clip:
    name: str
    channels: tuple[Channel, ...]
    start: float  # first key time: clip time tau = 0 is glTF time `start`
    end: float

    @property
    def duration(self) -> float:
        return self.end - self.start


@dataclass(frozen=True)
class Primitive:
    positions: np.ndarray  # (n, 3) float32, the bind pose
    normals: np.ndarray  # (n, 3) float32
    uvs: np.ndarray  # (n, 2) float32
    joints: np.ndarray  # (n, 4) int32: indices into Skin.joints
    weights: np.ndarray  # (n, 4) float32, strongest first, sum 1
    indices: np.ndarray  # (m,) uint32 triangles
    material: int | None


@dataclass(frozen=True)
class SkinnedMesh:
    """All primitives merged into one vertex/index buffer; `ranges` are (first index, count) per primitive."""

    positions: np.ndarray
    normals: np.ndarray
    uvs: np.ndarray
    joints: np.ndarray
    weights: np.ndarray
    indices: np.ndarray
    ranges: tuple[tuple[int, int], ...]

    @property
    def vertex_count(self) -> int:
        return int(self.positions.shape[0])

    @property
    def bbox_diagonal(self) -> float:
        """Of the bind pose: the yardstick of every vertex error in this package."""
        return float(np.linalg.norm(self.positions.max(0) - self.positions.min(0)))


@dataclass(frozen=True)
class SkinnedModel:
    name: str
    nodes: tuple[Node, ...]
    joints: tuple[int, ...]  # node index of each skin joint
    inverse_bind: np.ndarray  # (J, 4, 4) float64
    primitives: tuple[Primitive, ...]
    clips: tuple[Clip, ...]
    renormalised: int = 0  # vertices whose weights did not sum to 1 in the file
    order: tuple[int, ...] = field(default=())  # nodes parent before child

    @property
    def joint_count(self) -> int:
        return len(self.joints)

    def clip(self, name: str | None = None) -> Clip:
        if name is None:
            return self.clips[0]
        for c in self.clips:
            if c.name == name:
                return c
        raise GltfError(f"{self.name}: no clip {name!r} (clips: {', '.join(c.name for c in self.clips)})")

    @cached_property
    def mesh(self) -> SkinnedMesh:
        offsets = np.cumsum([0] + [p.positions.shape[0] for p in self.primitives])
        ranges, first = [], 0
        for p in self.primitives:
            ranges.append((first, int(p.indices.size)))
            first += int(p.indices.size)
        cat = np.concatenate
        return SkinnedMesh(
            positions=cat([p.positions for p in self.primitives]),
            normals=cat([p.normals for p in self.primitives]),
            uvs=cat([p.uvs for p in self.primitives]),
            joints=cat([p.joints for p in self.primitives]),
            weights=cat([p.weights for p in self.primitives]),
            indices=cat([p.indices + np.uint32(o) for p, o in zip(self.primitives, offsets, strict=False)]),
            ranges=tuple(ranges),
        )


# -- reading ----------------------------------------------------------------------------------
class _Reader:
    def __init__(self, doc: pygltflib.GLTF2, name: str, base: Path | None) -> None:
        self.doc, self.name, self.base = doc, name, base
        self._buffers: dict[int, bytes] = {}

    def fail(self, what: str) -> GltfError:
        return GltfError(f"{self.name}: {what}")

    def buffer(self, index: int) -> bytes:
        if index not in self._buffers:
            buf = self.doc.buffers[index]
            if buf.uri is None:
                data = self.doc.binary_blob()
                if data is None:
                    raise self.fail(f"buffer {index} has no uri and the file has no binary chunk")
            elif buf.uri.startswith("data:"):
                data = base64.b64decode(buf.uri.split(",", 1)[1])
            else:
                if self.base is None:
                    raise self.fail(f"buffer {index} refers to an external file {buf.uri!r}")
                path = self.base / buf.uri
                if not path.is_file():
                    raise self.fail(f"buffer {index}: external file {path} not found")
                data = path.read_bytes()
            self._buffers[index] = data
        return self._buffers[index]

    def _view(self, view_index: int, dtype: np.dtype, count: int, width: int, offset: int) -> np.ndarray:
        view = self.doc.bufferViews[view_index]
        data = self.buffer(view.buffer)
        start = (view.byteOffset or 0) + offset
        item = dtype.itemsize * width
        stride = view.byteStride or item
        if count and start + stride * (count - 1) + item > len(data):
            raise self.fail(f"bufferView {view_index} runs past the end of its buffer")
        raw = np.lib.stride_tricks.as_strided(
            np.frombuffer(data, np.uint8, len(data) - start, start), (count, item), (stride, 1))
        return raw.copy().view(dtype).reshape(count, width)

    def accessor(self, index: int) -> np.ndarray:
        """(count, width) float64 (normalised integers mapped to [0, 1] / [-1, 1]) or int64 for indices."""
        acc = self.doc.accessors[index]
        dtype = np.dtype(_COMPONENTS.get(acc.componentType, np.float32))
        if acc.componentType not in _COMPONENTS:
            raise self.fail(f"accessor {index}: unknown componentType {acc.componentType}")
        width = _WIDTH[acc.type]
        if acc.bufferView is None:
            out = np.zeros((acc.count, width), dtype)
        else:
            out = self._view(acc.bufferView, dtype, acc.count, width, acc.byteOffset or 0)
        if acc.sparse is not None and acc.sparse.count:
            sp = acc.sparse
            idx_dtype = np.dtype(_COMPONENTS[sp.indices.componentType])
            rows = self._view(sp.indices.bufferView, idx_dtype, sp.count, 1, sp.indices.byteOffset or 0)[:, 0]
            out[rows] = self._view(sp.values.bufferView, dtype, sp.count, width, sp.values.byteOffset or 0)
        if dtype.kind == "f":
            return out.astype(np.float64)
        if acc.normalized:
            info = np.iinfo(dtype)
            return np.maximum(out.astype(np.float64) / info.max, -1.0)
        return out.astype(np.int64)


def _node(n: pygltflib.Node, parent: int, index: int, r: _Reader) -> Node:
    matrix = None
    if n.matrix is not None and not np.allclose(n.matrix, np.eye(4).ravel()):
        matrix = np.asarray(n.matrix, float).reshape(4, 4).T  # glTF stores column-major
    rot = np.asarray(n.rotation if n.rotation is not None else (0, 0, 0, 1), float)
    if abs(np.linalg.norm(rot) - 1.0) > 1e-3:
        raise r.fail(f"node {index} ({n.name}): rotation {rot.tolist()} is not a unit quaternion")
    return Node(name=n.name or f"node{index}", parent=parent,
                translation=np.asarray(n.translation if n.translation is not None else (0, 0, 0), float),
                rotation=rot / np.linalg.norm(rot),
                scale=np.asarray(n.scale if n.scale is not None else (1, 1, 1), float), matrix=matrix)


def _hierarchy(r: _Reader) -> tuple[tuple[Node, ...], tuple[int, ...]]:
    nodes = r.doc.nodes or []
    parent = [-1] * len(nodes)
    for i, n in enumerate(nodes):
        for c in n.children or []:
            if not 0 <= c < len(nodes) or parent[c] != -1 or c == i:
                raise r.fail(f"node {i} ({n.name}): child {c} is invalid or has two parents")
            parent[c] = i
    order: list[int] = [i for i in range(len(nodes)) if parent[i] == -1]
    for i in order:  # grows while iterating: breadth first, parents before children
        order.extend(nodes[i].children or [])
    if len(order) != len(nodes):
        raise r.fail("the node hierarchy has a cycle")
    return tuple(_node(n, parent[i], i, r) for i, n in enumerate(nodes)), tuple(order)


def _skinned_nodes(r: _Reader) -> tuple[int, list[int]]:
    pairs = [(i, n.skin) for i, n in enumerate(r.doc.nodes or []) if n.mesh is not None and n.skin is not None]
    if not pairs or not r.doc.skins:
        raise r.fail("no skin: the file has no mesh node bound to a skin (JOINTS_0/WEIGHTS_0 + skin)")
    skins = sorted({s for _, s in pairs})
    if len(skins) > 1:
        raise r.fail(f"mesh nodes use {len(skins)} different skins; one skin per model is supported")
    return skins[0], [i for i, _ in pairs]


def _influences(r: _Reader, attrs: pygltflib.Attributes, n: int, joints: int,
                where: str) -> tuple[np.ndarray, np.ndarray, int]:
    sets = []
    for k in (0, 1):
        j, w = getattr(attrs, f"JOINTS_{k}", None), getattr(attrs, f"WEIGHTS_{k}", None)
        if j is None and w is None:
            continue
        if j is None or w is None:
            raise r.fail(f"{where}: JOINTS_{k} and WEIGHTS_{k} must come together")
        sets.append((r.accessor(j), r.accessor(w)))
    if not sets:
        raise r.fail(f"{where}: no JOINTS_0/WEIGHTS_0: the primitive is not skinned")
    jnt = np.concatenate([s[0] for s in sets], axis=1).astype(np.int64)
    wgt = np.concatenate([s[1] for s in sets], axis=1)
    if jnt.shape[0] != n or wgt.shape[0] != n:
        raise r.fail(f"{where}: JOINTS/WEIGHTS count differs from POSITION ({n})")
    if (wgt < 0).any():
        raise r.fail(f"{where}: negative skin weights")
    wgt = np.where(wgt > 0, wgt, 0.0)
    used = wgt > 0
    if (jnt[used] >= joints).any() or (jnt < 0).any():
        raise r.fail(f"{where}: a joint index is outside the skin's {joints} joints")
    jnt = np.where(used, jnt, 0)
    # strongest first: the GPU DQ blend pivots its sign fix on the first influence, and folding
    # JOINTS_1 keeps the 4 that matter most
    order = np.argsort(-wgt, axis=1, kind="stable")[:, :4]
    jnt, wgt = np.take_along_axis(jnt, order, 1), np.take_along_axis(wgt, order, 1)
    total = wgt.sum(1)
    if (total <= 0).any():
        raise r.fail(f"{where}: {int((total <= 0).sum())} vertices have no skin weight at all")
    off = int((np.abs(total - 1.0) > 1e-3).sum())
    return jnt.astype(np.int32), (wgt / total[:, None]).astype(np.float32), off


def _vertex_normals(pos: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """Area-weighted vertex normals, for primitives that come without NORMAL."""
    tri = idx.reshape(-1, 3)
    face = np.cross(pos[tri[:, 1]] - pos[tri[:, 0]], pos[tri[:, 2]] - pos[tri[:, 0]])
    out = np.zeros_like(pos)
    for k in range(3):
        np.add.at(out, tri[:, k], face)
    n = np.linalg.norm(out, axis=1, keepdims=True)
    return np.where(n > 0, out / np.where(n > 0, n, 1.0), np.array([0.0, 1.0, 0.0]))


def _primitives(r: _Reader, mesh_nodes: list[int], joints: int) -> tuple[list[Primitive], int]:
    prims: list[Primitive] = []
    renormalised = 0
    for ni in mesh_nodes:
        mesh_index = r.doc.nodes[ni].mesh
        mesh = r.doc.meshes[mesh_index]
        for pi, p in enumerate(mesh.primitives):
            where = f"mesh {mesh_index} ({mesh.name}) primitive {pi}"
            if (p.mode if p.mode is not None else TRIANGLES) != TRIANGLES:
                raise r.fail(f"{where}: mode {p.mode} is not TRIANGLES (4)")
            if p.attributes.POSITION is None:
                raise r.fail(f"{where}: no POSITION")
            pos = r.accessor(p.attributes.POSITION)
            n = pos.shape[0]
            idx = (r.accessor(p.indices)[:, 0] if p.indices is not None else np.arange(n)).astype(np.int64)
            if idx.size % 3 or (idx.size and (idx.min() < 0 or idx.max() >= n)):
                raise r.fail(f"{where}: indices are not whole triangles within the {n} vertices")
            nrm = (r.accessor(p.attributes.NORMAL) if p.attributes.NORMAL is not None
                   else _vertex_normals(pos, idx))
            lengths = np.linalg.norm(nrm, axis=1, keepdims=True)
            nrm = np.where(lengths > 0, nrm / np.where(lengths > 0, lengths, 1.0), 0.0)
            uv = (r.accessor(p.attributes.TEXCOORD_0) if p.attributes.TEXCOORD_0 is not None
                  else np.zeros((n, 2)))
            jnt, wgt, off = _influences(r, p.attributes, n, joints, where)
            renormalised += off
            prims.append(Primitive(positions=pos.astype(np.float32), normals=nrm.astype(np.float32),
                                   uvs=uv.astype(np.float32), joints=jnt, weights=wgt,
                                   indices=idx.astype(np.uint32), material=p.material))
    return prims, renormalised


def _channel(r: _Reader, anim: pygltflib.Animation, ai: int, ch: pygltflib.AnimationChannel,
             nodes: tuple[Node, ...]) -> Channel | None:
    path = ch.target.path
    if path not in PATHS:
        return None  # morph-target weights do not move joints
    if ch.target.node is None or not 0 <= ch.target.node < len(nodes):
        raise r.fail(f"animation {ai} ({anim.name}): a channel targets no valid node")
    node = ch.target.node
    if nodes[node].matrix is not None:
        raise r.fail(f"animation {ai}: node {node} ({nodes[node].name}) is given as a matrix but animated")
    s = anim.samplers[ch.sampler]
    interp = s.interpolation or "LINEAR"
    if interp not in INTERPOLATIONS:
        raise r.fail(f"animation {ai} ({anim.name}): interpolation {interp!r} is not one of "
                     f"{', '.join(INTERPOLATIONS)}")
    times = r.accessor(s.input)[:, 0]
    values = r.accessor(s.output).astype(np.float64)
    k, c = times.size, PATHS[path]
    if k == 0 or (np.diff(times) <= 0).any():
        raise r.fail(f"animation {ai} ({anim.name}): key times of node {node} {path} are not increasing")
    per_key = 3 if interp == "CUBICSPLINE" else 1
    if values.shape != (k * per_key, c):
        raise r.fail(f"animation {ai} ({anim.name}): node {node} {path} has {values.shape[0]} values of "
                     f"width {values.shape[1]} for {k} {interp} keys")
    if interp == "CUBICSPLINE":
        values = values.reshape(k, 3, c)
    elif path == "rotation":
        values = values / np.linalg.norm(values, axis=1, keepdims=True)
    return Channel(node=node, path=path, interpolation=interp, times=times, values=values)


def _clips(r: _Reader, nodes: tuple[Node, ...]) -> list[Clip]:
    clips = []
    for ai, anim in enumerate(r.doc.animations or []):
        chans = [c for c in (_channel(r, anim, ai, ch, nodes) for ch in anim.channels) if c is not None]
        if not chans:
            continue
        start = min(float(c.times[0]) for c in chans)
        end = max(float(c.times[-1]) for c in chans)
        clips.append(Clip(name=anim.name or f"clip{ai}", channels=tuple(chans), start=start,
                          end=end if end > start else start))
    if not clips:
        raise r.fail("no animation: the file has no translation/rotation/scale animation channel")
    return clips


def _model(doc: pygltflib.GLTF2, name: str, base: Path | None) -> SkinnedModel:
    r = _Reader(doc, name, base)
    nodes, order = _hierarchy(r)
    skin_index, mesh_nodes = _skinned_nodes(r)
    skin = doc.skins[skin_index]
    joints = tuple(skin.joints or ())
    if not joints or any(not 0 <= j < len(nodes) for j in joints):
        raise r.fail(f"skin {skin_index} has no joints or a joint outside the {len(nodes)} nodes")
    if skin.inverseBindMatrices is None:
        ibm = np.tile(np.eye(4), (len(joints), 1, 1))
    else:
        flat = r.accessor(skin.inverseBindMatrices)
        if flat.shape != (len(joints), 16):
            raise r.fail(f"skin {skin_index}: {flat.shape[0]} inverse bind matrices for {len(joints)} joints")
        ibm = flat.reshape(-1, 4, 4).transpose(0, 2, 1)  # column-major
    prims, renormalised = _primitives(r, mesh_nodes, len(joints))
    clips = _clips(r, nodes)
    return SkinnedModel(name=name, nodes=nodes, joints=joints, inverse_bind=ibm, primitives=tuple(prims),
                        clips=tuple(clips), renormalised=renormalised, order=order)


def load(path: str | Path) -> SkinnedModel:
    """A .glb or .gltf file -> SkinnedModel, or GltfError."""
    p = Path(path)
    if not p.is_file():
        raise GltfError(f"{p}: no such file")
    try:
        doc = pygltflib.GLTF2().load(str(p))
    except Exception as exc:  # pygltflib raises whatever its JSON/struct parsing hits
        raise GltfError(f"{p.name}: not a readable glTF file ({exc})") from exc
    if doc is None:
        raise GltfError(f"{p.name}: not a readable glTF file")
    return _model(doc, p.stem, p.parent)


def load_bytes(data: bytes, name: str) -> SkinnedModel:
    """A .glb image in memory (the generated rigs take this path) -> SkinnedModel, or GltfError."""
    try:
        doc = pygltflib.GLTF2.load_from_bytes(data)
    except Exception as exc:
        raise GltfError(f"{name}: not a readable .glb ({exc})") from exc
    return _model(doc, name, None)

