"""Real-world rigs: landmarks from the skeleton's shape, body mask, calibration frames, inspect.

The external files (../shared/data/external, see its SOURCES.md) must read with no
flags as an upright person; the synthetic tests take real hierarchies, strip their
names, mirror or turn them, and check the resolver still finds the same points.
"""

from __future__ import annotations

import json
import re
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from conftest import run_cli
from kaihara_kf.calibration import detect_calibration_frames
from kaihara_kf.errors import MappingError
from kaihara_kf.io import ReadOptions, read_motion
from kaihara_kf.io import bvh as bvh_io
from kaihara_kf.io.asfamc import read_asf
from kaihara_kf.io.mapping import landmarks_for_bvh
from kaihara_kf.io.rig import body_mask, resolve_rig, side_of_names
from kaihara_kf.kinematics import forward_kinematics
from kaihara_kf.model import LANDMARKS
from kaihara_kf.pipeline import analyze, keyframes_report

REPO = Path(__file__).resolve().parent.parent

EXTERNAL_MOTIONS = (
    "bandai-namco/dataset-1_kick_normal_001.bvh",
    "biovision/example.bvh",
    "makehuman-mocapnet/push.bvh",
    "vicon-mocapbank/test_mocapbank.bvh",
    "hdm05/HDM_bd_hopBothLegs1hops_001_120.amc",
    "hdm05/HDM_mm_squat1Reps_037_120.amc",
    "xia-cmu/example.bvh",
    "cmu-fairmotion/pfnn_hierarchy.bvh",
    "mixamo/samba_dancing.bvh",
    "bvh-toolbox/walk01.bvh",
)


@pytest.fixture(scope="session")
def external_dir() -> Path:
    from conftest import SHARED, _require  # the shared-data rule: skip locally, fail in CI

    return _require(SHARED / "data" / "external")


def _parsed(path):
    parsed, _ = bvh_io.parse(Path(path).read_bytes(), str(path))
    rest = bvh_io.rest_positions(parsed.parents, parsed.offsets)
    frames = np.unique(np.linspace(0, parsed.values.shape[0] - 1, 32).astype(np.int64))
    offsets = parsed.offsets.copy()
    for p, chans in enumerate(parsed.channels):
        for ch in chans:
            if ch[0] == "t":
                offsets[p, "xyz".index(ch[1])] = 0.0
    return parsed, rest, bvh_io._sample_positions(parsed, offsets, frames)


def _anonymous(n):
    return [f"j{i}" for i in range(n)]


def _named(names, landmarks):
    return {k: names[v] for k, v in landmarks.items()}


# --- every external file, no flags --------------------------------------------------

@pytest.mark.parametrize("rel", EXTERNAL_MOTIONS)
def test_external_file_reads_as_an_upright_person(external_dir, rel):
    clip = read_motion(external_dir / rel)  # no --skeleton, --unit, --up, --mapping
    assert not any("no length unit" in w or "m tall in" in w for w in clip.warnings), clip.warnings
    poses = forward_kinematics(clip)
    lm, pos, body = poses.landmarks, poses.positions, poses.body
    assert set(lm) == set(LANDMARKS) and body is not None and body[list(lm.values())].all()
    # Plausible height: the body's vertical extent when it is most stretched (95th percentile).
    extent = pos[:, body, 1].max(axis=1) - pos[:, body, 1].min(axis=1)
    assert 1.3 <= np.percentile(extent, 95) <= 2.1, np.percentile(extent, 95)
    # Head above hips above the lower foot, in (almost) every frame.
    y = {k: pos[:, lm[k], 1] for k in lm}
    upright = (y["head"] > y["root"]) & (y["root"] > np.minimum(y["lfoot"], y["rfoot"]))
    assert upright.mean() >= 0.95
    # Left/right against a facing that does not depend on the labels: where the feet point.
    ankles = [int(poses.parents[lm[s + "foot"]]) for s in "lr"]
    rest_foot = [clip.skeleton.offsets[lm[s + "toes"]] for s in "lr"]
    if all(np.hypot(v[0], v[2]) >= 0.5 * np.linalg.norm(v) for v in rest_foot if np.linalg.norm(v) > 0):
        fwd = sum((pos[:, lm[s + "toes"]] - pos[:, a]).mean(axis=0) for s, a in zip("lr", ankles))
        fwd[1] = 0.0
        left = np.cross([0.0, 1.0, 0.0], fwd / np.linalg.norm(fwd))
        assert np.mean((pos[:, lm["lhipjoint"]] - pos[:, lm["rhipjoint"]]) @ left > 0) >= 0.8
        assert np.mean((pos[:, lm["lhand"]] - pos[:, lm["rhand"]]) @ left > 0) >= 0.6
    # ...and keyframes come out.
    analysis = analyze(clip)
    sel = analysis.selection
    assert sel.count >= 1 and 0 <= sel.keyframes.min() and sel.keyframes.max() < clip.n_frames


