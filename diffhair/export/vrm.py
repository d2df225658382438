"""Where anime hair lives: VRM avatars (``diffhair export STYLE --out hair.vrm [--vrm 0|1]``) and
the VRM extensions of a plain .glb.

- ``VRMC_springBone`` (1.0): one spring per chain of the hair's rig (:mod:`.rig`), the head a
  sphere collider on the head bone;
- ``VRMC_materials_mtoon`` (1.0): the hair's toon ramp as MToon's lit and shade colours, its top
  threshold as the shading shift, the ink as MToon's screen-space outline;
- ``VRMC_vrm`` (1.0): meta and a minimal humanoid rig (hips to head, arms, legs: VRM's required
  bones) the hair's head bone belongs to; the avatar faces +Z, as glTF does;
- VRM 0.x (``extensions.VRM``): the same as secondaryAnimation, materialProperties (``VRM/MToon``),
  humanoid and meta, turned half a turn about Y (VRM 0.x avatars face -Z).

What MToon cannot show of the paper's passes is listed in docs/export.md.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..io import atomic_write_bytes
from ..style import Style
from .common import checked_out, lit_and_shade, srgb_to_linear
from .gltf import HEAD_BONE_DROP, Bone, Frame, Skinned, glb_bytes

#: Height of the head's centre above the floor in a VRM avatar, metres.
HEAD_HEIGHT_M = 1.45
#: MToon's outline width on screen (a share of the screen's height), about 2 px at 512.
OUTLINE_SCREEN = 0.004
#: MToon's toony factor: 1 is a hard step between the lit and the shade colour.
TOONY = 0.95

#: The minimal humanoid, facing +Z (its left is +X): (name, parent, position in metres). The
#: head bone is placed from the hair's head (HEAD_HEIGHT_M, HEAD_BONE_DROP); the rest is a
#: plain 1.6 m figure in a T pose, with no mesh.
_BODY = [("hips", None, (0.0, 0.95, 0.0)), ("spine", "hips", (0.0, 1.05, 0.0)),
         ("chest", "spine", (0.0, 1.2, 0.0)), ("neck", "chest", (0.0, 1.31, 0.0)), ("head", "neck", None),
         ("leftUpperArm", "chest", (0.18, 1.33, 0.0)), ("leftLowerArm", "leftUpperArm", (0.45, 1.33, 0.0)),
         ("leftHand", "leftLowerArm", (0.7, 1.33, 0.0)),
         ("rightUpperArm", "chest", (-0.18, 1.33, 0.0)), ("rightLowerArm", "rightUpperArm", (-0.45, 1.33, 0.0)),
         ("rightHand", "rightLowerArm", (-0.7, 1.33, 0.0)),
         ("leftUpperLeg", "hips", (0.09, 0.9, 0.0)), ("leftLowerLeg", "leftUpperLeg", (0.09, 0.5, 0.0)),
         ("leftFoot", "leftLowerLeg", (0.09, 0.08, 0.0)),
         ("rightUpperLeg", "hips", (-0.09, 0.9, 0.0)), ("rightLowerLeg", "rightUpperLeg", (-0.09, 0.5, 0.0)),
         ("rightFoot", "rightLowerLeg", (-0.09, 0.08, 0.0))]


def humanoid_skeleton(style: Style, frame: Frame) -> list[Bone]:
    names = [n for n, _, _ in _BODY]
    head = frame.point(np.asarray(style.head_center) - [0.0, HEAD_BONE_DROP * style.head_radius, 0.0])
    bones = []
    for name, parent, at in _BODY:
        position = head if at is None else frame.vector(at)  # the body's x turns with the frame
        bones.append(Bone(name, -1 if parent is None else names.index(parent), np.asarray(position, np.float64)))
    return bones


def _tones(model: Skinned, part: str = "hair") -> tuple[list[float], list[float], float]:
    """MToon's lit colour, shade colour and shading shift (N.L + shift = 0 at the ramp's top
    threshold) of the hair's or the skin's ramp (sRGB)."""
    sh = model.shading
    ramp = (sh.hair_thresholds, sh.hair_colors) if part == "hair" else (sh.skin_thresholds, sh.skin_colors)
    lit, shade, top = lit_and_shade(*ramp)
    return [*map(float, lit)], [*map(float, shade)], float(np.clip(-top, -1.0, 1.0))


def _mtoon_1(model: Skinned, part: str = "hair") -> dict:
    """Every factor written (the schema, its README and three-vrm disagree on several defaults);
    colours linear, as glTF's are. No rim light, matcap or UV animation: the paper has none."""
    _, shade, shift = _tones(model, part)
    linear = lambda c: [*map(float, srgb_to_linear(c))]  # noqa: E731
    return {"specVersion": "1.0", "transparentWithZWrite": False, "renderQueueOffsetNumber": 0,
            "shadeColorFactor": linear(shade), "shadingShiftFactor": shift, "shadingToonyFactor": TOONY,
            "giEqualizationFactor": 0.9, "matcapFactor": [0.0, 0.0, 0.0], "parametricRimColorFactor": [0.0, 0.0, 0.0],
            "rimLightingMixFactor": 0.0, "parametricRimFresnelPowerFactor": 1.0, "parametricRimLiftFactor": 0.0,
            "outlineWidthMode": "screenCoordinates", "outlineWidthFactor": OUTLINE_SCREEN,
            "outlineColorFactor": linear(model.shading.outline_color), "outlineLightingMixFactor": 0.0,
            "uvAnimationScrollXSpeedFactor": 0.0, "uvAnimationScrollYSpeedFactor": 0.0,
            "uvAnimationRotationSpeedFactor": 0.0}


