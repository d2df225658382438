"""Export to glTF 2.0 binary (``diffhair export``): hair ribbons and the head, for engines.

Each strand becomes a ribbon through its particles lying in the strand's T-R plane (two
vertices per particle, half its billboard width either side along R = T x H), so its face
normal is the particle's N; attributes POSITION, NORMAL, TANGENT (along the strand towards the
tip, w the handedness of the (t, u) texture frame), TEXCOORD_0 = (t along, u across) and COLOR_0
(the hair tone under the style's light). The head is a UV sphere in the first skin tone, and
the body under it (the neck and shoulders, where the style has them) capsules in the same. The
shading parameters travel in the scene's ``extras`` (the style file's ``shading`` object), and
the whole style file under ``extras.diffhair_style``.

Written by hand with numpy and struct: the format is small, and no dependency is needed.
"""

from __future__ import annotations

import io
import json
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image

from ..io import atomic_write_bytes
from ..model import build, particles
from ..style import Style, style_to_dict
from .common import HEAD_RADIUS_M, checked_out, lit_and_shade, lit_tones, srgb_to_linear
from .highlight import atlas_texcoords, highlight_atlas
from .rig import Rig, hair_rig

_FLOAT, _UINT16, _UINT32 = 5126, 5123, 5125
_ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER = 34962, 34963


def hair_ribbons(style: Style, crossed: bool = False) -> dict[str, np.ndarray]:
    """Vertex arrays and triangle indices of every strand's ribbon; ``crossed``: each strand a
    second ribbon across the first (in its T-N plane), after all the first ones, so the lock
    keeps its width from any side, as the renderer's camera-facing billboards do (a single flat
    ribbon on the scalp is seen edge-on at the silhouette). Both carry the particle's normal."""
    layout, hair, shading = build(style)
    p = particles(layout, hair)
    pos, tan, nor = (np.asarray(a, np.float64) for a in (p.position, p.tangent, p.normal))
    tan = tan / np.maximum(np.linalg.norm(tan, axis=1, keepdims=True), 1e-12)  # unit in float64 too
    nor = nor / np.maximum(np.linalg.norm(nor, axis=1, keepdims=True), 1e-12)
    width, t = np.asarray(p.width, np.float64), np.asarray(p.t, np.float64)
    along = -tan  # T points to the root; the ribbon's tangent follows t towards the tip
    side = np.cross(along, nor)  # in the T-R plane, perpendicular to both
    side /= np.maximum(np.linalg.norm(side, axis=1, keepdims=True), 1e-12)
    half = 0.5 * width[:, None] * side
    positions = np.stack([pos - half, pos + half], axis=1).reshape(-1, 3)
    normals = np.repeat(nor, 2, axis=0)
    # u grows from the first vertex to the second, i.e. along +side = along x N: the bitangent
    # cross(N, along) * w must be +side, so w = -1.
    tangents = np.concatenate([np.repeat(along, 2, axis=0), -np.ones((2 * len(pos), 1))], axis=1)
    texcoords = np.stack([np.repeat(t, 2), np.tile([0.0, 1.0], len(pos))], axis=1)
    colors = np.concatenate([np.repeat(lit_tones(nor, shading), 2, axis=0), np.ones((2 * len(pos), 1))], axis=1)
    quads = []
    for a, n in zip(layout.first, layout.size):
        if n < 2:
            continue
        i = 2 * (a + np.arange(n - 1))
        quads.append(np.stack([i, i + 1, i + 2, i + 1, i + 3, i + 2], axis=1))
    indices = np.concatenate(quads).reshape(-1)
    out = {"POSITION": positions, "NORMAL": normals, "TANGENT": tangents, "TEXCOORD_0": texcoords, "COLOR_0": colors}
    if crossed:
        across = 0.5 * width[:, None] * nor
        out = {k: np.concatenate([v, v]) for k, v in out.items()}
        out["POSITION"][2 * len(pos):] = np.stack([pos - across, pos + across], axis=1).reshape(-1, 3)
        indices = np.concatenate([indices, indices + 2 * len(pos)])
    return {**out, "indices": indices}