def test_floor_level_root_is_not_body_and_not_in_the_height(external_dir):
    clip = read_motion(external_dir / "bandai-namco" / "dataset-1_kick_normal_001.bvh")
    sk = clip.skeleton
    assert sk.names[sk.landmarks["root"]] == "Hips"
    assert not sk.body[sk.names.index("joint_Root")] and sk.body.sum() == sk.n_points - 1
    assert not any("check the unit" in w for w in clip.warnings)  # no "4.57 m tall"


def test_named_rig_without_toes_says_so(external_dir):
    clip = read_motion(external_dir / "bvh-toolbox" / "walk01.bvh")  # CMU BVH names, no toe joints
    sk = clip.skeleton
    assert sk.landmarks["ltoes"] == sk.landmarks["lfoot"] and sk.names[sk.landmarks["lfoot"]] == "LeftFoot_end"
    assert any("left leg: no toe joint: ltoes = lfoot" in w for w in clip.warnings)


def test_face_and_finger_joints_are_not_body(external_dir):
    sk = read_motion(external_dir / "makehuman-mocapnet" / "push.bvh").skeleton
    off = {n for n, b in zip(sk.names, sk.body) if not b}
    assert {"jaw", "eye.l", "eye.r", "tongue00", "finger1-3.l"} <= off
    assert not off & {"hip", "chest", "neck", "head", "lshoulder", "lelbow", "lhand", "lknee", "lfoot"}
    mixamo = read_motion(external_dir / "mixamo" / "samba_dancing.bvh").skeleton
    drawn = {n for n, b in zip(mixamo.names, mixamo.body) if b}
    assert "Beta:LeftHandMiddle1" in drawn and "Beta:LeftHandThumb2" not in drawn


# --- the resolver beyond these files ------------------------------------------------

@pytest.mark.parametrize("source", ["cmu-bvh/02_01.bvh", "cmu-bvh/05_06.bvh",
                                    "external/mixamo/samba_dancing.bvh",
                                    "external/bandai-namco/dataset-1_kick_normal_001.bvh",
                                    "external/makehuman-mocapnet/push.bvh"])
def test_meaningless_names_give_the_same_landmarks(external_dir, source):
    path = external_dir.parent / source
    parsed, rest, sample = _parsed(path)
    named = landmarks_for_bvh(parsed.names, parsed.parents, rest, poses=sample).landmarks
    anonymous = resolve_rig(_anonymous(len(parsed.names)), parsed.parents, rest, sample)
    assert anonymous.landmarks == named
    assert anonymous.sides == "geometry"  # no names to go by: the pose decided left and right