def _springs_1(model: Skinned) -> dict:
    rig, frame = model.rig, model.frame
    colliders = [{"node": model.head_node, "shape": {"sphere": {
        "offset": [*map(float, model.head_centre)], "radius": float(rig.head_radius * frame.scale)}}}]
    groups = [{"name": "head", "colliders": [0]}]
    if model.body_node is not None:  # VRM 1.0 has capsule colliders: the body's, as they are
        colliders += [{"node": model.body_node, "shape": {"capsule": {
            "offset": [*map(float, c[0:3])], "tail": [*map(float, c[3:6])], "radius": float(c[6])}}} for c in model.body]
        groups.append({"name": "body", "colliders": list(range(1, len(colliders)))})
    springs = []
    for c, chain in enumerate(rig.chains):
        springs.append({"name": f"hair {c}", "colliderGroups": list(range(len(groups))), "joints": [
            {"node": int(model.joint_nodes[j]), "hitRadius": float(rig.hit_radius[j] * frame.scale),
             "stiffness": float(rig.stiffness[j]), "gravityPower": rig.gravity_power, "gravityDir": [0.0, -1.0, 0.0],
             "dragForce": rig.drag} for j in chain]})
    return {"specVersion": "1.0", "colliders": colliders, "colliderGroups": groups, "springs": springs}


def add_hair_extensions(model: Skinned, extensions: dict, used: list[str]) -> tuple[dict, list[str]]:
    """Spring bones and MToon on the hair (VRM 1.0's extensions, which a plain .glb carries too)."""
    for material in model.materials:  # hair, hair_cross (no outline), skin (the head)
        mtoon = _mtoon_1(model, "skin" if material["name"] == "skin" else "hair")
        if material["name"] == "hair_cross":
            mtoon.update(outlineWidthMode="none", outlineWidthFactor=0.0)
        material.setdefault("extensions", {})["VRMC_materials_mtoon"] = mtoon
    return {**extensions, "VRMC_springBone": _springs_1(model)}, [*used, "VRMC_springBone", "VRMC_materials_mtoon"]