def head_sphere(center, radius: float, color, rings: int = 24, segments: int = 48) -> dict[str, np.ndarray]:
    theta = np.linspace(0.0, np.pi, rings + 1)
    phi = np.linspace(0.0, 2.0 * np.pi, segments + 1)
    th, ph = np.meshgrid(theta, phi, indexing="ij")
    normal = np.stack([np.sin(th) * np.sin(ph), np.cos(th), np.sin(th) * np.cos(ph)], axis=-1).reshape(-1, 3)
    idx = np.arange((rings + 1) * (segments + 1)).reshape(rings + 1, segments + 1)
    a, b, c, d = idx[:-1, :-1], idx[1:, :-1], idx[:-1, 1:], idx[1:, 1:]
    tris = np.stack([a, b, c, c, b, d], axis=-1).reshape(-1, 3)
    tris = tris[np.ptp(normal[tris], axis=1).max(axis=1) > 1e-9]  # drop the poles' slivers
    col = np.concatenate([np.broadcast_to(np.asarray(color, np.float64), (len(normal), 3)),
                          np.ones((len(normal), 1))], axis=1)
    return {"POSITION": np.asarray(center) + radius * normal, "NORMAL": normal, "COLOR_0": col,
            "indices": tris.reshape(-1)}


def capsule_mesh(body: np.ndarray, color, rings: int = 12, segments: int = 32) -> dict[str, np.ndarray]:
    """The capsules ``(k, 7)`` as one mesh: each a UV sphere of its radius cut at the equator,
    the half towards ``b`` moved to ``b`` and the other to ``a``, the ring between them twice
    (the cylinder)."""
    pos, nrm, tris = [], [], []
    half = np.linspace(0.0, 0.5 * np.pi, rings // 2 + 1)
    theta = np.concatenate([half, half + 0.5 * np.pi])  # the equator twice
    phi = np.linspace(0.0, 2.0 * np.pi, segments + 1)
    th, ph = np.meshgrid(theta, phi, indexing="ij")
    idx = np.arange(th.size).reshape(th.shape)
    a_, b_, c_, d_ = idx[:-1, :-1], idx[1:, :-1], idx[:-1, 1:], idx[1:, 1:]
    quads = np.stack([a_, b_, c_, c_, b_, d_], axis=-1).reshape(-1, 3)
    toward_b = (np.arange(len(theta)) < len(half))[:, None]
    for cap in np.asarray(body, np.float64).reshape(-1, 7):
        a, b, r = cap[0:3], cap[3:6], cap[6]
        axis = b - a
        u = axis / max(np.linalg.norm(axis), 1e-12) if np.linalg.norm(axis) > 1e-12 else np.array([0.0, 1.0, 0.0])
        v = np.cross(u, [1.0, 0.0, 0.0] if abs(u[0]) < 0.9 else [0.0, 1.0, 0.0])
        v /= np.linalg.norm(v)
        w = np.cross(u, v)
        n = (np.cos(th)[..., None] * u + np.sin(th)[..., None] * (np.cos(ph)[..., None] * v + np.sin(ph)[..., None] * w))
        at = np.where(toward_b[..., None], b, a)
        p = (at + r * n).reshape(-1, 3)
        t = p[quads]
        keep = np.linalg.norm(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]), axis=1) > 1e-12 * r * r  # no pole slivers
        tris.append(quads[keep] + sum(len(q) for q in pos))
        pos.append(p)
        nrm.append(n.reshape(-1, 3))
    normal = np.concatenate(nrm)
    col = np.concatenate([np.broadcast_to(np.asarray(color, np.float64), (len(normal), 3)),
                          np.ones((len(normal), 1))], axis=1)
    return {"POSITION": np.concatenate(pos), "NORMAL": normal, "COLOR_0": col,
            "indices": np.concatenate(tris).reshape(-1)}


class _Buffer:
    """The GLB's binary chunk with its bufferViews and accessors."""

    def __init__(self):
        self.data = bytearray()
        self.views: list[dict] = []
        self.accessors: list[dict] = []

    def add_bytes(self, data: bytes) -> int:
        """A bufferView of raw bytes (an embedded image)."""
        while len(self.data) % 4:
            self.data.append(0)
        self.views.append({"buffer": 0, "byteOffset": len(self.data), "byteLength": len(data)})
        self.data += data
        return len(self.views) - 1

    def add(self, array: np.ndarray, kind: str, indices: bool = False, dtype=np.float32, target: bool = True) -> int:
        dtype = np.uint32 if indices else dtype
        arr = np.ascontiguousarray(array, dtype)
        while len(self.data) % 4:
            self.data.append(0)
        view = {"buffer": 0, "byteOffset": len(self.data), "byteLength": arr.nbytes}
        if target:  # vertex attributes and indices; not inverse bind matrices
            view["target"] = _ELEMENT_ARRAY_BUFFER if indices else _ARRAY_BUFFER
        self.views.append(view)
        self.data += arr.tobytes()
        component = {np.dtype(np.float32): _FLOAT, np.dtype(np.uint16): _UINT16, np.dtype(np.uint32): _UINT32}
        acc = {"bufferView": len(self.views) - 1, "componentType": component[arr.dtype],
               "count": int(arr.shape[0]), "type": kind}
        if indices:
            acc.update(min=[int(arr.min())], max=[int(arr.max())])
        elif arr.dtype == np.float32 and kind != "MAT4":
            flat = arr.reshape(len(arr), -1)
            acc.update(min=[float(v) for v in flat.min(0)], max=[float(v) for v in flat.max(0)])
        self.accessors.append(acc)
        return len(self.accessors) - 1