def test_meaningless_asf_names_give_the_same_points(external_dir):
    cmu = external_dir.parent / "cmu"
    for asf in ("02.asf", "16.asf", "49.asf"):
        sk = read_asf(cmu / asf)
        rest = np.zeros((sk.n_points, 3))
        rest[0] = sk.root_offset
        for i in range(1, sk.n_points):
            rest[i] = rest[sk.parents[i]] + sk.offsets[i]
        got = resolve_rig(_anonymous(sk.n_points), sk.parents, rest).landmarks
        same = {k for k in LANDMARKS if got[k] == sk.landmarks[k]}
        assert same >= set(LANDMARKS) - {"lhand", "rhand"}, asf
        # The hand: knuckles (end of lwrist) against CMU's end of lhand, a finger joint further.
        for k in ("lhand", "rhand"):
            assert np.linalg.norm(rest[got[k]] - rest[sk.landmarks[k]]) * sk.length_to_metres < 0.05


def _swap_sides(landmarks):
    def other(k):
        return k if k == "root" or k[0] not in "lr" else {"l": "r", "r": "l"}[k[0]] + k[1:]
    return {other(k): v for k, v in landmarks.items()}


def test_mirrored_skeleton_swaps_left_and_right(external_dir):
    parsed, rest, sample = _parsed(external_dir.parent / "cmu-bvh" / "02_01.bvh")
    names = _anonymous(len(parsed.names))
    flip = np.array([-1.0, 1.0, 1.0])
    plain = resolve_rig(names, parsed.parents, rest, sample).landmarks
    mirrored = resolve_rig(names, parsed.parents, rest * flip, sample * flip).landmarks
    assert mirrored == _swap_sides(plain) and mirrored != plain


def test_turned_skeleton_gives_the_same_landmarks(external_dir):
    # Z-up, and turned about the vertical: the resolver reads shape, not axes.
    parsed, rest, sample = _parsed(external_dir.parent / "cmu-bvh" / "02_01.bvh")
    a = np.radians(37.0)
    turn = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    z_up = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])
    m = z_up @ turn
    names = _anonymous(len(parsed.names))
    assert (resolve_rig(names, parsed.parents, rest @ m.T, sample @ m.T).landmarks
            == resolve_rig(names, parsed.parents, rest, sample).landmarks)


def _drop(names, parents, rest, drop):
    keep = [i for i in range(len(names)) if names[i] not in drop]
    new = {old: k for k, old in enumerate(keep)}
    return ([names[i] for i in keep], np.array([new.get(int(parents[i]), -1) for i in keep]), rest[keep])


def test_rig_without_head_or_toes_gets_stand_ins_with_a_note(external_dir):
    parsed, rest, _ = _parsed(external_dir.parent / "cmu-bvh" / "02_01.bvh")
    cut = {"Head", "Head_end", "LeftToeBase", "LeftToeBase_end", "RightToeBase", "RightToeBase_end"}
    names, parents, rest = _drop(list(parsed.names), parsed.parents, rest, cut)
    rig = resolve_rig(names, parents, rest)
    got = _named(names, rig.landmarks)
    assert got["head"] == "Neck1" and any("no head joint" in n for n in rig.notes)
    # The foot chain now ends at the ankle: foot and toes stand in there.
    assert got["lfoot"] == got["ltoes"] == "LeftFoot" and any("no foot bone" in n for n in rig.notes)
    assert got["lhand"] == "LeftHandIndex1" and got["root"] == "Hips"


