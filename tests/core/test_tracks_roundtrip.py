"""Property tests of the 2D track I/O: CSV round trip, fuzzed input, name table, mapping rules."""
from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from core.errors import MonoKineticsError, UnknownJointError
from core.io.deeplabcut import read_deeplabcut_csv
from core.io.keypoint_layouts import (LAYOUTS, keypoint_from_name, keypoints_from_names,
                                      keypoints_to_tracks)
from core.io.openpose import read_openpose_folder
from core.io.tracks_csv import read_tracks_csv, write_tracks_csv
from core.skeleton import JOINTS
from core.types import Tracks2D

ROOT = Path(__file__).resolve().parents[2]
SAMPLE = ROOT / "sample_data" / "tracks"
FUZZ = settings(max_examples=60, deadline=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture])


@st.composite
def tracks2d(draw):
    joints = draw(st.lists(st.sampled_from(JOINTS), min_size=1, max_size=6, unique=True))
    joints = tuple(j for j in JOINTS if j in joints)
    F, J = draw(st.integers(2, 12)), len(joints)
    coord = st.floats(-1e5, 1e5, allow_nan=False, allow_infinity=False)
    xy = np.array(draw(st.lists(coord, min_size=F * J * 2, max_size=F * J * 2))).reshape(F, J, 2)
    conf = np.array(draw(st.lists(st.floats(0, 1), min_size=F * J, max_size=F * J)))
    conf = conf.reshape(F, J)
    missing = np.array(draw(st.lists(st.booleans(), min_size=F * J, max_size=F * J)))
    missing = missing.reshape(F, J)
    xy[missing] = np.nan
    vis = np.array(draw(st.lists(st.booleans(), min_size=F * J, max_size=F * J))).reshape(F, J)
    vis &= ~missing
    fps = draw(st.floats(1, 1000, allow_nan=False))
    size = (draw(st.integers(0, 8000)), draw(st.integers(0, 8000)))
    return Tracks2D(xy=xy, visible=vis, confidence=conf, fps=fps, image_size=size,
                    joints=joints, source="hypothesis")


@FUZZ
@given(t=tracks2d())
def test_csv_round_trip_is_exact(tmp_path, t):
    path = tmp_path / "rt.csv"
    write_tracks_csv(t, path)
    back = read_tracks_csv(path)
    assert back.joints == t.joints and back.missing == t.missing
    assert back.fps == t.fps and back.image_size == t.image_size
    # exact: shortest round-trip float repr, NaN where missing, visibility from the _v column
    np.testing.assert_array_equal(back.xy, t.xy)
    np.testing.assert_array_equal(back.visible, t.visible)
    np.testing.assert_array_equal(back.confidence, t.confidence)


def test_docs_example_reads(tmp_path):
    doc = (ROOT / "docs" / "tracks_csv.md").read_text()
    example = re.search(r"## Full example\s+```\n(.*?)```", doc, re.S).group(1)
    path = tmp_path / "example.csv"
    path.write_text(example)
    t = read_tracks_csv(path)
    assert t.joints == ("pelvis", "l_knee", "r_knee") and t.n_frames == 4
    assert t.fps == 60 and t.image_size == (1088, 1920)
    k = t.joints.index("l_knee")
    assert not t.visible[1, k] and t.xy[1, k, 0] == 458.01 and t.confidence[1, k] == 0.21
    assert np.isnan(t.xy[2, k]).all() and not t.visible[2, k]
    assert t.visible[[0, 3], k].all()
    # re-thresholding ignores no _v but demotes weak points
    strict = read_tracks_csv(path, min_confidence=0.65)
    assert not strict.visible[0, k] and strict.visible[0, t.joints.index("r_knee")]