_TYPES = {"POSITION": "VEC3", "NORMAL": "VEC3", "TANGENT": "VEC4", "TEXCOORD_0": "VEC2", "TEXCOORD_1": "VEC2",
          "COLOR_0": "VEC4",
          "JOINTS_0": "VEC4", "WEIGHTS_0": "VEC4"}


def _primitive(buf: _Buffer, mesh: dict, material: int) -> dict:
    attrs = {k: buf.add(v, _TYPES[k], dtype=np.uint16 if k == "JOINTS_0" else np.float32)
             for k, v in mesh.items() if k != "indices"}
    return {"attributes": attrs, "indices": buf.add(mesh["indices"], "SCALAR", indices=True), "material": material,
            "mode": 4}


@dataclass(frozen=True)
class Frame:
    """Where diffhair's units go in the file: metres (the head's radius HEAD_RADIUS_M), the
    head's centre at ``origin``; ``turn``: half a turn about Y, for VRM 0.x, which faces -Z
    (diffhair's face and glTF's front are +Z)."""

    scale: float
    center: tuple[float, float, float]
    origin: tuple[float, float, float] = (0.0, 0.0, 0.0)
    turn: bool = False

    @staticmethod
    def metres(style: Style, origin=(0.0, 0.0, 0.0), turn: bool = False) -> "Frame":
        return Frame(HEAD_RADIUS_M / style.head_radius, tuple(style.head_center), tuple(origin), turn)

    def vector(self, v: np.ndarray) -> np.ndarray:
        return np.asarray(v, np.float64) * (np.array([-1.0, 1.0, -1.0]) if self.turn else 1.0)

    def point(self, x: np.ndarray) -> np.ndarray:
        return self.vector((np.asarray(x, np.float64) - self.center) * self.scale) + self.origin


@dataclass
class Bone:
    name: str
    parent: int  # index in the skeleton, -1 for the root
    position: np.ndarray  # in the file's frame


#: The head bone sits this many head radii below the head's centre (where the skull meets the
#: neck), so the head and its hair nod about the neck, not about the middle of the head.
HEAD_BONE_DROP = 0.7


def head_skeleton(style: Style, frame: Frame) -> list[Bone]:
    """The one bone a plain .glb's hair hangs from: the head."""
    return [Bone("head", -1, frame.point(np.asarray(style.head_center) - [0.0, HEAD_BONE_DROP * style.head_radius, 0.0]))]