def _kinect_v2():
    """A Kinect v2 body (25 joints, metres, A-pose, facing +z) as (names, parents, rest)."""
    spec = [("SpineBase", None, (0, 0.95, 0)), ("SpineMid", "SpineBase", (0, 0.28, 0)),
            ("SpineShoulder", "SpineMid", (0, 0.22, 0)), ("Neck", "SpineShoulder", (0, 0.06, 0)),
            ("Head", "Neck", (0, 0.14, 0.02))]
    for side, x in (("Left", 1.0), ("Right", -1.0)):
        spec += [(f"Shoulder{side}", "SpineShoulder", (0.17 * x, -0.02, 0)),
                 (f"Elbow{side}", f"Shoulder{side}", (0.12 * x, -0.24, 0)),
                 (f"Wrist{side}", f"Elbow{side}", (0.1 * x, -0.21, 0.02)),
                 (f"Hand{side}", f"Wrist{side}", (0.02 * x, -0.07, 0.01)),
                 (f"HandTip{side}", f"Hand{side}", (0.02 * x, -0.07, 0.0)),
                 (f"Thumb{side}", f"Wrist{side}", (0.0, -0.05, 0.04)),
                 (f"Hip{side}", "SpineBase", (0.08 * x, -0.05, 0)),
                 (f"Knee{side}", f"Hip{side}", (0.01 * x, -0.42, 0.01)),
                 (f"Ankle{side}", f"Knee{side}", (0.0, -0.40, -0.02)),
                 (f"Foot{side}", f"Ankle{side}", (0.0, -0.06, 0.12))]
    names = [n for n, _, _ in spec]
    parents = np.array([-1 if p is None else names.index(p) for _, p, _ in spec])
    rest = np.zeros((len(spec), 3))
    for i, (_, _, off) in enumerate(spec):
        rest[i] = (rest[parents[i]] if parents[i] >= 0 else 0) + np.array(off, dtype=float)
    return names, parents, rest


def test_kinect_v2_body_by_shape_with_and_without_names():
    names, parents, rest = _kinect_v2()
    rig = resolve_rig(names, parents, rest)
    got = _named(names, rig.landmarks)
    assert got == {"root": "SpineBase", "head": "Head", "lhand": "HandLeft", "rhand": "HandRight",
                   "lfoot": "FootLeft", "rfoot": "FootRight", "ltoes": "FootLeft", "rtoes": "FootRight",
                   "lclavicle": "ShoulderLeft", "rclavicle": "ShoulderRight", "thorax": "SpineShoulder",
                   "thorax_start": "SpineMid", "lhipjoint": "HipLeft", "rhipjoint": "HipRight"}
    assert rig.sides == "names" and not rig.body[names.index("ThumbLeft")]
    assert not rig.body[names.index("HandTipLeft")]  # past lhand: a finger tip
    anonymous = resolve_rig(_anonymous(len(names)), parents, rest)
    assert anonymous.landmarks == rig.landmarks and anonymous.sides == "geometry"


_SMALL = 0.04  # metres: twist bones, props, face and finger stubs


@st.composite
def _small_branches(draw):
    """Extra points as (parent index, offset) hung anywhere but the head of :func:`_kinect_v2`.

    Extras may hang on extras (multi-joint stubs), but each whole branch stays within
    ``_SMALL`` of the skeleton point it hangs on: a chain of twelve 4 cm bones (48 cm)
    is no "small branch" but a limb or, along the hand, a finger longer than the
    fingers, which the hand landmark then rightly follows.
    """
    names, parents, _ = _kinect_v2()
    inner = [i for i in range(len(names)) if i in parents and names[i] != "Head"]
    used = {}  # extra point -> its distance from the skeleton point its branch hangs on
    out = []
    for _ in range(draw(st.integers(1, 12))):
        room = [i for i, u in used.items() if u < 0.9 * _SMALL]
        at = draw(st.sampled_from(inner + room))
        step = np.array([draw(st.floats(-1, 1)) for _ in range(3)])
        step = step / max(np.linalg.norm(step), 1e-9) * (_SMALL - used.get(at, 0.0)) * draw(st.floats(0.1, 1.0))
        used[len(names) + len(out)] = used.get(at, 0.0) + float(np.linalg.norm(step))
        out.append((at, tuple(step)))
    return out


