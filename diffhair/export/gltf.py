"""Export to glTF 2.0 binary (``diffhair export``): hair ribbons and the head, for engines.

Each strand becomes a ribbon through its particles lying in the strand's T-R plane (two
vertices per particle, half its billboard width either side along R = T x H), so its face
normal is the particle's N; attributes POSITION, NORMAL, TANGENT (along the strand towards the
tip, w the handedness of the (t, u) texture frame), TEXCOORD_0 = (t along, u across) and COLOR_0
(the hair tone under the style's light). The head is a UV sphere in the first skin tone. The
shading parameters travel in the scene's ``extras`` (the style file's ``shading`` object), and
the whole style file under ``extras.diffhair_style``.

Written by hand with numpy and struct: the format is small, and no dependency is needed.
"""

from __future__ import annotations

import json
import struct
from pathlib import Path

import numpy as np

from ..io import atomic_write_bytes
from ..model import build, particles
from ..style import Style, style_to_dict
from .common import checked_out, lit_tones

_FLOAT, _UINT32 = 5126, 5125
_ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER = 34962, 34963


def hair_ribbons(style: Style) -> dict[str, np.ndarray]:
    """Vertex arrays and triangle indices of every strand's ribbon."""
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
    return {"POSITION": positions, "NORMAL": normals, "TANGENT": tangents, "TEXCOORD_0": texcoords,
            "COLOR_0": colors, "indices": np.concatenate(quads).reshape(-1)}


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


class _Buffer:
    """The GLB's binary chunk with its bufferViews and accessors."""

    def __init__(self):
        self.data = bytearray()
        self.views: list[dict] = []
        self.accessors: list[dict] = []

    def add(self, array: np.ndarray, kind: str, indices: bool = False) -> int:
        arr = np.ascontiguousarray(array, np.uint32 if indices else np.float32)
        while len(self.data) % 4:
            self.data.append(0)
        self.views.append({"buffer": 0, "byteOffset": len(self.data), "byteLength": arr.nbytes,
                           "target": _ELEMENT_ARRAY_BUFFER if indices else _ARRAY_BUFFER})
        self.data += arr.tobytes()
        acc = {"bufferView": len(self.views) - 1, "componentType": _UINT32 if indices else _FLOAT,
               "count": int(arr.shape[0]), "type": kind}
        if indices:
            acc.update(min=[int(arr.min())], max=[int(arr.max())])
        else:
            flat = arr.reshape(len(arr), -1)
            acc.update(min=[float(v) for v in flat.min(0)], max=[float(v) for v in flat.max(0)])
        self.accessors.append(acc)
        return len(self.accessors) - 1


_TYPES = {"POSITION": "VEC3", "NORMAL": "VEC3", "TANGENT": "VEC4", "TEXCOORD_0": "VEC2", "COLOR_0": "VEC4"}


def _primitive(buf: _Buffer, mesh: dict, material: int) -> dict:
    attrs = {k: buf.add(v, _TYPES[k]) for k, v in mesh.items() if k != "indices"}
    return {"attributes": attrs, "indices": buf.add(mesh["indices"], "SCALAR", indices=True), "material": material,
            "mode": 4}


def export_glb(style: Style, out: str | Path) -> dict:
    """Write ``style`` as a .glb file (atomically) and return a summary."""
    out = checked_out(out, (".glb",))
    ribbons = hair_ribbons(style)
    head = head_sphere(style.head_center, style.head_radius, style.shading.skin_tones.colors[0])
    buf = _Buffer()
    meshes = [{"name": "hair", "primitives": [_primitive(buf, ribbons, 0)]},
              {"name": "head", "primitives": [_primitive(buf, head, 1)]}]
    doc = style_to_dict(style)
    gltf = {
        "asset": {"version": "2.0", "generator": "diffhair"},
        "scene": 0,
        "scenes": [{"name": style.name, "nodes": [0, 1], "extras": {"shading": doc["shading"], "diffhair_style": doc}}],
        "nodes": [{"name": "hair", "mesh": 0}, {"name": "head", "mesh": 1}],
        "meshes": meshes,
        "materials": [
            {"name": "hair", "doubleSided": True, "pbrMetallicRoughness": {"metallicFactor": 0.0, "roughnessFactor": 1.0}},
            {"name": "skin", "pbrMetallicRoughness": {"metallicFactor": 0.0, "roughnessFactor": 1.0}},
        ],
        "accessors": buf.accessors,
        "bufferViews": buf.views,
        "buffers": [{"byteLength": len(buf.data)}],
    }
    atomic_write_bytes(out, _glb(gltf, bytes(buf.data)))
    return {"vertices": int(len(ribbons["POSITION"]) + len(head["POSITION"])),
            "triangles": int((len(ribbons["indices"]) + len(head["indices"])) // 3), "bytes": out.stat().st_size}


def _glb(gltf: dict, binary: bytes) -> bytes:
    text = json.dumps(gltf, separators=(",", ":")).encode()
    text += b" " * (-len(text) % 4)
    binary += b"\0" * (-len(binary) % 4)
    total = 12 + 8 + len(text) + 8 + len(binary)
    return (struct.pack("<4sII", b"glTF", 2, total) + struct.pack("<I4s", len(text), b"JSON") + text
            + struct.pack("<I4s", len(binary), b"BIN\0") + binary)
