"""glTF export: the .glb passes the Khronos validator (Node package gltf-validator, installed by
.ci/run) and loads in trimesh with the attributes SPEC 5 asks for."""

import json
import os
import shutil
import struct
import subprocess
from pathlib import Path

import numpy as np
import pytest

from diffhair import template
from diffhair.cli import main
from diffhair.export import export_glb, hair_ribbons
from diffhair.templates import TEMPLATES

ROOT = Path(__file__).resolve().parents[1]
NODE_MODULES = Path(os.environ.get("DIFFHAIR_NODE_MODULES", ROOT / ".ci" / "node" / "node_modules"))


def _gltf_json(path: Path) -> dict:
    data = path.read_bytes()
    magic, version, total = struct.unpack_from("<4sII", data)
    assert magic == b"glTF" and version == 2 and total == len(data)
    length, kind = struct.unpack_from("<I4s", data, 12)
    assert kind == b"JSON"
    return json.loads(data[20:20 + length])


@pytest.mark.parametrize("name", list(TEMPLATES))
def test_export_loads_in_trimesh_with_ribbon_attributes(tmp_path, name):
    import trimesh

    out = tmp_path / f"{name}.glb"
    info = export_glb(template(name), out)
    doc = _gltf_json(out)
    attrs = doc["meshes"][0]["primitives"][0]["attributes"]
    assert set(attrs) == {"POSITION", "NORMAL", "TANGENT", "TEXCOORD_0", "TEXCOORD_1", "COLOR_0", "JOINTS_0", "WEIGHTS_0"}
    assert doc["scenes"][0]["extras"]["shading"]["specular"]["shininess"] > 0
    scene = trimesh.load(out, force="scene")
    assert len(scene.geometry) == sum(len(m["primitives"]) for m in doc["meshes"]) == 3  # flat and crossing ribbons, head
    total = sum(len(g.vertices) for g in scene.geometry.values())
    assert total == info["vertices"]


def test_ribbons_lie_in_the_tangent_plane_and_face_out():
    style = template("bob")
    r = hair_ribbons(style)
    pos, nor, tan = r["POSITION"], r["NORMAL"], r["TANGENT"]
    assert np.allclose(np.linalg.norm(nor, axis=1), 1.0, atol=1e-6)
    assert np.allclose(np.linalg.norm(tan[:, :3], axis=1), 1.0, atol=1e-6) and set(np.unique(tan[:, 3])) == {-1.0}
    across = pos[1::2] - pos[0::2]  # the two vertices of each particle
    n = nor[0::2]
    assert np.abs(np.sum(across * n, axis=1)).max() < 1e-6  # the ribbon is perpendicular to N
    assert np.abs(np.sum(across * tan[0::2, :3], axis=1)).max() < 1e-6  # and across the strand
    outward = pos[0::2] + 0.5 * across - np.asarray(style.head_center)
    assert np.mean(np.sum(n * outward, axis=1) > 0) > 0.95
    uv = r["TEXCOORD_0"]
    assert uv[:, 0].min() == 0.0 and uv[:, 0].max() == 1.0 and set(np.unique(uv[:, 1])) == {0.0, 1.0}


def validator():
    """A function giving the Khronos validator's ``issues`` of a file; the test skips without
    the validator, or fails where it must run (.ci/run installs it)."""
    node = shutil.which("node")
    if node is None or not (NODE_MODULES / "gltf-validator").is_dir():
        if os.environ.get("DIFFHAIR_REQUIRE_VALIDATOR"):
            pytest.fail(f"gltf-validator not found in {NODE_MODULES} (npm install --prefix .ci/node gltf-validator)")
        pytest.skip("the Node package gltf-validator is not installed (.ci/run installs it)")

    def issues(path: Path) -> dict:
        r = subprocess.run([node, str(ROOT / "tests" / "validate_gltf.js"), str(path)], capture_output=True,
                           text=True, env={**os.environ, "NODE_PATH": str(NODE_MODULES)})
        assert r.returncode == 0, r.stderr
        return json.loads(r.stdout)["issues"]

    return issues


def test_export_passes_the_khronos_validator(tmp_path):
    validate = validator()
    out = tmp_path / "long.glb"
    assert main(["export", str(_style(tmp_path, "long")), "--out", str(out)]) == 0
    issues = validate(out)
    assert issues["numErrors"] == 0, issues["messages"][:5]


def _style(tmp_path: Path, name: str) -> Path:
    path = tmp_path / f"{name}.json"
    main(["templates", "--export", name, str(path)])
    return path