# Found by hypothesis (seed 3): a 12 cm prop chain (three 4 cm bones, pointing forward)
# at HandLeft outreached HandTip, and lhand, the point halfway along the longest path
# past the wrist, moved onto the prop. The hand chain now follows the forearm's direction.
_PROP_IN_HAND = [(0, (0.0, 0.0, 0.0)), (8, (0.0, 0.0, 0.04)), (0, (0.0, 0.0, 0.0)),
                 (26, (0.0, 0.0, 0.04)), (0, (0.0, 0.0, 0.0)), (28, (0.0, 0.0, 0.04))]


@settings(derandomize=True, database=None, deadline=None, max_examples=60)
@given(extras=_small_branches())
@example(extras=_PROP_IN_HAND)
@example(extras=[(8, (0.0, 0.0, 0.04)), (25, (0.0, 0.0, 0.04)), (26, (0.0, 0.0, 0.04))])
def test_extra_small_branches_do_not_move_the_landmarks(extras):
    names, parents, rest = _kinect_v2()
    want = _named(names, resolve_rig(names, parents, rest).landmarks)
    names, parents, rest = list(names), list(parents), list(rest)
    for k, (at, step) in enumerate(extras):
        names.append(f"extra{k}")
        parents.append(at)
        rest.append(rest[at] + np.array(step))
    rig = resolve_rig(names, np.array(parents), np.array(rest))
    assert _named(names, rig.landmarks) == want
    assert not any(rig.body[i] for i, n in enumerate(names) if n.startswith("extra"))


def test_side_tokens_of_many_conventions():
    pairs = [("LeftUpLeg", "RightUpLeg"), ("UpperLeg_L", "UpperLeg_R"), ("lShldr", "rShldr"),
             ("upperarm01.L", "upperarm01.R"), ("HipLeft", "HipRight"), ("lbuttock", "rbuttock"),
             ("Bip01 L Thigh", "Bip01 R Thigh"), ("l_hip", "r_hip"), ("mixamorig:LeftArm", "mixamorig:RightArm"),
             ("LHipJoint", "RHipJoint"), ("thigh.l", "thigh.r")]
    for a, b in pairs:
        assert side_of_names([a], [b]) == 1, (a, b)
        assert side_of_names([b], [a]) == -1, (b, a)
    assert side_of_names(["LeftCollar"], ["RCollar"]) == 1  # no common stem: tokens decide
    assert side_of_names(["arm_a"], ["arm_b"]) == 0


def test_not_a_body_is_a_mapping_error_saying_what_was_not_found():
    names, parents = ["a", "b", "c", "d", "e"], [-1, 0, 1, 2, 3]
    rest = np.array([[0.0, i, 0.0] for i in range(5)])
    with pytest.raises(MappingError, match="pair of legs"):
        resolve_rig(names, parents, rest)


@settings(derandomize=True, database=None, deadline=None, max_examples=150,
          suppress_health_check=[HealthCheck.too_slow])
@given(st.data())
def test_any_tree_gives_landmarks_or_a_mapping_error(data):
    n = data.draw(st.integers(1, 40))
    parents = [-1] + [data.draw(st.integers(0, i - 1)) for i in range(1, n)]
    coords = st.floats(-2.0, 2.0, allow_nan=False, allow_infinity=False)
    offsets = np.array([[data.draw(coords) for _ in range(3)] for _ in range(n)])
    rest = np.zeros((n, 3))
    for i in range(1, n):
        rest[i] = rest[parents[i]] + offsets[i]
    try:
        rig = resolve_rig(_anonymous(n), parents, rest)
    except MappingError as exc:
        assert exc.option == "mapping" and "mapping file" in str(exc) and "\n" not in str(exc)
        return
    assert set(rig.landmarks) == set(LANDMARKS) and all(0 <= v < n for v in rig.landmarks.values())
    assert rig.body.shape == (n,) and rig.body[list(rig.landmarks.values())].all()


