"""Bad input to every 2D track reader: a table of corrupted files, each with the typed error and
the location (file, line, frame, joint) its message must name."""
from __future__ import annotations

import json
from pathlib import Path

import pytest

from core.errors import (EmptyInputError, InputFormatError, InvalidValueError,
                         MonoKineticsError, UnknownJointError)
from core.io.coco import read_coco_json
from core.io.deeplabcut import read_deeplabcut_csv
from core.io.openpose import read_openpose_folder
from core.io.tracks_csv import read_tracks_csv

ROOT = Path(__file__).resolve().parents[2]
REAL_JSON = ROOT / "sample_data" / "tracks" / "pose2sim_balancing_cam01_json" / "cam01.0000.json"
_ANY = object()


def check(exc: MonoKineticsError, cls, path, line=_ANY, frame=_ANY, joint=_ANY, match=None):
    assert type(exc) is cls, f"{type(exc).__name__}: {exc}"
    assert exc.path is not None and Path(exc.path) == Path(path), exc.path
    assert str(Path(path)) in str(exc)
    for attr, want in (("line", line), ("frame", frame), ("joint", joint)):
        if want is not _ANY:
            assert getattr(exc, attr) == want, f"{attr}: {getattr(exc, attr)!r} != {want!r}"
            if want is not None:
                assert str(want) in str(exc)
    if match is not None:
        assert match.lower() in str(exc).lower(), str(exc)


# ------------------------------------------------------------------------ MonoKinetics CSV
CSV_OK = """# monokinetics-tracks v1
# fps: 30
# image_width: 640
# image_height: 480
frame,l_hip_x,l_hip_y,l_hip_c,l_hip_v,r_hip_x,r_hip_y,r_hip_c,r_hip_v
0,10,20,0.9,1,30,20,0.9,1
1,11,21,0.9,1,31,21,0.9,1
2,12,22,0.9,1,32,22,0.9,1
"""
ROW7 = "1,11,21,0.9,1,31,21,0.9,1"
HEADER = "frame,l_hip_x,l_hip_y,l_hip_c,l_hip_v,r_hip_x,r_hip_y,r_hip_c,r_hip_v"


def sub(old, new, text=CSV_OK):
    assert old in text
    return text.replace(old, new, 1)


