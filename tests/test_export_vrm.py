"""Skinned hair with spring bones (issue 17, parts 1 and 2): the .glb and .vrm (1.0 and 0.x) files
read back here from their bytes, not through the exporter: the skin reproduces the rendered
ribbons at rest and moves a strand with its own chain only; the springs, colliders, humanoid,
meta and MToon hold what the VRM specifications require; every file passes the Khronos validator."""

from pathlib import Path

import numpy as np
import pytest

from diffhair import template
from diffhair.cli import main
from diffhair.export import hair_ribbons
from diffhair.style import save_style
from diffhair.templates import TEMPLATES

from .test_export import _glb_accessors, _glb_arrays, validator

#: VRM 1.0's required human bones (VRMC_vrm humanoid), and VRM 0.x's.
REQUIRED_1 = {"hips", "spine", "head", "leftUpperArm", "leftLowerArm", "leftHand", "rightUpperArm", "rightLowerArm",
              "rightHand", "leftUpperLeg", "leftLowerLeg", "leftFoot", "rightUpperLeg", "rightLowerLeg", "rightFoot"}
REQUIRED_0 = REQUIRED_1 | {"chest", "neck"}


def _export(tmp_path: Path, name: str, out: str, *extra: str) -> Path:
    style = tmp_path / f"{name}.json"
    save_style(template(name), style)
    assert main(["export", str(style), "--out", str(tmp_path / out), *extra]) == 0
    return tmp_path / out


def _world(doc: dict) -> dict[int, np.ndarray]:
    """Each node's world translation (the exporter writes translations only)."""
    parent = {c: i for i, n in enumerate(doc["nodes"]) for c in n.get("children", [])}

    def at(i):
        t = np.asarray(doc["nodes"][i].get("translation", [0.0, 0.0, 0.0]))
        return t + (at(parent[i]) if i in parent else 0.0)

    assert all("rotation" not in n and "matrix" not in n and "scale" not in n for n in doc["nodes"])
    return {i: at(i) for i in range(len(doc["nodes"]))}, parent


def _skinned(path: Path, mesh: dict, moved: dict[int, np.ndarray] | None = None) -> np.ndarray:
    """Linear-blend skinning of the hair mesh with the file's inverse bind matrices, each node
    in ``moved`` turned by that rotation about itself (its subtree with it), the rest at rest."""
    doc, accessor = _glb_accessors(path)
    skin = doc["skins"][0]
    joints, nodes = skin["joints"], doc["nodes"]
    inverse_bind = accessor(skin["inverseBindMatrices"]).reshape(-1, 4, 4).transpose(0, 2, 1)  # column-major
    assert len(inverse_bind) == len(joints)
    parent = {c: i for i, n in enumerate(nodes) for c in n.get("children", [])}

    def matrix(i):  # world matrix of node i
        local = np.eye(4)
        local[:3, 3] = nodes[i].get("translation", [0.0, 0.0, 0.0])
        if moved and i in moved:
            local[:3, :3] = moved[i]
        return (matrix(parent[i]) if i in parent else np.eye(4)) @ local

    joint_matrix = np.stack([matrix(j) for j in joints]) @ inverse_bind
    v = np.concatenate([mesh["POSITION"].astype(np.float64), np.ones((len(mesh["POSITION"]), 1))], axis=1)
    out = np.zeros_like(v)
    for k in range(4):
        out += mesh["WEIGHTS_0"][:, k, None] * np.einsum("nij,nj->ni", joint_matrix[mesh["JOINTS_0"][:, k]], v)
    return out[:, :3]