def test_body_mask_is_the_paths_from_the_root_to_the_landmarks():
    parents = np.array([-1, 0, 1, 2, 1, 4])  # floor, hips, spine, head, leg, toe
    lm = {"root": 1, "head": 3, "ltoes": 5}
    assert body_mask(parents, lm).tolist() == [False, True, True, True, True, True]


# --- units and height ---------------------------------------------------------------

def test_decimetre_file_reads_as_decimetres(tmp_path, external_dir):
    # push.bvh rewritten in dm: OFFSETs and the root's translation columns / 10.
    text = (external_dir / "makehuman-mocapnet" / "push.bvh").read_text(encoding="latin-1")
    head, motion = text.split("MOTION", 1)
    head = re.sub(r"OFFSET\s+(\S+)\s+(\S+)\s+(\S+)",
                  lambda m: "OFFSET " + " ".join(f"{float(v) / 10:.6f}" for v in m.groups()), head)
    lines = motion.strip("\n").split("\n")
    rows = [" ".join([f"{float(v) / 10:.6f}" for v in r.split()[:3]] + r.split()[3:]) for r in lines[2:]]
    path = tmp_path / "push_dm.bvh"
    path.write_text(head + "MOTION\n" + "\n".join(lines[:2] + rows) + "\n")
    clip = read_motion(path)
    assert clip.skeleton.length_to_metres == pytest.approx(0.1)
    assert any("decimetres" in w for w in clip.warnings)
    cm = read_motion(external_dir / "makehuman-mocapnet" / "push.bvh")
    np.testing.assert_allclose(forward_kinematics(clip).positions, forward_kinematics(cm).positions, atol=1e-4)


def test_guess_unit_knows_decimetres():
    assert bvh_io.guess_unit(17.0) == ("dm", 0.1)
    assert bvh_io.guess_unit(170.0)[0] == "cm" and bvh_io.guess_unit(1.7)[0] == "m"
    assert bvh_io.guess_unit(30.0)[0] == "cmu"  # CMU's own conversions (1/0.45 inch)


def test_partial_mapping_over_an_unknown_naming_is_filled_from_the_shape(tmp_path, external_dir):
    toml = tmp_path / "head.toml"
    toml.write_text('[landmarks]\nhead = "Head"\n')
    path = external_dir / "bandai-namco" / "dataset-1_kick_normal_001.bvh"
    plain = read_motion(path).skeleton
    mapped = read_motion(path, None, ReadOptions(mapping=str(toml))).skeleton
    assert mapped.names[mapped.landmarks["head"]] == "Head"
    assert {k: v for k, v in mapped.landmarks.items() if k != "head"} == \
        {k: v for k, v in plain.landmarks.items() if k != "head"}


# --- ASF through the mapping path ---------------------------------------------------

def test_mapping_file_applies_to_asf(tmp_path, external_dir):
    toml = tmp_path / "hdm.toml"
    toml.write_text('[landmarks]\nhead = "upperneck"\n')
    amc = external_dir / "hdm05" / "HDM_mm_squat1Reps_037_120.amc"
    asf = external_dir / "hdm05" / "HDM_mm.asf"
    plain = read_motion(amc, asf).skeleton
    mapped = read_motion(amc, asf, ReadOptions(mapping=str(toml))).skeleton
    assert plain.names[plain.landmarks["head"]] == "head"
    assert mapped.names[mapped.landmarks["head"]] == "upperneck"
    assert {k: v for k, v in mapped.landmarks.items() if k != "head"} == \
        {k: v for k, v in plain.landmarks.items() if k != "head"}
    bad = tmp_path / "bad.toml"
    bad.write_text('[landmarks]\nhead = "kopf"\n')
    with pytest.raises(MappingError, match="kopf"):
        read_motion(amc, asf, ReadOptions(mapping=str(bad)))


# --- calibration frames -------------------------------------------------------------