CSV_CASES = [
    # id, text, error, line, frame, joint, message fragment
    ("empty", "", EmptyInputError, None, None, None, "empty"),
    ("blank", "\n \n", EmptyInputError, None, None, None, "empty"),
    ("magic", sub("# monokinetics-tracks v1", "# tracks v1"), InputFormatError, 1, None, None,
     "first line"),
    ("version", sub("v1", "v2"), InputFormatError, 1, None, None, "version"),
    ("semicolon", CSV_OK.replace(",", ";"), InputFormatError, 5, None, None, "delimiter"),
    ("tab", CSV_OK.replace(",", "\t"), InputFormatError, 5, None, None, "delimiter"),
    ("no frame column", sub("frame,", "idx,"), InputFormatError, 5, None, None, "frame"),
    ("bad suffix", sub("l_hip_c", "l_hip_z"), InputFormatError, 5, None, None, "l_hip_z"),
    ("unknown joint", sub("r_hip_x,r_hip_y,r_hip_c,r_hip_v", "spine_x,spine_y,spine_c,spine_v"),
     UnknownJointError, 5, None, "spine", "canonical"),
    ("duplicate column", sub("r_hip_x,r_hip_y", "l_hip_x,r_hip_y"), UnknownJointError, 5, None,
     "l_hip", "duplicate"),
    ("joint without y", "# monokinetics-tracks v1\n# fps: 30\nframe,l_hip_x,l_hip_y,r_hip_x\n"
     "0,1,2,3\n1,1,2,3\n", InputFormatError, 3, None, "r_hip", "both an _x and a _y"),
    ("no joint columns", "# monokinetics-tracks v1\n# fps: 30\nframe\n0\n1\n", InputFormatError,
     3, None, None, "no joint"),
    ("truncated row", sub(ROW7, "1,11,21,0.9,1,31,21,0.9"), InputFormatError, 7, 1, None,
     "truncated"),
    ("too many cells", sub(ROW7, ROW7 + ",5"), InputFormatError, 7, 1, None, "too many"),
    ("non-numeric", sub(ROW7, "1,abc,21,0.9,1,31,21,0.9,1"), InvalidValueError, 7, 1, "l_hip",
     "non-numeric"),
    ("infinite", sub(ROW7, "1,11,inf,0.9,1,31,21,0.9,1"), InvalidValueError, 7, 1, "l_hip",
     "infinite"),
    ("half a point", sub(ROW7, "1,,21,0.9,0,31,21,0.9,1"), InvalidValueError, 7, 1, "l_hip",
     "only one"),
    ("confidence > 1", sub(ROW7, "1,11,21,0.9,1,31,21,1.5,1"), InvalidValueError, 7, 1, "r_hip",
     "confidence"),
    ("visible flag 2", sub(ROW7, "1,11,21,0.9,1,31,21,0.9,2"), InvalidValueError, 7, 1, "r_hip",
     "0 or 1"),
    ("visible but empty", sub(ROW7, "1,,,0.9,1,31,21,0.9,1"), InvalidValueError, 7, 1, "l_hip",
     "visible"),
    ("visible NaN", sub(ROW7, "1,nan,nan,0.9,1,31,21,0.9,1"), InvalidValueError, 7, 1, "l_hip",
     "visible"),
    ("frame gap", sub(ROW7, "2" + ROW7[1:]), InputFormatError, 7, 1, None, "increase by 1"),
    ("frame repeated", sub(ROW7, "0" + ROW7[1:]), InputFormatError, 7, 1, None, "increase by 1"),
    ("frame not integer", sub(ROW7, "1.5" + ROW7[1:]), InvalidValueError, 7, 1, None, "integer"),
    ("one frame", CSV_OK.split(ROW7)[0], InvalidValueError, 6, None, None, "at least 2"),
    ("header only", CSV_OK.split("0,10")[0], EmptyInputError, 5, None, None, "no data rows"),
    ("no header", "# monokinetics-tracks v1\n# fps: 30\n", EmptyInputError, 2, None, None,
     "header"),
    ("no fps", sub("# fps: 30\n", ""), InputFormatError, None, None, None, "fps"),
    ("bad fps", sub("# fps: 30", "# fps: fast"), InvalidValueError, 2, None, None, "fps"),
    ("zero fps", sub("# fps: 30", "# fps: 0"), InvalidValueError, 2, None, None, "fps"),
    ("width only", sub("# image_height: 480\n", ""), InputFormatError, 3, None, None, "both"),
    ("metadata twice", sub("# image_width: 640", "# fps: 25"), InputFormatError, 3, None, None,
     "twice"),
    ("comment after header", sub(ROW7, "# note"), InputFormatError, 7, None, None, "before"),
]


@pytest.mark.parametrize("name,text,cls,line,frame,joint,match", CSV_CASES,
                         ids=[c[0] for c in CSV_CASES])
def test_csv_bad_input(tmp_path, name, text, cls, line, frame, joint, match):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(cls) as ei:
        read_tracks_csv(path)
    check(ei.value, cls, path, line=line, frame=frame, joint=joint, match=match)


def test_csv_base_case_is_valid(tmp_path):
    path = tmp_path / "ok.csv"
    path.write_text(CSV_OK)
    t = read_tracks_csv(path)
    assert t.joints == ("l_hip", "r_hip") and t.n_frames == 3  # no derived joints in the CSV
    assert t.fps == 30 and t.image_size == (640, 480)