def test_csv_without_c_and_v_columns(tmp_path):
    path = tmp_path / "xy.csv"
    path.write_text("# monokinetics-tracks v1\n# fps: 25\n"
                    "frame,r_wrist_y,r_wrist_x,head_x,head_y\n"
                    "5,2,1,10,20\n6,,,11,21\n7,4,3,12,22\n")
    t = read_tracks_csv(path)
    assert t.joints == ("head", "r_wrist")  # canonical order, whatever the column order
    np.testing.assert_array_equal(t.xy[0], [[10, 20], [1, 2]])
    np.testing.assert_array_equal(t.confidence[:, 1], [1, 0, 1])
    np.testing.assert_array_equal(t.visible[:, 1], [True, False, True])
    assert t.image_size == (0, 0)
    assert read_tracks_csv(path, fps=50, image_size=(10, 20)).fps == 50


# ------------------------------------------------------------------------ fuzzing
def _mutations():
    return st.tuples(st.integers(0, 10_000), st.sampled_from(["replace", "drop", "dup", "cut"]),
                     st.text(alphabet=",;.-e0123456789nanif \t#", max_size=6))


def _mutate(text: str, m) -> str:
    pos, kind, junk = m
    lines = text.splitlines()
    i = pos % len(lines)
    if kind == "drop":
        del lines[i]
    elif kind == "dup":
        lines.insert(i, lines[i])
    elif kind == "cut":
        lines[i] = lines[i][: pos % (len(lines[i]) + 1)]
    else:
        cells = lines[i].split(",")
        cells[pos % len(cells)] = junk
        lines[i] = ",".join(cells)
    return "\n".join(lines) + "\n"


@FUZZ
@given(m=_mutations())
def test_fuzzed_csv_raises_only_typed_errors(tmp_path, m):
    text = (SAMPLE / "pose2sim_balancing_cam01.csv").read_text().splitlines()
    text = "\n".join(text[:12]) + "\n"  # header + 5 frames keeps each example fast
    path = tmp_path / "fz.csv"
    path.write_text(_mutate(text, m))
    try:
        t = read_tracks_csv(path)
    except MonoKineticsError as exc:
        assert str(path) in str(exc)
    else:
        assert t.n_frames >= 2


@FUZZ
@given(m=_mutations())
def test_fuzzed_deeplabcut_raises_only_typed_errors(tmp_path, m):
    text = ("scorer,s,s,s,s,s,s\nbodyparts,LHip,LHip,LHip,RHip,RHip,RHip\n"
            "coords,x,y,likelihood,x,y,likelihood\n0,1,2,0.9,3,4,0.8\n1,1,2,0.9,3,4,0.8\n"
            "2,1,2,0.9,3,4,0.8\n")
    path = tmp_path / "fz.csv"
    path.write_text(_mutate(text, m))
    try:
        read_deeplabcut_csv(path, fps=30)
    except MonoKineticsError as exc:
        assert str(path) in str(exc)


@FUZZ
@given(pos=st.integers(0, 10_000), junk=st.sampled_from(
    ["", "x", "]", "{", "NaN", "-Infinity", "1e999", "null", "true", "\"a\"", "[]", ",", "-1"]))
def test_fuzzed_openpose_raises_only_typed_errors(tmp_path, pos, junk):
    folder = tmp_path / f"op{pos}_{abs(hash(junk))}"
    folder.mkdir()
    src = sorted((SAMPLE / "pose2sim_balancing_cam01_raw_json").glob("*.json"))[:3]
    for k, f in enumerate(src):
        text = f.read_text()
        if k == 1:
            i = pos % len(text)
            text = text[:i] + junk + text[i + 1:]
        (folder / f.name).write_text(text)
    try:
        read_openpose_folder(folder, fps=60)
    except MonoKineticsError as exc:
        assert str(folder) in str(exc)