def test_t_pose_first_frame_is_a_calibration_frame(external_dir):
    clip = read_motion(external_dir / "xia-cmu" / "example.bvh")
    analysis = analyze(clip)
    report = keyframes_report(analysis)
    assert analysis.calibration_frames == 1 and report["calibration_frames"] == 1
    assert any("frame 0 is a calibration pose" in w for w in report["warnings"])
    assert 0 not in report["keyframes"]  # selection's ignore mask leaves it out


@pytest.mark.parametrize("rel", ["cmu/02_01.amc", "cmu-bvh/02_01.bvh", "external/makehuman-mocapnet/push.bvh",
                                 "external/cmu-fairmotion/pfnn_hierarchy.bvh", "external/mixamo/samba_dancing.bvh"])
def test_no_calibration_frame_where_the_motion_starts_at_once(external_dir, rel):
    clip = read_motion(external_dir.parent / rel)
    assert detect_calibration_frames(clip, forward_kinematics(clip)) == 0


def test_calibration_frames_need_rest_rotations_and_distance(external_dir):
    clip = read_motion(external_dir.parent / "cmu-bvh" / "02_01.bvh")
    sk = clip.skeleton
    rot = np.array([c[0] == "r" for chans in sk.channels for c in chans])
    rest = clip.values[:1].copy()
    rest[:, rot] = 0.0
    root = sk.channel_slices()[0]
    rest[:, root] = clip.values[0, root]  # the root keeps its place and heading
    two = replace(clip, values=np.vstack([rest, rest, clip.values]))
    assert detect_calibration_frames(two, forward_kinematics(two)) == 2
    repeated = replace(clip, values=np.vstack([clip.values[:1], clip.values]))  # near the motion, not at rest
    assert detect_calibration_frames(repeated, forward_kinematics(repeated)) == 0


# --- inspect ------------------------------------------------------------------------

def _cli(*args):
    return run_cli(*args)


def test_inspect_json_says_what_was_resolved(external_dir):
    proc = _cli("inspect", external_dir / "xia-cmu" / "example.bvh", "--json")
    assert proc.returncode == 0, proc.stderr
    info = json.loads(proc.stdout)
    assert info["landmarks"]["lfoot"] == "LeftToeBase" and info["landmarks"]["ltoes"] == "LeftToeBase_end"
    assert info["unit"] == "cmu" and info["up"] == "y" and info["fps"] == 120.0 and info["frames"] == 278
    assert info["calibration_frames"] == 1 and info["resolved_by"] == "CMU BVH conversion"
    assert set(info["other_points"]) == {"LeftHandIndex1_end", "LThumb", "LThumb_end",
                                         "RightHandIndex1_end", "RThumb", "RThumb_end"}
    assert 1.3 < info["height_m"] < 2.1


def test_inspect_text_names_landmarks_and_hidden_points(external_dir):
    proc = _cli("inspect", external_dir / "bandai-namco" / "dataset-1_kick_normal_001.bvh")
    assert proc.returncode == 0, proc.stderr
    out = proc.stdout
    assert "landmarks by the skeleton's shape" in out and re.search(r"lhand\s+Hand_L_end", out)
    assert "not drawn: joint_Root" in out and "unit: cm" in out and "calibration frames: 0" in out


def test_inspect_asf_amc(external_dir):
    from kaihara_kf.inspection import inspect_file

    info = inspect_file(external_dir.parent / "cmu" / "02_01.amc")
    assert info.format == "ASF/AMC" and info.resolved_by == "CMU ASF" and info.unit == "cmu"
    assert info.landmarks["lhand"] == "lhand" and info.calibration_frames == 0
    assert set(info.other_points) == {"lfingers", "lthumb", "rfingers", "rthumb"}  # past the hand


def test_inspect_bad_file_exits_2(tmp_path):
    bad = tmp_path / "bad.bvh"
    bad.write_text("hello\n")
    proc = _cli("inspect", bad)
    assert proc.returncode == 2 and proc.stdout == "" and "bad.bvh:1" in proc.stderr