# ------------------------------------------------------------------------ OpenPose
def _person(n_kp=25, scale=1.0):
    flat = json.loads(REAL_JSON.read_text())["people"][0]["pose_keypoints_2d"]
    return [v * scale if i % 3 != 2 else v for i, v in enumerate(flat[: 3 * n_kp])]


def _frame(*people):
    return json.dumps({"version": 1.3, "people": [{"pose_keypoints_2d": p} for p in people]})


def _op_folder(tmp_path, bad=None, names=None, n=3):
    folder = tmp_path / "op"
    folder.mkdir()
    names = names or [f"clip_{i:012d}_keypoints.json" for i in range(n)]
    for i, name in enumerate(names):
        text = _frame(_person()) if (bad is None or i != 1) else bad
        (folder / name).write_text(text)
    return folder, folder / names[min(1, len(names) - 1)]


def _nan_at(k, what="x", value=float("nan")):
    vals = _person()
    vals[3 * k + {"x": 0, "y": 1, "c": 2}[what]] = value
    return _frame(vals)  # json.dumps writes NaN / Infinity literals, as some tools do


OP_CASES = [
    ("empty file", "", EmptyInputError, None, 1, None, "empty"),
    ("invalid JSON", '{"people": [\n{]}', InputFormatError, 2, 1, None, "invalid JSON"),
    ("no people", '{"version": 1.3}', InputFormatError, None, 1, None, "people"),
    ("no keypoints", '{"people": [{"face_keypoints_2d": []}]}', InputFormatError, None, 1, None,
     "pose_keypoints_2d"),
    ("non-numeric", _frame(_person()[:9] + ["abc"] + _person()[10:]), InvalidValueError, None,
     1, "keypoint 3", "non-numeric"),
    ("truncated", _frame(_person()[:-1]), InputFormatError, None, 1, None, "multiple of 3"),
    ("keypoint count changes", _frame(_person(18)), InputFormatError, None, 1, None,
     "keypoints per person"),
    ("mixed counts in a frame", _frame(_person(), _person(18)), InputFormatError, None, 1, None,
     "different keypoint counts"),
    ("NaN visible", _nan_at(4), InvalidValueError, None, 1, "keypoint 4", "NaN"),
    ("Infinity", _nan_at(6, "y", float("inf")), InvalidValueError, None, 1, "keypoint 6",
     "infinite"),
    ("negative confidence", _nan_at(2, "c", -0.5), InvalidValueError, None, 1, "keypoint 2",
     "confidence"),
]


@pytest.mark.parametrize("name,text,cls,line,frame,joint,match", OP_CASES,
                         ids=[c[0] for c in OP_CASES])
def test_openpose_bad_file(tmp_path, name, text, cls, line, frame, joint, match):
    folder, bad_file = _op_folder(tmp_path, bad=text)
    with pytest.raises(cls) as ei:
        read_openpose_folder(folder, fps=30)
    check(ei.value, cls, bad_file, line=line, frame=frame, joint=joint, match=match)