class Skinned:
    """The skinned hair, the head and their nodes, as a glTF document under construction;
    ``extensions`` (VRM, springs, MToon) are added by the caller from the node indices here."""

    def __init__(self, style: Style, frame: Frame, skeleton: list[Bone], max_bones: int | None = None):
        layout, hair, shading = build(style)
        self.style, self.frame, self.shading = style, frame, shading
        self.rig: Rig = hair_rig(layout, hair, max_bones)
        ribbons = hair_ribbons(style, crossed=True)
        # The highlight strips, baked into an atlas (export/highlight.py) read through TEXCOORD_0,
        # as MToon readers take textures from the first UV set; (t along, u across) moves to TEXCOORD_1.
        atlas, owner = highlight_atlas(layout, hair, shading)
        half = len(ribbons["POSITION"]) // 2
        ribbons["TEXCOORD_1"] = ribbons["TEXCOORD_0"]
        ribbons["TEXCOORD_0"] = np.tile(atlas_texcoords(layout, owner, ribbons["TEXCOORD_1"][:half]), (2, 1))
        # The material's base colour is the ramp's lit tone (MToon's lit colour: MToon readers
        # ignore vertex colours); COLOR_0 scales it to each vertex's tone, so a plain glTF viewer
        # shows the ramp's tones. glTF's colours are linear, the style's sRGB.
        self.lit = srgb_to_linear(lit_and_shade(shading.hair_thresholds, shading.hair_colors)[0])
        tones = srgb_to_linear(ribbons["COLOR_0"][:, :3])
        ribbons["COLOR_0"][:, :3] = np.clip(tones / np.maximum(self.lit, 1e-6), 0.0, 1.0)
        ribbons["POSITION"] = frame.point(ribbons["POSITION"])
        ribbons["NORMAL"] = frame.vector(ribbons["NORMAL"])
        ribbons["TANGENT"] = np.concatenate([frame.vector(ribbons["TANGENT"][:, :3]), ribbons["TANGENT"][:, 3:]], axis=1)
        self.nodes: list[dict] = []
        self.bone_nodes = []
        for b in skeleton:
            at = b.position - (skeleton[b.parent].position if b.parent >= 0 else 0.0)
            self.bone_nodes.append(self._node(b.name, at))
            if b.parent >= 0:
                self.nodes[self.bone_nodes[b.parent]].setdefault("children", []).append(self.bone_nodes[-1])
        self.head_node = self.bone_nodes[[b.name for b in skeleton].index("head")]
        head_at = skeleton[[b.name for b in skeleton].index("head")].position
        joints = frame.point(self.rig.positions)
        self.joint_nodes = np.zeros(len(joints), int)
        for j, parent in enumerate(self.rig.parent):
            base = head_at if parent < 0 else joints[parent]
            self.joint_nodes[j] = self._node(f"hair_{j}", joints[j] - base)
            up = self.head_node if parent < 0 else int(self.joint_nodes[parent])
            self.nodes[up].setdefault("children", []).append(int(self.joint_nodes[j]))
        # The skin: the head bone (the joints' common root) and the hair's joints.
        skin_nodes = [self.head_node, *map(int, self.joint_nodes)]
        world = np.concatenate([[head_at], joints])
        ibm = np.tile(np.eye(4), (len(world), 1, 1))
        ibm[:, 3, :3] = -world  # column-major: the translation is the fourth column
        particle_joints = 1 + self.rig.skin_joints  # 0 is the head bone
        per_vertex = lambda a: np.tile(np.repeat(np.concatenate([a, np.zeros_like(a)], axis=1), 2, axis=0), (2, 1))  # noqa: E731
        ribbons["JOINTS_0"] = per_vertex(particle_joints)  # two vertices a particle, in each of the two ribbons
        ribbons["WEIGHTS_0"] = per_vertex(self.rig.skin_weights)
        self.buf = _Buffer()
        png = io.BytesIO()
        Image.fromarray(atlas, "L").convert("RGB").save(png, format="PNG")
        self.images = [{"name": "highlight", "bufferView": self.buf.add_bytes(png.getvalue()), "mimeType": "image/png"}]
        self.highlight_texture = 0
        self.highlight_color = srgb_to_linear(shading.spec_color)
        self.skins = [{"name": "hair", "joints": skin_nodes, "skeleton": self.head_node,
                       "inverseBindMatrices": self.buf.add(ibm.reshape(len(world), 16), "MAT4", target=False)}]
        self.materials: list[dict] = []
        # The flat ribbons and the crossing ones apart: MToon's outline (an inverted hull along the
        # normals) suits the flat ribbons; on the crossing ones, whose normals lie in their own
        # plane, it would draw black fins, so their material has none.
        half = len(ribbons["POSITION"]) // 2
        flat = {k: v[:half] for k, v in ribbons.items() if k != "indices"}
        cross = {k: v[half:] for k, v in ribbons.items() if k != "indices"}
        n_flat = len(ribbons["indices"]) // 2
        flat["indices"], cross["indices"] = ribbons["indices"][:n_flat], ribbons["indices"][n_flat:] - half
        self.meshes = [{"name": "hair", "primitives": [_primitive(self.buf, flat, self._material("hair")),
                                                       _primitive(self.buf, cross, self._material("hair_cross"))]}]
        sphere = head_sphere(np.zeros(3), style.head_radius * frame.scale, style.shading.skin_tones.colors[0])
        sphere["NORMAL"] = frame.vector(sphere["NORMAL"])
        self.skin_lit = srgb_to_linear(lit_and_shade(shading.skin_thresholds, shading.skin_colors)[0])
        sphere["COLOR_0"][:, :3] = np.clip(srgb_to_linear(sphere["COLOR_0"][:, :3]) / np.maximum(self.skin_lit, 1e-6),
                                           0.0, 1.0)
        skin = self._material("skin")
        self.meshes.append({"name": "head", "primitives": [_primitive(self.buf, sphere, skin)]})
        self.hair_node = self._node("hair", None, mesh=0, skin=0)
        self.head_centre = frame.point(style.head_center) - head_at  # in the head bone's frame
        head_mesh = self._node("head_mesh", self.head_centre, mesh=1)
        self.nodes[self.head_node].setdefault("children", []).append(head_mesh)
        self.roots = [i for i, b in zip(self.bone_nodes, skeleton) if b.parent < 0] + [self.hair_node]
        solids = [sphere]
        #: The body's capsules in the file's frame (metres), and the node that holds them: the
        #: neck and shoulders stay put while the head and its hair move, so it is a root.
        self.body = np.zeros((0, 7))
        self.body_node = None
        if len(style.body):
            caps = np.asarray(style.body, np.float64)
            self.body = np.concatenate([frame.point(caps[:, 0:3]), frame.point(caps[:, 3:6]),
                                        caps[:, 6:7] * frame.scale], axis=1)
            solid = capsule_mesh(self.body, style.shading.skin_tones.colors[0])
            solid["COLOR_0"][:, :3] = sphere["COLOR_0"][:1, :3]  # the head's skin tone
            self.meshes.append({"name": "body", "primitives": [_primitive(self.buf, solid, skin)]})
            self.body_node = self._node("body", None, mesh=len(self.meshes) - 1)
            self.roots.append(self.body_node)
            solids.append(solid)
        self.n_vertices = len(ribbons["POSITION"]) + sum(len(s["POSITION"]) for s in solids)
        self.n_triangles = (len(ribbons["indices"]) + sum(len(s["indices"]) for s in solids)) // 3

    def _node(self, name: str, translation, **kw) -> int:
        node = {"name": name, **kw}
        if translation is not None:
            node["translation"] = [float(v) for v in translation]
        self.nodes.append(node)
        return len(self.nodes) - 1

    def _material(self, name: str) -> int:
        hair = name.startswith("hair")
        base = self.lit if hair else self.skin_lit  # the ramps' lit tones (COLOR_0 scales them)
        self.materials.append({"name": name, "doubleSided": hair, "pbrMetallicRoughness": {
            "baseColorFactor": [*map(float, base), 1.0], "metallicFactor": 0.0, "roughnessFactor": 1.0}})
        if hair:  # the baked highlight strips, in the highlight's colour
            self.materials[-1].update(emissiveTexture={"index": self.highlight_texture, "texCoord": 0},
                                      emissiveFactor=[*map(float, self.highlight_color)])
        return len(self.materials) - 1

    def document(self, extensions: dict, extensions_used: list[str]) -> tuple[dict, bytes]:
        doc = style_to_dict(self.style)
        gltf = {
            "asset": {"version": "2.0", "generator": "diffhair"},
            "scene": 0,
            "scenes": [{"name": self.style.name, "nodes": self.roots,
                        "extras": {"shading": doc["shading"], "diffhair_style": doc}}],
            "nodes": self.nodes, "meshes": self.meshes, "skins": self.skins, "materials": self.materials,
            "images": self.images, "textures": [{"sampler": 0, "source": 0}],
            # Nearest texels: each strand's rows of the atlas stay its own.
            "samplers": [{"magFilter": 9728, "minFilter": 9728, "wrapS": 33071, "wrapT": 33071}],
            "accessors": self.buf.accessors, "bufferViews": self.buf.views,
            "buffers": [{"byteLength": len(self.buf.data)}],
        }
        if extensions:
            gltf["extensionsUsed"] = extensions_used
            gltf["extensions"] = extensions
        return gltf, bytes(self.buf.data)