def _meta_1(style: Style) -> dict:
    # The most restrictive licence terms: the user states their own before sharing the avatar.
    return {"name": style.name, "version": "1", "authors": ["diffhair"],
            "licenseUrl": "https://vrm.dev/licenses/1.0/", "avatarPermission": "onlyAuthor",
            "allowExcessivelyViolentUsage": False, "allowExcessivelySexualUsage": False,
            "commercialUsage": "personalNonProfit", "allowPoliticalOrReligiousUsage": False,
            "allowAntisocialOrHateUsage": False, "creditNotation": "required", "allowRedistribution": False,
            "modification": "prohibited"}


def _vrm_1(model: Skinned, skeleton: list[Bone]) -> dict:
    return {"specVersion": "1.0", "meta": _meta_1(model.style),
            "humanoid": {"humanBones": {b.name: {"node": int(n)} for b, n in zip(skeleton, model.bone_nodes)}}}


def _vec(v, unity: bool = False) -> dict:
    """A 0.x vector object; ``unity``: an offset, which 0.x readers take in Unity's frame (z negated)."""
    return {"x": float(v[0]), "y": float(v[1]), "z": float(-v[2] if unity else v[2])}


def _collider_groups_0(model: Skinned) -> list[dict]:
    """VRM 0.x's colliders are spheres: the head's, and each body capsule as spheres of its
    radius along its axis, at most a radius apart (their union stays within the capsule and
    leaves dips shallower than 14 % of the radius between them)."""
    rig, frame = model.rig, model.frame
    groups = [{"node": model.head_node, "colliders": [{"offset": _vec(model.head_centre, unity=True),
                                                        "radius": float(rig.head_radius * frame.scale)}]}]
    if model.body_node is not None:
        spheres = []
        for c in model.body:
            a, b, r = c[0:3], c[3:6], float(c[6])
            n = int(np.ceil(np.linalg.norm(b - a) / r)) + 1
            spheres += [{"offset": _vec(a + (b - a) * s, unity=True), "radius": r} for s in np.linspace(0.0, 1.0, n)]
        groups.append({"node": model.body_node, "colliders": spheres})
    return groups