def test_export_bad_output_is_one_line_and_exit_2(tmp_path, capsys):
    style = _style(tmp_path, "bob")
    assert main(["export", str(style), "--out", str(tmp_path / "x.obj")]) == 2
    assert main(["export", str(style), "--out", str(tmp_path / "no" / "x.glb")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and all("--out" in line for line in err)


def _glb_accessors(path: Path):
    """The document and a reader of its accessors as arrays (from the binary chunk here, not
    through the exporter's code)."""
    data = path.read_bytes()
    doc = _gltf_json(path)
    json_length = struct.unpack_from("<I", data, 12)[0]
    bin_length, kind = struct.unpack_from("<I4s", data, 20 + json_length)
    assert kind == b"BIN\0"
    binary = data[28 + json_length:28 + json_length + bin_length]
    width = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}

    def accessor(i: int) -> np.ndarray:
        acc = doc["accessors"][i]
        view = doc["bufferViews"][acc["bufferView"]]
        dtype = {5126: np.float32, 5125: np.uint32, 5123: np.uint16}[acc["componentType"]]
        arr = np.frombuffer(binary, dtype, acc["count"] * width[acc["type"]], view["byteOffset"])
        return arr.reshape(acc["count"], -1) if width[acc["type"]] > 1 else arr

    return doc, accessor


def _glb_arrays(path: Path) -> tuple[dict, dict[str, dict[str, np.ndarray]]]:
    """The document and, for each mesh by name, its attributes and indices as arrays."""
    doc, accessor = _glb_accessors(path)
    meshes = {}
    for mesh in doc["meshes"]:
        prim = mesh["primitives"][0]
        meshes[mesh["name"]] = {k: accessor(i) for k, i in prim["attributes"].items()} | {
            "indices": accessor(prim["indices"])}
    return doc, meshes


def test_the_glb_holds_the_toon_tones_the_head_and_the_style_itself(tmp_path):
    """What a viewer reads from the file: each hair vertex coloured (base colour times COLOR_0)
    with the tone its normal gets under the style's light (SPEC 3.2's ramp), the head a sphere
    of the style's head (in metres: its radius 9 cm) in its skin tone, and the style file embedded
    so that it loads back unchanged."""
    from diffhair.gl.textures import RAMP_TEXELS
    from diffhair.style import load_style, style_from_dict, style_to_dict

    path = _style(tmp_path, "long")
    style = load_style(path)
    out = tmp_path / "long.glb"
    assert main(["export", str(path), "--out", str(out)]) == 0
    doc, meshes = _glb_arrays(out)
    hair, head = meshes["hair"], meshes["head"]
    sh = style.shading
    light = np.asarray(sh.light_direction, np.float64)
    ndotl = hair["NORMAL"].astype(np.float64) @ (light / np.linalg.norm(light))
    thresholds = np.asarray(sh.hair_tones.thresholds)
    tone = np.searchsorted(thresholds, ndotl, side="right")
    clear = np.abs(ndotl[:, None] - thresholds[None]).min(1) > 2.0 / RAMP_TEXELS
    srgb = np.asarray(sh.hair_tones.colors, np.float64)
    want = np.where(srgb <= 0.04045, srgb / 12.92, ((srgb + 0.055) / 1.055) ** 2.4)[tone]  # glTF's colours are linear
    assert clear.mean() > 0.8 and len(np.unique(tone[clear])) >= 2  # the test sees more than one tone
    base = np.asarray(doc["materials"][doc["meshes"][0]["primitives"][0]["material"]]["pbrMetallicRoughness"]
                      ["baseColorFactor"][:3])
    np.testing.assert_allclose(base * hair["COLOR_0"][clear, :3], want[clear], atol=1e-6)
    assert np.all(hair["COLOR_0"][:, 3] == 1.0) and hair["indices"].max() < len(hair["POSITION"])

    radius = np.linalg.norm(head["POSITION"], axis=1)  # about the head mesh's node, at the head's centre
    np.testing.assert_allclose(radius, 0.09, rtol=1e-5)
    skin = np.asarray(sh.skin_tones.colors[0], np.float64)
    skin = np.where(skin <= 0.04045, skin / 12.92, ((skin + 0.055) / 1.055) ** 2.4)
    base = doc["materials"][doc["meshes"][1]["primitives"][0]["material"]]["pbrMetallicRoughness"]["baseColorFactor"]
    np.testing.assert_allclose(np.asarray(base[:3]) * head["COLOR_0"][:, :3], np.broadcast_to(skin, (len(radius), 3)),
                               atol=1e-6)
    assert len(head["indices"]) % 3 == 0 and head["indices"].max() < len(radius)

    embedded = doc["scenes"][0]["extras"]["diffhair_style"]
    assert style_to_dict(style_from_dict(embedded)) == style_to_dict(style)
    assert json.loads(path.read_text()) == json.loads(json.dumps(embedded))