def export_glb(style: Style, out: str | Path, max_bones: int | None = None) -> dict:
    """Write ``style`` as a .glb file (atomically): the hair skinned to chains of joints with
    spring bones (VRMC_springBone) and toon materials (VRMC_materials_mtoon), which three-vrm and
    other VRM readers load as hair alone; any glTF viewer shows it in its rest pose."""
    from .vrm import add_hair_extensions

    out = checked_out(out, (".glb",))
    frame = Frame.metres(style)
    model = Skinned(style, frame, head_skeleton(style, frame), max_bones)
    gltf, binary = model.document(*add_hair_extensions(model, {}, []))
    atomic_write_bytes(out, glb_bytes(gltf, binary))
    return {"vertices": model.n_vertices, "triangles": model.n_triangles, "joints": len(model.rig.positions),
            "bytes": out.stat().st_size}


def glb_bytes(gltf: dict, binary: bytes) -> bytes:
    text = json.dumps(gltf, separators=(",", ":")).encode()
    text += b" " * (-len(text) % 4)
    binary += b"\0" * (-len(binary) % 4)
    total = 12 + 8 + len(text) + 8 + len(binary)
    return (struct.pack("<4sII", b"glTF", 2, total) + struct.pack("<I4s", len(text), b"JSON") + text
            + struct.pack("<I4s", len(binary), b"BIN\0") + binary)