def _vrm_0(model: Skinned, skeleton: list[Bone]) -> dict:
    rig, frame = model.rig, model.frame
    lit, shade, shift = _tones(model)
    # 0.x gives one set of spring parameters to a group of chains: the hair is one group, with
    # the mean stiffness and hit radius of its joints.
    group = {"comment": "hair", "stiffiness": float(rig.stiffness.mean()), "gravityPower": rig.gravity_power,
             "gravityDir": _vec((0.0, -1.0, 0.0)), "dragForce": rig.drag, "center": -1,
             "hitRadius": float(rig.hit_radius.mean() * frame.scale),
             "bones": [int(model.joint_nodes[chain[0]]) for chain in rig.chains],
             "colliderGroups": [0, 1] if model.body_node is not None else [0]}
    ink = [*map(float, model.shading.outline_color), 1.0]
    hair_material = {
        "name": "hair", "shader": "VRM/MToon", "renderQueue": 2000,
        "floatProperties": {"_Cutoff": 0.5, "_BumpScale": 1.0, "_ReceiveShadowRate": 1.0, "_ShadingGradeRate": 1.0,
                            "_ShadeShift": shift, "_ShadeToony": TOONY, "_LightColorAttenuation": 0.0,
                            "_IndirectLightIntensity": 0.1, "_RimLightingMix": 0.0, "_RimFresnelPower": 1.0,
                            "_RimLift": 0.0, "_OutlineWidth": 100.0 * OUTLINE_SCREEN, "_OutlineScaledMaxDistance": 1.0,
                            "_OutlineLightingMix": 0.0, "_OutlineWidthMode": 2.0, "_OutlineColorMode": 0.0,
                            "_BlendMode": 0.0, "_CullMode": 0.0, "_OutlineCullMode": 1.0, "_SrcBlend": 1.0,
                            "_DstBlend": 0.0, "_ZWrite": 1.0, "_MToonVersion": 38.0, "_DebugMode": 0.0},
        "vectorProperties": {"_Color": [*lit, 1.0], "_ShadeColor": [*shade, 1.0], "_EmissionColor": [0.0, 0.0, 0.0, 1.0],
                             "_OutlineColor": ink, "_RimColor": [0.0, 0.0, 0.0, 1.0], "_MainTex": [0.0, 0.0, 1.0, 1.0]},
        "textureProperties": {}, "keywordMap": {}, "tagMap": {"RenderType": "Opaque"}}
    cross_material = {**hair_material, "name": "hair_cross",
                      "floatProperties": {**hair_material["floatProperties"], "_OutlineWidthMode": 0.0}}
    skin_lit, skin_shade, skin_shift = _tones(model, "skin")
    skin_material = {**hair_material, "name": "skin",
                     "floatProperties": {**hair_material["floatProperties"], "_CullMode": 2.0, "_ShadeShift": skin_shift},
                     "vectorProperties": {**hair_material["vectorProperties"], "_Color": [*skin_lit, 1.0],
                                          "_ShadeColor": [*skin_shade, 1.0]}}
    by_name = {"hair": hair_material, "hair_cross": cross_material, "skin": skin_material}
    return {
        "exporterVersion": "diffhair", "specVersion": "0.0",
        "meta": {"title": model.style.name, "version": "1", "author": "diffhair", "contactInformation": "",
                 "reference": "", "allowedUserName": "OnlyAuthor", "violentUssageName": "Disallow",
                 "sexualUssageName": "Disallow", "commercialUssageName": "Disallow", "otherPermissionUrl": "",
                 "licenseName": "Redistribution_Prohibited", "otherLicenseUrl": ""},
        "humanoid": {"humanBones": [{"bone": b.name, "node": int(n), "useDefaultValues": True}
                                    for b, n in zip(skeleton, model.bone_nodes)],
                     "armStretch": 0.05, "legStretch": 0.05, "upperArmTwist": 0.5, "lowerArmTwist": 0.5,
                     "upperLegTwist": 0.5, "lowerLegTwist": 0.5, "feetSpacing": 0.0, "hasTranslationDoF": False},
        "firstPerson": {"firstPersonBone": model.head_node, "firstPersonBoneOffset": _vec((0.0, 0.06, 0.0), unity=True),
                        "meshAnnotations": [], "lookAtTypeName": "Bone"},
        "blendShapeMaster": {"blendShapeGroups": []},
        "secondaryAnimation": {"boneGroups": [group], "colliderGroups": _collider_groups_0(model)},
        "materialProperties": [by_name[m["name"]] for m in model.materials]}


def export_vrm(style: Style, out: str | Path, version: int = 1, max_bones: int | None = None) -> dict:
    """Write ``style`` as a VRM avatar (.vrm, atomically): the hair skinned with spring bones on a
    minimal humanoid, VRM 1.0 or 0.x."""
    out = checked_out(out, (".vrm",))
    frame = Frame.metres(style, origin=(0.0, HEAD_HEIGHT_M, 0.0), turn=version == 0)
    skeleton = humanoid_skeleton(style, frame)
    model = Skinned(style, frame, skeleton, max_bones)
    if version == 1:
        extensions, used = add_hair_extensions(model, {"VRMC_vrm": _vrm_1(model, skeleton)}, ["VRMC_vrm"])
    else:
        extensions, used = {"VRM": _vrm_0(model, skeleton)}, ["VRM"]
    gltf, binary = model.document(extensions, used)
    atomic_write_bytes(out, glb_bytes(gltf, binary))
    return {"vertices": model.n_vertices, "triangles": model.n_triangles, "joints": len(model.rig.positions),
            "bytes": out.stat().st_size}