def test_openpose_bad_folder(tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(EmptyInputError) as ei:
        read_openpose_folder(empty, fps=30)
    check(ei.value, EmptyInputError, empty, match="no *.json")

    folder, _ = _op_folder(tmp_path, n=3)
    f0 = folder / "clip_000000000000_keypoints.json"
    with pytest.raises(InputFormatError) as ei:
        read_openpose_folder(f0, fps=30)
    check(ei.value, InputFormatError, f0, match="not a folder")
    with pytest.raises(InputFormatError) as ei:
        read_openpose_folder(folder)
    check(ei.value, InputFormatError, folder, match="fps=")
    for layout, match in (("COCO_18", "has 18 keypoints"), ("BODY_135", "unknown layout")):
        with pytest.raises(InputFormatError) as ei:
            read_openpose_folder(folder, fps=30, layout=layout)
        check(ei.value, InputFormatError, folder, match=match)


def test_openpose_bad_frame_sets(tmp_path):
    cases = [
        (["a_0001.json"], InvalidValueError, "op", "at least 2"),
        (["a_0001.json", "b_0001.json"], InputFormatError, "op/b_0001.json", "frame number 1"),
        (["a_0001.json", "notes.json"], InputFormatError, "op/notes.json", "no frame number"),
        (["t_1700000000.json", "t_1700000500.json"], InputFormatError, "op", "too sparse"),
    ]
    for k, (names, cls, bad, match) in enumerate(cases):
        base = tmp_path / str(k)
        base.mkdir()
        folder, _ = _op_folder(base, names=names)
        with pytest.raises(cls) as ei:
            read_openpose_folder(folder, fps=30)
        check(ei.value, cls, base / bad, match=match)
    # unsupported keypoint count, and nobody at all
    for k, (text, cls, match) in enumerate([(_frame(_person(20)), InputFormatError, "20"),
                                            (_frame(), EmptyInputError, "no person")]):
        folder = tmp_path / f"x{k}"
        folder.mkdir()
        for i in range(3):
            (folder / f"f{i}.json").write_text(text)
        with pytest.raises(cls) as ei:
            read_openpose_folder(folder, fps=30)
        check(ei.value, cls, folder, match=match)


# ------------------------------------------------------------------------ COCO
def _coco(n=3, **over):
    kp = _person(17)
    kp = [v if i % 3 != 2 else 2 for i, v in enumerate(kp)]
    data = {"images": [{"id": i + 1, "file_name": f"f{i:04d}.jpg", "width": 1088,
                        "height": 1920} for i in range(n)],
            "annotations": [{"id": i + 1, "image_id": i + 1, "category_id": 1,
                             "keypoints": list(kp)} for i in range(n)],
            "categories": [{"id": 1, "name": "person"}]}
    data.update(over)
    return data


def _coco_kp(k, off, value):
    d = _coco()
    d["annotations"][1]["keypoints"][3 * k + off] = value
    return d


def _dump(d):
    return json.dumps(d) if not isinstance(d, str) else d


_TRUNC = _coco()
_TRUNC["annotations"][1]["keypoints"] = _TRUNC["annotations"][1]["keypoints"][:-1]
_SIZES = _coco()
_SIZES["images"][2]["width"] = 1920
_UNKNOWN_IMAGE = _coco()
_UNKNOWN_IMAGE["annotations"][1]["image_id"] = 99
_DUP_IMAGE = _coco()
_DUP_IMAGE["images"][2]["id"] = 1
COCO_CASES = [
    ("empty", "", EmptyInputError, None, None, None, "empty"),
    ("invalid JSON", '{\n"images": [}', InputFormatError, 2, None, None, "invalid JSON"),
    ("a number", "42", InputFormatError, None, None, None, "object or a list"),
    ("no annotations", {"images": []}, InputFormatError, None, None, None, "annotations"),
    ("no images", {"annotations": []}, InputFormatError, None, None, None, "images"),
    ("unknown image", _UNKNOWN_IMAGE, InputFormatError, None, None, None, "99"),
    ("duplicate image id", _DUP_IMAGE, InputFormatError, None, None, None, "twice"),
    ("truncated keypoints", _TRUNC, InputFormatError, None, 1, None, "50 keypoint values"),
    ("non-numeric", _coco_kp(3, 0, "abc"), InvalidValueError, None, 1, "l_ear", "non-numeric"),
    ("NaN visible", _coco_kp(5, 1, float("nan")), InvalidValueError, None, 1, "l_shoulder",
     "NaN"),
    ("Infinity", _coco_kp(6, 0, float("inf")), InvalidValueError, None, 1, "r_shoulder", "inf"),
    ("negative v", _coco_kp(7, 2, -1), InvalidValueError, None, 1, "l_elbow", ">= 0"),
    ("image sizes differ", _SIZES, InputFormatError, None, None, None, "different sizes"),
    ("one image", _coco(1), InvalidValueError, None, None, None, "at least 2"),
    ("133 keypoints", _coco(categories=[{"id": 1, "name": "person",
                                         "keypoints": ["k"] * 133}]),
     InputFormatError, None, None, None, "COCO-17"),
    ("no person annotation", _coco(annotations=[]), EmptyInputError, None, None, None,
     "no person"),
    ("result: empty list", [], EmptyInputError, None, None, None, "no detections"),
    ("result: string id", [{"image_id": "a.jpg", "keypoints": [0] * 51}], InputFormatError,
     None, None, None, "integer"),
    ("result: sparse ids", [{"image_id": 0, "keypoints": [0] * 51},
                            {"image_id": 397133, "keypoints": [0] * 51}],
     InputFormatError, None, None, None, "sparse"),
]


@pytest.mark.parametrize("name,data,cls,line,frame,joint,match", COCO_CASES,
                         ids=[c[0] for c in COCO_CASES])
def test_coco_bad_input(tmp_path, name, data, cls, line, frame, joint, match):
    path = tmp_path / "bad.json"
    path.write_text(_dump(data))
    with pytest.raises(cls) as ei:
        read_coco_json(path, fps=30)
    check(ei.value, cls, path, line=line, frame=frame, joint=joint, match=match)


def test_coco_needs_fps_and_base_case_is_valid(tmp_path):
    path = tmp_path / "ok.json"
    path.write_text(json.dumps(_coco()))
    with pytest.raises(InputFormatError) as ei:
        read_coco_json(path)
    check(ei.value, InputFormatError, path, match="fps=")
    t = read_coco_json(path, fps=30)
    assert t.n_frames == 3 and t.image_size == (1088, 1920)


# ------------------------------------------------------------------------ DeepLabCut
DLC_OK = """scorer,DLC_x,DLC_x,DLC_x,DLC_x,DLC_x,DLC_x,DLC_x,DLC_x,DLC_x
bodyparts,LeftHip,LeftHip,LeftHip,RightHip,RightHip,RightHip,LeftKnee,LeftKnee,LeftKnee
coords,x,y,likelihood,x,y,likelihood,x,y,likelihood
0,10,20,0.9,30,20,0.9,12,50,0.9
1,11,21,0.9,31,21,0.9,13,51,0.9
2,12,22,0.9,32,22,0.9,14,52,0.9
"""
DROW = "1,11,21,0.9,31,21,0.9,13,51,0.9"


def dsub(old, new, text=DLC_OK, count=1):
    assert old in text
    return text.replace(old, new, count)


DLC_CASES = [
    ("empty", "", EmptyInputError, None, None, None, "empty"),
    ("semicolon", DLC_OK.replace(",", ";"), InputFormatError, 1, None, None, "delimiter"),
    ("not scorer", dsub("scorer", "model"), InputFormatError, 1, None, None, "scorer"),
    ("not bodyparts", dsub("bodyparts", "parts"), InputFormatError, 2, None, None, "bodyparts"),
    ("coords z", dsub("coords,x,y,likelihood,x,y,likelihood", "coords,x,y,likelihood,x,y,z"),
     InputFormatError, 3, None, None, "unknown coordinate"),
    ("short header row", dsub(",LeftKnee\n", "\n"), InputFormatError, 2, None, None, "cells"),
    ("truncated header", "\n".join(DLC_OK.splitlines()[:2]) + "\n", InputFormatError, 2, None,
     None, "truncated header"),
    ("truncated row", dsub(DROW, DROW[:-4]), InputFormatError, 5, 1, None, "truncated"),
    ("non-numeric", dsub(DROW, "1,11,21,0.9,31,2x1,0.9,13,51,0.9"), InvalidValueError, 5, 1,
     "RightHip", "non-numeric"),
    ("infinite", dsub(DROW, "1,11,21,0.9,31,21,0.9,13,-inf,0.9"), InvalidValueError, 5, 1,
     "LeftKnee", "infinite"),
    ("unknown body part", dsub("LeftKnee", "tail", count=3), UnknownJointError, 2, None, "tail",
     "ignore_unknown"),
    ("duplicate body part", dsub("LeftKnee", "knee_l", count=3).replace("RightHip", "LKnee"),
     UnknownJointError, 2, None, "knee_l", "duplicate"),
    ("duplicate coordinate", dsub("coords,x,y", "coords,x,x"), UnknownJointError, 2, None,
     "LeftHip", "duplicate"),
    ("duplicate likelihood", dsub("coords,x,y,likelihood", "coords,x,likelihood,likelihood"),
     UnknownJointError, 2, None, "LeftHip", "duplicate"),
    ("likelihood > 1", dsub(DROW, "1,11,21,1.9,31,21,0.9,13,51,0.9"), InvalidValueError, 5, 1,
     "LeftHip", "likelihood"),
    ("visible but empty", dsub(DROW, "1,,,0.9,31,21,0.9,13,51,0.9"), InvalidValueError, 5, 1,
     "LeftHip", "visible"),
    ("one frame", DLC_OK.split(DROW)[0], InvalidValueError, 4, None, None, "at least 2"),
    ("header only", DLC_OK.split("0,10")[0], EmptyInputError, 3, None, None, "no data rows"),
]


@pytest.mark.parametrize("name,text,cls,line,frame,joint,match", DLC_CASES,
                         ids=[c[0] for c in DLC_CASES])
def test_deeplabcut_bad_input(tmp_path, name, text, cls, line, frame, joint, match):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(cls) as ei:
        read_deeplabcut_csv(path, fps=30)
    check(ei.value, cls, path, line=line, frame=frame, joint=joint, match=match)


def test_deeplabcut_other_errors(tmp_path):
    path = tmp_path / "ok.csv"
    path.write_text(DLC_OK)
    t = read_deeplabcut_csv(path, fps=30)
    assert t.joints == ("pelvis", "l_hip", "l_knee", "r_hip") and t.n_frames == 3
    with pytest.raises(InputFormatError) as ei:
        read_deeplabcut_csv(path)
    check(ei.value, InputFormatError, path, match="fps=")
    with pytest.raises(InputFormatError) as ei:
        read_deeplabcut_csv(path, fps=30, individual="mouse1")
    check(ei.value, InputFormatError, path, match="single-animal")
    # a body part with an x but no y column
    only_x = tmp_path / "onlyx.csv"
    rows = DLC_OK.splitlines()
    cut = [",".join(r.split(",")[:-2]) for r in rows]  # LeftKnee keeps only its x column
    only_x.write_text("\n".join(cut) + "\n")
    with pytest.raises(InputFormatError) as ei:
        read_deeplabcut_csv(only_x, fps=30)
    check(ei.value, InputFormatError, only_x, line=3, joint="LeftKnee", match="x or a y")
    # all body parts unknown, even with ignore_unknown
    alien = tmp_path / "alien.csv"
    alien.write_text(DLC_OK.replace("LeftHip", "tail").replace("RightHip", "ear_tip")
                     .replace("LeftKnee", "snout"))
    with pytest.raises(UnknownJointError) as ei:
        read_deeplabcut_csv(alien, fps=30, ignore_unknown=True)
    check(ei.value, UnknownJointError, alien, line=2, match="no body part")
    # multi-animal: an individual that is not there
    ma = tmp_path / "ma.csv"
    lines = DLC_OK.splitlines()
    lines.insert(1, "individuals," + ",".join(["m1"] * 9))
    ma.write_text("\n".join(lines) + "\n")
    assert read_deeplabcut_csv(ma, fps=30).n_frames == 3
    with pytest.raises(InputFormatError) as ei:
        read_deeplabcut_csv(ma, fps=30, individual="m2")
    check(ei.value, InputFormatError, ma, line=2, match="m1")
