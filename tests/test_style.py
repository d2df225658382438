import copy
import json

import numpy as np
import pytest

from diffhair.errors import StyleError
from diffhair.style import load_style, save_style, style_from_dict, style_to_dict
from diffhair.templates import TEMPLATES, template


@pytest.mark.parametrize("name", list(TEMPLATES))
def test_round_trip(tmp_path, name):
    style = template(name)
    path = tmp_path / "s.json"
    save_style(style, path)
    text = path.read_text()
    assert json.loads(text)["format"] == "diffhair-style"
    loaded = load_style(path)
    assert len(loaded.strands) == len(style.strands)
    for a, b in zip(loaded.strands, style.strands):
        np.testing.assert_allclose(a.points, b.points, atol=1e-6)
        assert a.width == pytest.approx(b.width) and a.level == b.level
    save_style(loaded, tmp_path / "t.json")
    assert (tmp_path / "t.json").read_text() == text  # save -> load is the identity on files


def _base():
    return style_to_dict(template("bob"))


def _set(d, path, value):
    keys = path.split(".")
    for k in keys[:-1]:
        d = d[int(k)] if k.isdigit() else d[k]
    last = keys[-1]
    if value is _DELETE:
        del d[last]
    else:
        d[int(last) if last.isdigit() else last] = value


_DELETE = object()

CASES = [
    ("format", "style", "format: expected 'diffhair-style'"),
    ("version", 3, "version: this diffhair reads versions 1, 2, got 3"),
    ("head.body", {"a": [0, 0, 0]}, "head.body: expected a list of capsules, got an object"),
    ("head.body", [{"a": [0, -2, 0], "b": [0, -3, 0]}], "head.body[0].radius: missing"),
    ("head.body", [{"a": [0, -2, 0], "b": [0, -3], "radius": 0.3}], "head.body[0].b: expected a list of 3 numbers"),
    ("head.body", [{"a": [0, -2, 0], "b": [0, -3, 0], "radius": 0}], "head.body[0].radius: expected a number in"),
    ("head.body", [{"a": [0, -2, 0], "b": [0, -3, 0], "radius": 0.3}] * 7, "head.body: at most 6 capsules, got 7"),
    ("strands.3.points", [[0, 1, 1]], "strands[3].points: needs at least 2 points, got 1"),
    ("strands.0.points.1", [0, "a", 1], "strands[0].points[1][1]: expected a number, got the string 'a'"),
    ("strands.2.width", -1.0, "strands[2].width: expected a number in"),
    ("strands.2.width", _DELETE, "strands[2].width: missing"),
    ("strands.1.level", 5, "strands[1].level: expected an integer in [0, 2], got 5"),
    ("strands", [], "strands: needs at least 1 strand, got 0"),
    ("head", _DELETE, "head: missing"),
    ("head.radius", "big", "head.radius: expected a number, got the string 'big'"),
    ("shading.specular.weight", 1.5, "shading.specular.weight: expected a number in [0, 1], got 1.5"),
    ("shading.hair_tones.colors", [[0, 0, 0]], "shading.hair_tones.colors: needs 3 colours for 2 thresholds"),
    ("shading.hair_tones.thresholds", [0.5, 0.1], "shading.hair_tones.thresholds: must increase strictly"),
    ("shading.light_direction", [0, 0, 0], "shading.light_direction: must not be the zero vector"),
    ("shading.outline.color", [0, 0, 2], "shading.outline.color: colour channels must lie in [0, 1]"),
    ("model.particles", 3, "model.particles: needs at least 2 per strand"),
]


@pytest.mark.parametrize("path,value,message", CASES)
def test_validation_names_the_bad_field(path, value, message):
    d = copy.deepcopy(_base())
    _set(d, path, value)
    with pytest.raises(StyleError) as e:
        style_from_dict(d)
    assert message in str(e.value)


def test_rejects_nan_and_infinity(tmp_path):
    text = json.dumps(_base()).replace('"radius": 1.0', '"radius": NaN')
    (tmp_path / "n.json").write_text(text)
    with pytest.raises(StyleError, match="NaN is not allowed"):
        load_style(tmp_path / "n.json")


def test_rejects_non_utf8_and_non_json(tmp_path):
    (tmp_path / "b.json").write_bytes(b"\xff\xfe{}")
    with pytest.raises(StyleError, match="not UTF-8"):
        load_style(tmp_path / "b.json")
    (tmp_path / "c.json").write_text("{not json")
    with pytest.raises(StyleError, match="not valid JSON"):
        load_style(tmp_path / "c.json")


def test_schema_lists_the_required_fields():
    from pathlib import Path

    schema = json.loads((Path(__file__).parents[1] / "docs" / "style.schema.json").read_text())
    assert set(schema["required"]) == {"format", "version", "head", "strands"}
    d = _base()
    for key in schema["required"]:
        broken = copy.deepcopy(d)
        del broken[key]
        with pytest.raises(StyleError):
            style_from_dict(broken)
    strand_required = schema["properties"]["strands"]["items"]["required"]
    for key in strand_required:
        broken = copy.deepcopy(d)
        del broken["strands"][0][key]
        with pytest.raises(StyleError, match=f"strands\\[0\\].{key}: missing"):
            style_from_dict(broken)


def test_a_body_round_trips_and_a_version_1_file_is_a_style_without_one(tmp_path):
    from diffhair.body import bust

    style = template("long")
    with_body = style.replace(body=tuple(map(tuple, bust(style.head_center, style.head_radius))))
    save_style(with_body, tmp_path / "b.json")
    loaded = load_style(tmp_path / "b.json")
    assert json.loads((tmp_path / "b.json").read_text())["version"] == 2
    np.testing.assert_array_equal(np.array(loaded.body), np.array(with_body.body))
    old = style_to_dict(style)  # what diffhair wrote before the body: version 1, no head.body
    old["version"] = 1
    assert "body" not in old["head"]
    v1 = style_from_dict(old)
    assert v1.body == () and len(v1.strands) == len(style.strands)
    save_style(v1, tmp_path / "v1.json")  # written again as the current version, still without a body
    assert load_style(tmp_path / "v1.json").body == ()
