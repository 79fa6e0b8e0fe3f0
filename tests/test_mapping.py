"""Landmark mapping: built-in families, auto-detection, TOML mapping files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from kaihara_kf.errors import MappingError
from kaihara_kf.io import ReadOptions
from kaihara_kf.io.bvh import read
from kaihara_kf.io.mapping import (FAMILIES, choose, landmarks_for_asf, landmarks_for_bvh, load_mapping,
                                   normalise, resolve)
from kaihara_kf.model import LANDMARKS

REPO = Path(__file__).resolve().parent.parent
EXAMPLE = REPO / "examples" / "mapping.example.toml"


def _tree(spec):
    """(names, parents) from [(name, parent_name_or_None), ...]."""
    names = [n for n, _ in spec]
    parents = [-1 if p is None else names.index(p) for _, p in spec]
    return names, parents


def _mixamo():
    P = "mixamorig:"
    spec = [(P + "Hips", None)]
    for side in ("Left", "Right"):
        spec += [(P + f"{side}UpLeg", P + "Hips"), (P + f"{side}Leg", P + f"{side}UpLeg"),
                 (P + f"{side}Foot", P + f"{side}Leg"), (P + f"{side}ToeBase", P + f"{side}Foot"),
                 (P + f"{side}Toe_End", P + f"{side}ToeBase"), (P + f"{side}Toe_End_end", P + f"{side}Toe_End")]
    spec += [(P + "Spine", P + "Hips"), (P + "Spine1", P + "Spine"), (P + "Spine2", P + "Spine1"),
             (P + "Neck", P + "Spine2"), (P + "Head", P + "Neck"), (P + "HeadTop_End", P + "Head")]
    for side in ("Left", "Right"):
        spec += [(P + f"{side}Shoulder", P + "Spine2"), (P + f"{side}Arm", P + f"{side}Shoulder"),
                 (P + f"{side}ForeArm", P + f"{side}Arm"), (P + f"{side}Hand", P + f"{side}ForeArm")]
        for finger in ("Thumb", "Index", "Middle"):
            spec += [(P + f"{side}Hand{finger}1", P + f"{side}Hand"),
                     (P + f"{side}Hand{finger}2", P + f"{side}Hand{finger}1")]
    return _tree(spec)


def _named(names, found):
    return {lm: names[i] for lm, i in found.items()}


def test_normalise():
    assert normalise("mixamorig:LeftHand") == "lefthand"
    assert normalise("Left_Up-Leg.001") == "leftupleg001"
    assert normalise("Bip01 L Hand") == "bip01lhand"


def test_mixamo_is_detected_and_maps_points():
    names, parents = _mixamo()
    result = choose(names, parents)
    assert result.family == "mixamo"
    got = _named(names, result.landmarks)
    assert got["root"] == "mixamorig:Hips"
    assert got["lhand"] == "mixamorig:LeftHandMiddle1"  # end of the hand bone, not the wrist
    assert got["lfoot"] == "mixamorig:LeftToeBase"      # end of the foot bone, not the ankle
    assert got["ltoes"] == "mixamorig:LeftToe_End"
    assert got["head"] == "mixamorig:HeadTop_End"
    assert got["lclavicle"] == "mixamorig:LeftArm"
    assert got["thorax"] == "mixamorig:Neck" and got["thorax_start"] == "mixamorig:Spine2"
    assert got["lhipjoint"] == "mixamorig:LeftUpLeg"


def test_unprefixed_mixamo_names_match_loosely():
    names, parents = _mixamo()
    names = [n.split(":")[1].lower() for n in names]
    assert choose(names, parents).family == "mixamo"


def test_unknown_names_without_a_shape_say_what_is_missing():
    names, parents = _mixamo()
    names = [n.replace("RightHand", "RightPaw") for n in names]
    with pytest.raises(MappingError):
        choose(names, parents)  # no family matches...
    with pytest.raises(MappingError) as info:
        landmarks_for_bvh(names, parents, source="paw.bvh")  # ...and no rest pose to read the shape from
    msg = str(info.value)
    assert msg.startswith("paw.bvh: ") and "mapping file" in msg and "closest naming" not in msg
    assert info.value.option == "mapping"  # kept when the error is re-raised with the file's name


def test_a_tree_that_is_no_body_says_what_was_not_found_structurally():
    # A snake: one chain, no limb pairs.
    names = [f"s{i}" for i in range(8)]
    parents = [-1] + list(range(7))
    rest = np.array([[0.0, 0.0, i] for i in range(8)])
    with pytest.raises(MappingError) as info:
        landmarks_for_bvh(names, parents, rest, source="snake.bvh")
    msg = str(info.value)
    assert msg.startswith("snake.bvh: ") and "pair" in msg and info.value.option == "mapping"


def test_asf_landmarks(cmu_dir):
    from kaihara_kf.io.asfamc import read_asf

    for asf in ("01.asf", "16.asf", "49.asf"):
        sk = read_asf(cmu_dir / asf)
        found = landmarks_for_asf(sk.names, sk.parents).landmarks
        assert found == dict(sk.landmarks), asf  # the ASF reader's own choice agrees
        assert sk.names[found["thorax_start"]] == "upperback"


def test_thorax_start_skips_zero_length():
    names, parents = _tree([("Hips", None), ("Spine", "Hips"), ("Spine1", "Spine"), ("Neck", "Spine1")])
    rules = {"thorax": ("Neck",), "thorax_start": ("Neck/parent",)}
    rest = np.array([[0, 0, 0], [0, 1, 0], [0, 2, 0], [0, 2, 0]], float)  # Neck sits on Spine1
    found, missing = resolve(names, parents, rules, rest)
    assert _named(names, found) == {"thorax": "Neck", "thorax_start": "Spine"}
    assert set(missing) == set(LANDMARKS) - {"thorax", "thorax_start"}


def test_spec_suffixes():
    names, parents = _tree([("a", None), ("b", "a"), ("c", "b"), ("c_end", "c"), ("d", "b")])
    rules = {"root": ("a",), "head": ("c/end",), "lhand": ("b/next",), "rhand": ("a/tip",),
             "lfoot": ("d/parent",), "rfoot": ("zzz", "D")}
    found, _ = resolve(names, parents, rules)
    assert _named(names, found) == {"root": "a", "head": "c_end", "lhand": "c", "rhand": "c_end",
                                    "lfoot": "b", "rfoot": "d"}


def test_example_mapping_file_parses():
    m = load_mapping(EXAMPLE)
    assert m.family == "cmu-bvh" and m.unit == "cm" and m.up == "y"
    assert m.landmarks["lhand"][0] == "l_finger_mid1"


def test_example_mapping_applies_to_cmu_bvh(cmu_bvh_dir):
    # The example's own names are absent, so its fallbacks (CMU BVH names) apply.
    clip = read(cmu_bvh_dir / "02_01.bvh", None, ReadOptions(mapping=str(EXAMPLE), unit="cmu"))
    sk = clip.skeleton
    assert sk.names[sk.landmarks["lhand"]] == "LeftHandIndex1"
    assert sk.up == "y" and sk.length_to_metres == pytest.approx(0.0254 / 0.45)
    assert not any("look like" in w for w in clip.warnings)  # nothing was guessed


def test_mapping_unit_and_up_are_used_and_cli_wins(tmp_path, cmu_bvh_dir):
    toml = tmp_path / "m.toml"
    toml.write_text('family = "cmu-asf-joints"\nunit = "mm"\nup = "z"\n')
    sk = read(cmu_bvh_dir / "16_15.bvh", None, ReadOptions(mapping=str(toml))).skeleton
    assert sk.length_to_metres == 0.001 and sk.up == "z"
    sk = read(cmu_bvh_dir / "16_15.bvh", None, ReadOptions(mapping=str(toml), unit="cm", up="y")).skeleton
    assert sk.length_to_metres == 0.01 and sk.up == "y"


def test_user_landmark_overrides_family(tmp_path, cmu_bvh_dir):
    toml = tmp_path / "m.toml"
    toml.write_text('[landmarks]\nlhand = "LeftFingerBase"\n')
    sk = read(cmu_bvh_dir / "02_01.bvh", None, ReadOptions(mapping=str(toml))).skeleton
    assert sk.names[sk.landmarks["lhand"]] == "LeftFingerBase"
    assert sk.names[sk.landmarks["rhand"]] == "RightHandIndex1"


@pytest.mark.parametrize("text, line, message", [
    ('family = "cmu-bvh"\nbogus = 1\n', None, "unknown key(s) bogus"),
    ('family = "nope"\n', None, "family 'nope' unknown"),
    ('[landmarks]\nnose = "Head"\n', None, "'nose' is not a landmark"),
    ('[landmarks]\nhead = 3\n', None, "give a point name"),
    ('[landmarks]\nhead = []\n', None, "give a point name"),
    ('unit = "parsec"\nfamily = "cmu-bvh"\n', None, "unit = 'parsec'"),
    ('up = "x"\nfamily = "cmu-bvh"\n', None, "up = 'x'"),
    ('family = "cmu-bvh"\n[landmarks\nhead = "Head"\n', 2, "invalid TOML"),
    ('unit = "cm"\n', None, "neither 'family' nor a [landmarks] table"),
])
def test_bad_mapping_files(tmp_path, text, line, message):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(MappingError) as info:
        load_mapping(path)
    assert info.value.line == line
    assert message in str(info.value) and str(info.value).startswith("bad.toml")


def test_mapping_point_not_in_skeleton(tmp_path, cmu_bvh_dir):
    toml = tmp_path / "m.toml"
    toml.write_text('[landmarks]\nhead = "Kopf"\n')
    with pytest.raises(MappingError, match=r"m.toml: landmark 'head' = \['Kopf'\]: no such point"):
        read(cmu_bvh_dir / "02_01.bvh", None, ReadOptions(mapping=str(toml)))


def test_mapping_file_missing(tmp_path, cmu_bvh_dir):
    with pytest.raises(MappingError, match="cannot read mapping file"):
        read(cmu_bvh_dir / "02_01.bvh", None, ReadOptions(mapping=str(tmp_path / "none.toml")))


def test_families_cover_every_landmark():
    for key, (_, _, rules) in FAMILIES.items():
        assert set(rules) == set(LANDMARKS), key


def test_landmarks_for_bvh_without_user_is_choose():
    names, parents = _mixamo()
    assert landmarks_for_bvh(names, parents).landmarks == choose(names, parents).landmarks