# ------------------------------------------------------------------------ name table
@pytest.mark.parametrize("name,expected", [
    ("LeftKnee", "l_knee"), ("left_knee", "l_knee"), ("knee_l", "l_knee"), ("LKnee", "l_knee"),
    ("l_knee", "l_knee"), ("Knee Left", "l_knee"), ("KNEE-R", "r_knee"), ("RightAnkle", "r_ankle"),
    ("r.ankle", "r_ankle"), ("ankle_right", "r_ankle"), ("LShoulder", "l_shoulder"),
    ("shoulder_r", "r_shoulder"), ("LBigToe", "l_big_toe"), ("big_toe_r", "r_big_toe"),
    ("toe_l", "l_toe"), ("LeftToe", "l_toe"), ("RSmallToe", "r_small_toe"), ("LHeel", "l_heel"),
    ("heel_r", "r_heel"), ("LEar", "l_ear"), ("rear", "r_ear"), ("left_eye", "l_eye"),
    ("Nose", "nose"), ("neck", "neck"), ("HEAD", "head"), ("MidHip", "mid_hip"),
    ("hip_center", "mid_hip"), ("pelvis", "pelvis"), ("LHip", "l_hip"), ("hip_l", "l_hip"),
    ("wrist.L", "l_wrist"), ("r_elbow", "r_elbow"),
    ("knee", None), ("heel", None), ("tail", None), ("hand_l", None), ("", None),
    ("leftknee2", None), ("spine", None),
])
def test_body_part_names(name, expected):
    assert keypoint_from_name(name) == expected


def test_name_list_errors():
    with pytest.raises(UnknownJointError) as ei:
        keypoints_from_names(["LKnee", "tail"], source="f.csv", line=2)
    assert ei.value.joint == "tail" and ei.value.line == 2 and "f.csv:2" in str(ei.value)
    with pytest.raises(UnknownJointError, match="duplicate"):
        keypoints_from_names(["LKnee", "knee_l"], ignore_unknown=True)
    kps, ignored = keypoints_from_names(["LKnee", "tail"], ignore_unknown=True)
    assert kps == ["l_knee", None] and ignored == ["tail"]


# ------------------------------------------------------------------------ mapping rules
@settings(max_examples=50, deadline=None)
@given(c=st.lists(st.floats(0, 1), min_size=6, max_size=6), thr=st.floats(0, 1))
def test_midpoint_visible_only_when_both_ends_are(c, thr):
    kps = ("l_hip", "r_hip", "l_shoulder", "r_shoulder", "l_ear", "r_ear")
    conf = np.array([c, c[::-1]])
    xy = np.arange(2 * 6 * 2, dtype=float).reshape(2, 6, 2)
    t = keypoints_to_tracks(xy, conf, kps, fps=30, min_confidence=thr)
    assert t.joints[:3] == ("pelvis", "neck", "head")
    vis = (conf > 0) & (conf >= thr)
    for joint, (a, b) in (("pelvis", (0, 1)), ("neck", (2, 3)), ("head", (4, 5))):
        j = t.joints.index(joint)
        np.testing.assert_array_equal(t.visible[:, j], vis[:, a] & vis[:, b])
        np.testing.assert_array_equal(t.confidence[:, j], np.minimum(conf[:, a], conf[:, b]))
        np.testing.assert_allclose(t.xy[:, j], (xy[:, a] + xy[:, b]) / 2, rtol=0, atol=0)


def test_layout_tables_are_consistent():
    assert len(LAYOUTS["BODY_25"]) == len(LAYOUTS["BODY_25B"]) == 25
    assert len(LAYOUTS["COCO_18"]) == 18 and len(LAYOUTS["COCO_17"]) == 17
    assert len(LAYOUTS["HALPE_26"]) == 26
    # BODY_25B and HALPE_26 start with the 17 COCO points in COCO order
    assert LAYOUTS["BODY_25B"][:17] == LAYOUTS["COCO_17"] == LAYOUTS["HALPE_26"][:17]
    # head from Head where the layout has it, else from the ears
    nan = np.full((2, 25, 2), 1.0)
    for name, head_from_head in (("BODY_25B", True), ("BODY_25", False)):
        conf = np.ones((2, 25))
        t = keypoints_to_tracks(nan, conf, LAYOUTS[name], fps=30)
        assert ("head" in t.joints) and t.missing == ("lumbar", "thorax")
        assert ("head" in LAYOUTS[name]) == head_from_head