def _rotation(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


@pytest.mark.parametrize("name", ["bob", "long"])
def test_the_skin_is_the_ribbons_at_rest_and_a_strand_follows_its_own_chain(tmp_path, name):
    path = _export(tmp_path, name, f"{name}.glb")
    doc, meshes = _glb_arrays(path)
    hair = meshes["hair"]
    world, parent = _world(doc)
    skin = doc["skins"][0]
    assert hair["JOINTS_0"].dtype == np.uint16
    np.testing.assert_allclose(hair["WEIGHTS_0"].sum(axis=1), 1.0, atol=1e-6)
    np.testing.assert_allclose(_skinned(path, hair), hair["POSITION"], atol=1e-6)  # at rest: the mesh
    # Against the rendered ribbons: metres, the head's centre at the origin.
    ribbons = hair_ribbons(template(name))
    scale = 0.09 / template(name).head_radius
    np.testing.assert_allclose(hair["POSITION"], (ribbons["POSITION"] - template(name).head_center) * scale, atol=1e-6)

    # Chains: each joint the child of the one before, the first a child of the head bone; a
    # strand's vertices follow the joints of one chain only.
    springs = doc["extensions"]["VRMC_springBone"]["springs"]
    head = skin["skeleton"]
    assert doc["nodes"][head]["name"] == "head" and skin["joints"][0] == head
    chain_of = {}
    for c, spring in enumerate(springs):
        nodes = [j["node"] for j in spring["joints"]]
        assert len(nodes) >= 2 and parent[nodes[0]] == head
        assert all(parent[b] == a for a, b in zip(nodes, nodes[1:]))
        assert "children" not in doc["nodes"][nodes[-1]]  # the end joint: the last segment swings too
        chain_of.update({n: c for n in nodes})
    joints = np.asarray(skin["joints"])
    place = {j["node"]: k for spring in springs for k, j in enumerate(spring["joints"])}  # a joint's place in its chain
    layout_first = np.cumsum([0] + [2 * n for n in _sizes(name)])
    for a, b in zip(layout_first[:-1], layout_first[1:]):
        used = {chain_of[joints[j]] for j, w in zip(hair["JOINTS_0"][a:b].ravel(), hair["WEIGHTS_0"][a:b].ravel())
                if w > 0}
        assert len(used) == 1
        # Blended, not rigid: down the strand (TEXCOORD_1's t) the place between its two joints
        # (the first's place plus the second's weight) grows smoothly from the root to the tip.
        j, w = hair["JOINTS_0"][a:b:2], hair["WEIGHTS_0"][a:b:2]
        along = np.array([place[joints[j0]] for j0 in j[:, 0]]) + w[:, 1]
        assert np.all(np.diff(hair["TEXCOORD_1"][a:b:2, 0]) > 0) and np.all(np.diff(along) >= -1e-6)
        assert along[0] == 0 and along[-1] == pytest.approx(len(springs[used.pop()]["joints"]) - 1)
        assert np.diff(along).max() < 0.9 and np.mean(np.abs(along - np.round(along)) > 1e-3) > 0.5, along

    # Turning one chain's first joint moves that strand's vertices, and no others.
    first = springs[0]["joints"][0]["node"]
    moved = _skinned(path, hair, {first: _rotation([1, 0, 0], 0.5)})
    changed = np.linalg.norm(moved - hair["POSITION"], axis=1) > 1e-6
    mine = np.isin(joints[hair["JOINTS_0"]], [j["node"] for j in springs[0]["joints"]]).any(axis=1)
    assert changed.any() and not (changed & ~mine).any()
    # Turning a joint half-way down moves the lock from there on: the vertices weighted to it or
    # to a joint after it, none weighted only to the joints before it (the root part stays).
    chain = [j["node"] for j in springs[0]["joints"]]
    k = len(chain) // 2
    moved = _skinned(path, hair, {chain[k]: _rotation([1, 0, 0], 0.5)})
    changed = np.linalg.norm(moved - hair["POSITION"], axis=1) > 1e-6
    after = (np.isin(joints[hair["JOINTS_0"]], chain[k + 1:]) & (hair["WEIGHTS_0"] > 1e-6)).any(axis=1)
    before = mine & ~np.isin(joints[hair["JOINTS_0"]], chain[k:]).any(axis=1)
    assert after.any() and changed[after].all() and not changed[before].any()


def _linear(c):
    """sRGB to linear (IEC 61966-2-1), written here rather than taken from the exporter."""
    c = np.asarray(c, np.float64)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def _sizes(name: str) -> list[int]:
    from diffhair import build

    layout, _, _ = build(template(name))
    return [int(n) for n in layout.size if n > 0]


def test_springs_and_mtoon_come_from_the_style(tmp_path):
    doc, _ = _glb_arrays(_export(tmp_path, "long", "long.glb"))
    style = template("long")
    assert set(doc["extensionsUsed"]) == {"VRMC_springBone", "VRMC_materials_mtoon"}
    sb = doc["extensions"]["VRMC_springBone"]
    assert sb["specVersion"] == "1.0"
    (collider,) = sb["colliders"]
    world, _ = _world(doc)
    centre = world[collider["node"]] + collider["shape"]["sphere"]["offset"]
    np.testing.assert_allclose(centre, 0.0, atol=1e-6)  # the head's centre, in the head bone's frame
    radius = collider["shape"]["sphere"]["radius"]
    assert 0.06 < radius <= 0.09  # inside the head (9 cm), shrunk where the hair lies closer
    # At rest no joint touches it: the styled pose collides with nothing.
    for spring in sb["springs"]:
        for j in spring["joints"]:
            assert np.linalg.norm(world[j["node"]] - centre) >= radius + j["hitRadius"] - 1e-6
    assert sb["colliderGroups"] == [{"name": "head", "colliders": [0]}]
    for spring in sb["springs"]:
        stiff = [j["stiffness"] for j in spring["joints"]]
        assert spring["colliderGroups"] == [0] and stiff == sorted(stiff, reverse=True)  # loose towards the tip
        for j in spring["joints"]:
            assert 0 <= j["hitRadius"] < 0.09 and 0 < j["dragForce"] < 1 and j["gravityPower"] == 0
        assert all(j["hitRadius"] > 0 for j in spring["joints"][:-1])  # 0 only at the tip
    hair = doc["materials"][doc["meshes"][0]["primitives"][0]["material"]]
    mtoon = hair["extensions"]["VRMC_materials_mtoon"]
    colors = _linear(np.asarray(style.shading.hair_tones.colors))
    np.testing.assert_allclose(hair["pbrMetallicRoughness"]["baseColorFactor"][:3], colors[-1])
    np.testing.assert_allclose(mtoon["shadeColorFactor"], colors[-2])
    assert mtoon["shadingShiftFactor"] == pytest.approx(-style.shading.hair_tones.thresholds[-1])
    np.testing.assert_allclose(mtoon["outlineColorFactor"], _linear(style.shading.outline.color))
    assert mtoon["outlineWidthMode"] == "screenCoordinates" and mtoon["specVersion"] == "1.0"


def test_a_bone_budget_gathers_strands_into_fewer_chains(tmp_path, capsys):
    full, _ = _glb_arrays(_export(tmp_path, "long", "full.glb"))
    few, meshes = _glb_arrays(path := _export(tmp_path, "long", "few.glb", "--max-bones", "40"))
    joints = lambda doc: sum(len(s["joints"]) for s in doc["extensions"]["VRMC_springBone"]["springs"])  # noqa: E731
    assert joints(few) <= 40 < joints(full)
    np.testing.assert_allclose(_skinned(path, meshes["hair"]), meshes["hair"]["POSITION"], atol=1e-6)
    style = tmp_path / "long.json"
    for args, needle in ((["--out", str(tmp_path / "x.glb"), "--max-bones", "1"], "--max-bones 1"),
                         (["--out", str(tmp_path / "x.glb"), "--vrm", "0"], "--vrm 0"),
                         (["--out", str(tmp_path / "x.usda"), "--max-bones", "9"], "--max-bones 9")):
        capsys.readouterr()
        assert main(["export", str(style), *args]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and needle in err[0], err
    assert not (tmp_path / "x.glb").exists() and not (tmp_path / "x.usda").exists()


def test_vrm_1_and_0_avatars_hold_the_required_pieces_and_face_their_way(tmp_path):
    one, m1 = _glb_arrays(_export(tmp_path, "bob", "bob.vrm"))
    zero, m0 = _glb_arrays(_export(tmp_path, "bob", "bob0.vrm", "--vrm", "0"))
    w1, _ = _world(one)
    w0, _ = _world(zero)

    vrm = one["extensions"]["VRMC_vrm"]
    assert vrm["specVersion"] == "1.0" and "VRMC_vrm" in one["extensionsUsed"]
    meta = vrm["meta"]
    assert meta["name"] == "bob" and meta["authors"] and meta["licenseUrl"].startswith("https://vrm.dev/licenses/1.0")
    bones = {k: v["node"] for k, v in vrm["humanoid"]["humanBones"].items()}
    assert REQUIRED_1 <= set(bones)
    head = bones["head"]
    assert one["skins"][0]["skeleton"] == head
    # Standing: the head at a person's height, the feet near the floor, the left arm at +X.
    assert 1.3 < w1[head][1] < 1.6 and w1[bones["leftFoot"]][1] < 0.2 and w1[bones["leftHand"]][0] > 0.5

    old = zero["extensions"]["VRM"]
    assert zero["extensionsUsed"] == ["VRM"] and old["specVersion"] == "0.0"
    human = {b["bone"]: b["node"] for b in old["humanoid"]["humanBones"]}
    assert REQUIRED_0 <= set(human)
    for key in ("title", "version", "author", "allowedUserName", "violentUssageName", "sexualUssageName",
                "commercialUssageName", "licenseName"):
        assert key in old["meta"], key
    group, = old["secondaryAnimation"]["boneGroups"]
    springs = one["extensions"]["VRMC_springBone"]["springs"]
    assert len(group["bones"]) == len(springs) and "stiffiness" in group and group["colliderGroups"] == [0]
    (cg,) = old["secondaryAnimation"]["colliderGroups"]
    (collider,) = one["extensions"]["VRMC_springBone"]["colliders"]
    assert cg["node"] == human["head"] and cg["colliders"][0]["radius"] == collider["shape"]["sphere"]["radius"]
    assert {m["shader"] for m in old["materialProperties"]} == {"VRM/MToon"}
    assert len(old["materialProperties"]) == len(zero["materials"])

    # VRM 0.x faces -Z: the whole avatar is turned half a turn about Y.
    assert w0[human["leftHand"]][0] < -0.5
    np.testing.assert_allclose(m0["hair"]["POSITION"][:, [0, 2]], -m1["hair"]["POSITION"][:, [0, 2]], atol=1e-6)
    np.testing.assert_allclose(m0["hair"]["POSITION"][:, 1], m1["hair"]["POSITION"][:, 1], atol=1e-6)
    # VRM 1.0 keeps diffhair's (and glTF's) +Z front: the rendered ribbons, in metres, the
    # head's centre at 1.45 m.
    ribbons = hair_ribbons(template("bob"))["POSITION"]
    np.testing.assert_allclose(m1["hair"]["POSITION"], (ribbons - template("bob").head_center) * 0.09 + [0, 1.45, 0],
                               atol=1e-6)


def test_every_template_exports_files_the_khronos_validator_accepts(tmp_path):
    validate = validator()
    files = [(n, f"{n}.vrm", ()) for n in TEMPLATES] + [(n, f"{n}-0.vrm", ("--vrm", "0")) for n in TEMPLATES]
    files += [("long", "long.glb", ()), ("long", "long-40.glb", ("--max-bones", "40"))]  # a VRM 1.0 and 0.x of each
    for name, out, extra in files:
        issues = validate(_export(tmp_path, name, out, *extra))
        assert issues["numErrors"] == 0, (out, issues["messages"][:5])


def test_the_highlight_strips_are_baked_into_the_hair_s_emissive_texture(tmp_path):
    """MToon has no hair-highlight slot: the strips the renderer draws (merged points that a
    link joins; lone points are not drawn) are bands of an emissive atlas, one row block a strand,
    in the highlight's colour."""
    import io

    from PIL import Image

    from diffhair import build
    from diffhair.constants import max_groups
    from diffhair.model import particles
    from diffhair.render.highlight import link_groups, specular_groups

    path = _export(tmp_path, "long", "long.glb")
    doc, accessor = _glb_accessors(path)
    style = template("long")
    for material in doc["materials"][:2]:  # hair, hair_cross
        assert material["emissiveTexture"] == {"index": 0, "texCoord": 0}
        np.testing.assert_allclose(material["emissiveFactor"], _linear(style.shading.specular.color))
    view = doc["bufferViews"][doc["images"][0]["bufferView"]]
    data = path.read_bytes()
    json_length = int.from_bytes(data[12:16], "little")
    png = data[28 + json_length + view["byteOffset"]:28 + json_length + view["byteOffset"] + view["byteLength"]]
    atlas = np.asarray(Image.open(io.BytesIO(png)).convert("L")) > 127
    layout, hair, shading = build(style)
    rows = atlas.reshape(layout.n_strands, -1, atlas.shape[1])
    lit = np.flatnonzero(rows.any(axis=(1, 2)))
    groups = specular_groups(layout, particles(layout, hair), shading, 0.005, max_groups(layout.n_strands))
    length = np.asarray(link_groups(layout, groups, shading.link_distance).length)
    in_strips = np.unique(np.asarray(groups.strand)[np.asarray(groups.valid) & (length >= 2)])
    assert len(lit) > 0 and set(lit) == set(in_strips)
    assert 0.005 < atlas.mean() < 0.3  # bands, not whole strands
    # The ribbons' first UV set reads each strand's own rows.
    _, meshes = _glb_arrays(path)
    uv = meshes["hair"]["TEXCOORD_0"]
    strand_of_vertex = np.floor(uv[:, 1] * layout.n_strands).astype(int)
    np.testing.assert_array_equal(strand_of_vertex, np.repeat(np.asarray(layout.strand), 2))


def test_a_body_is_exported_as_capsules_and_the_springs_collide_with_it(tmp_path):
    """A style with a neck and shoulders: a body mesh on their surfaces (in metres, the head's
    radius 9 cm), capsule colliders in VRM 1.0 and a .glb, spheres within them in VRM 0.x, and
    the validator accepts all three."""
    from diffhair.body import bust, clearance

    style = template("long")
    caps = bust(style.head_center, style.head_radius)
    path = tmp_path / "bust.json"
    save_style(style.replace(body=tuple(map(tuple, caps))), path)
    validate = validator()
    files = {}
    for out, extra in (("bust.glb", ()), ("bust.vrm", ()), ("bust0.vrm", ("--vrm", "0"))):
        assert main(["export", str(path), "--out", str(tmp_path / out), *extra]) == 0
        issues = validate(tmp_path / out)
        assert issues["numErrors"] == 0, (out, issues["messages"][:5])
        files[out] = _glb_arrays(tmp_path / out)
    scale = 0.09 / style.head_radius
    for out in ("bust.glb", "bust.vrm"):
        doc, meshes = files[out]
        world, _ = _world(doc)
        head_centre = world[doc["extensions"]["VRMC_springBone"]["colliders"][0]["node"]] + \
            doc["extensions"]["VRMC_springBone"]["colliders"][0]["shape"]["sphere"]["offset"]
        metres = np.concatenate([(caps[:, 0:3] - style.head_center) * scale + head_centre,
                                 (caps[:, 3:6] - style.head_center) * scale + head_centre, caps[:, 6:7] * scale], axis=1)
        on = clearance(meshes["body"]["POSITION"].astype(np.float64), metres) - metres[:, 6]
        assert np.abs(on).min(axis=1).max() < 1e-6  # every vertex on a capsule's surface
        springs = doc["extensions"]["VRMC_springBone"]
        body = [c for c in springs["colliders"] if "capsule" in c["shape"]]
        assert len(body) == len(caps) and all(s["colliderGroups"] == [0, 1] for s in springs["springs"])
        for c, want in zip(body, metres):
            at = world[c["node"]]
            np.testing.assert_allclose([*(at + c["shape"]["capsule"]["offset"]), *(at + c["shape"]["capsule"]["tail"]),
                                        c["shape"]["capsule"]["radius"]], want, atol=1e-6)
    doc, _ = files["bust0.vrm"]
    head, body = doc["extensions"]["VRM"]["secondaryAnimation"]["colliderGroups"]
    assert doc["extensions"]["VRM"]["secondaryAnimation"]["boneGroups"][0]["colliderGroups"] == [0, 1]
    # Offsets in Unity's frame (z negated) of an avatar turned to face -Z: back to VRM 1.0's.
    centres = np.array([[-s["offset"]["x"], s["offset"]["y"], s["offset"]["z"]] for s in body["colliders"]])
    radii = np.array([s["radius"] for s in body["colliders"]])
    on_axis = clearance(centres, metres)  # metres: the VRM 1.0 file's capsules
    owner = np.argmin(on_axis, axis=1)
    assert on_axis.min(axis=1).max() < 1e-6 and np.allclose(radii, metres[owner, 6])
    for k, c in enumerate(metres):  # spheres at most a radius apart, from one end to the other
        along = np.sort((centres[owner == k] - c[0:3]) @ (c[3:6] - c[0:3])) / np.sum((c[3:6] - c[0:3]) ** 2)
        assert along[0] < 1e-6 and along[-1] > 1 - 1e-6
        assert np.diff(along).max() * np.linalg.norm(c[3:6] - c[0:3]) <= c[6] + 1e-9
