"""2D track readers on the real Pose2Sim sample tracks (OpenPose BODY_25B, 1088x1920, 60 fps).

Every expected value is taken from the raw JSON with the json module, independently of the
reader under test.
"""
from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from core.errors import InputFormatError
from core.io import detect_track_format, read_tracks
from core.io.coco import read_coco_json
from core.io.deeplabcut import read_deeplabcut_csv
from core.io.keypoint_layouts import LAYOUTS, resolve_layout
from core.io.openpose import read_openpose_folder
from core.io.tracks_csv import read_tracks_csv, write_tracks_csv

ROOT = Path(__file__).resolve().parents[2]
TRACKS = ROOT / "sample_data" / "tracks"
CAM01 = TRACKS / "pose2sim_balancing_cam01_json"
CAM02 = TRACKS / "pose2sim_balancing_cam02_json"
RAW = TRACKS / "pose2sim_balancing_cam01_raw_json"
CSV01 = TRACKS / "pose2sim_balancing_cam01.csv"
SIZE = (1088, 1920)
B25B = {k: i for i, k in enumerate(LAYOUTS["BODY_25B"])}
EXPECTED_JOINTS = (
    "pelvis", "neck", "head", "l_shoulder", "l_elbow", "l_wrist", "r_shoulder", "r_elbow",
    "r_wrist", "l_hip", "l_knee", "l_ankle", "l_heel", "l_toe", "r_hip", "r_knee", "r_ankle",
    "r_heel", "r_toe")
#: canonical joint -> BODY_25B index, for the joints taken directly from one keypoint
DIRECT = {j: B25B[j] for j in EXPECTED_JOINTS if j in B25B}
DIRECT.update(l_toe=B25B["l_big_toe"], r_toe=B25B["r_big_toe"])


def raw_people(folder: Path):
    """{frame number: (P, K, 3) array} straight from the JSON files."""
    out = {}
    for f in sorted(folder.glob("*.json")):
        people = json.loads(f.read_text())["people"]
        out[int(f.name.split(".")[1])] = np.array(
            [p["pose_keypoints_2d"] for p in people], dtype=float).reshape(len(people), -1, 3)
    return out


@pytest.fixture(scope="module")
def cam01():
    return read_openpose_folder(CAM01, fps=60, image_size=SIZE)


@pytest.fixture(scope="module")
def raw01():
    return raw_people(CAM01)


def assert_same_tracks(a, b):
    assert a.joints == b.joints
    # exact: both come from the same decimal numbers through the same float operations
    np.testing.assert_array_equal(a.xy, b.xy)
    np.testing.assert_array_equal(a.visible, b.visible)
    np.testing.assert_array_equal(a.confidence, b.confidence)


# --------------------------------------------------------------------------- OpenPose sample
def test_sample_shapes_and_metadata(cam01):
    assert cam01.xy.shape == (100, 19, 2)
    assert cam01.joints == EXPECTED_JOINTS
    assert cam01.missing == ("lumbar", "thorax")
    assert cam01.fps == 60.0 and cam01.image_size == SIZE
    assert cam01.source == str(CAM01)
    # points lie in the portrait image
    vis = cam01.xy[cam01.visible]
    assert (vis[:, 0] > 0).all() and (vis[:, 0] < SIZE[0]).all()
    assert (vis[:, 1] > 0).all() and (vis[:, 1] < SIZE[1]).all()


def test_sample_known_values_frame0(cam01):
    # cam01.0000.json, BODY_25B: 5 LShoulder = (521.038, 494.789, 0.71398), 18 Head,
    # 19 LBigToe, 11/12 hips; values copied from the file
    j = cam01.joints.index
    np.testing.assert_allclose(cam01.xy[0, j("l_shoulder")], [521.038, 494.789], rtol=0, atol=0)
    np.testing.assert_allclose(cam01.confidence[0, j("l_shoulder")], 0.71398, rtol=0, atol=0)
    np.testing.assert_allclose(cam01.xy[0, j("head")], [515.746, 342.25], rtol=0, atol=0)
    np.testing.assert_allclose(cam01.xy[0, j("l_toe")], [431.649, 1146.64], rtol=0, atol=0)
    # pelvis = midpoint of LHip (478.869, 736.483) and RHip (389.456, 725.953); 1e-12 px is
    # float rounding of the mean
    np.testing.assert_allclose(cam01.xy[0, j("pelvis")], [434.1625, 731.218], atol=1e-12)
    np.testing.assert_allclose(cam01.confidence[0, j("pelvis")], min(0.675958, 0.649799))


def test_sample_all_direct_joints_match_raw_json(cam01, raw01):
    frames = np.stack([raw01[n][0] for n in sorted(raw01)])  # (100, 25, 3), one person
    for joint, k in DIRECT.items():
        c = frames[:, k, 2]
        j = cam01.joints.index(joint)
        found = c > 0
        np.testing.assert_array_equal(cam01.xy[found, j], frames[found, k, :2])
        assert np.isnan(cam01.xy[~found, j]).all(), joint
        np.testing.assert_array_equal(cam01.visible[:, j], found & (c >= 0.3))
        np.testing.assert_array_equal(cam01.confidence[:, j], np.where(found, c, 0.0))
    # the sample does have rejected low-confidence points, kept (not zeroed) in xy
    low = ~cam01.visible & np.isfinite(cam01.xy).all(axis=2)
    assert low.sum() > 0


def test_min_confidence_changes_visibility_not_values(cam01):
    strict = read_openpose_folder(CAM01, fps=60, min_confidence=0.7)
    np.testing.assert_array_equal(strict.xy, cam01.xy)
    np.testing.assert_array_equal(strict.confidence, cam01.confidence)
    assert strict.visible.sum() < cam01.visible.sum()
    assert not (strict.visible & (strict.confidence < 0.7)).any()


def test_second_camera_reads(raw01):
    t = read_openpose_folder(CAM02, fps=60, image_size=SIZE)
    assert t.xy.shape == (100, 19, 2) and t.occlusion_fraction < 0.05


def test_dispatch_and_detection(cam01):
    assert detect_track_format(CAM01) == "openpose-json"
    assert detect_track_format(CSV01) == "monokinetics-csv"
    assert_same_tracks(read_tracks(CAM01, fps=60, image_size=SIZE), cam01)
    with pytest.raises(InputFormatError, match="fps="):
        read_tracks(CAM01)


# --------------------------------------------------------------------------- CSV sample
def test_sample_csv_equals_json(cam01):
    t = read_tracks(CSV01)
    assert t.fps == 60.0 and t.image_size == SIZE
    assert t.xy.shape == (100, 19, 2)
    assert_same_tracks(t, cam01)


def test_csv_round_trip_real(tmp_path, cam01):
    out = tmp_path / "rt.csv"
    write_tracks_csv(cam01, out)
    back = read_tracks_csv(out)
    assert_same_tracks(back, cam01)
    assert back.fps == cam01.fps and back.image_size == cam01.image_size
    assert back.missing == cam01.missing


# --------------------------------------------------------------------------- layouts
def _write_folder(folder: Path, frames, keep=None):
    folder.mkdir(parents=True, exist_ok=True)
    for n, people in frames.items():
        data = {"version": 1.3, "people": [
            {"person_id": [-1], "pose_keypoints_2d": [float(v) for v in p.ravel()]}
            for p in people]}
        (folder / f"clip_{n:012d}_keypoints.json").write_text(json.dumps(data))


def _relayout(raw, target):
    """Real BODY_25B detections rewritten in another layout (MidHip = mean of the hips)."""
    out = {}
    for n, people in raw.items():
        conv = []
        for p in people:
            q = np.zeros((len(LAYOUTS[target]), 3))
            for i, name in enumerate(LAYOUTS[target]):
                if name == "mid_hip":
                    a, b = p[B25B["l_hip"]], p[B25B["r_hip"]]
                    q[i] = [(a[0] + b[0]) / 2, (a[1] + b[1]) / 2, min(a[2], b[2])]
                else:
                    q[i] = p[B25B[name]]
            conv.append(q)
        out[n] = conv
    return out


def test_auto_layout_body25b_on_sample():
    people = raw_people(CAM01)
    allp = np.concatenate(list(people.values()))
    assert resolve_layout(25, "auto", xy=allp[..., :2], confidence=allp[..., 2]) == "BODY_25B"


def test_auto_layout_tells_body25_from_body25b(tmp_path, cam01, raw01):
    _write_folder(tmp_path / "b25", _relayout(raw01, "BODY_25"))
    t = read_openpose_folder(tmp_path / "b25", fps=60, image_size=SIZE)
    # the same body points land on the same canonical joints; pelvis from MidHip equals the
    # hips' midpoint up to float rounding (1e-9 px)
    for joint in EXPECTED_JOINTS:
        if joint == "head":
            continue
        j = t.joints.index(joint)
        np.testing.assert_allclose(t.xy[:, j], cam01.xy[:, j], atol=1e-9, equal_nan=True)
        np.testing.assert_array_equal(t.visible[:, j], cam01.visible[:, j])
    # BODY_25 has no Head keypoint: head = midpoint of the ears there
    ears = np.stack([raw01[n][0][[3, 4], :2].mean(axis=0) for n in sorted(raw01)])
    ears[[not (raw01[n][0][[3, 4], 2] > 0).all() for n in sorted(raw01)]] = np.nan
    h = t.joints.index("head")
    np.testing.assert_allclose(t.xy[:, h], ears, atol=1e-9, equal_nan=True)
    # explicit layouts are honoured; the wrong one scrambles the joints
    wrong = read_openpose_folder(tmp_path / "b25", fps=60, layout="BODY_25B")
    j = wrong.joints.index("r_shoulder")
    assert np.nanmax(np.abs(wrong.xy[:, j] - cam01.xy[:, j])) > 50
    same = read_openpose_folder(CAM01, fps=60, layout="body_25b", image_size=SIZE)
    assert_same_tracks(same, cam01)


def test_auto_layout_holds_under_occlusion_and_person_turned(tmp_path, raw01):
    """Robustness: half the face points hidden and the image mirrored (person seen from the
    other side) still give the right layout for both 25-point models."""
    rng = np.random.default_rng(0)
    for target in ("BODY_25", "BODY_25B"):
        frames = _relayout(raw01, target)
        idx = {k: i for i, k in enumerate(LAYOUTS[target])}
        for people in frames.values():
            for p in people:
                p[:, 0] = SIZE[0] - p[:, 0]
                for name in rng.choice(["l_eye", "r_eye", "l_ear", "r_ear"], 2, replace=False):
                    p[idx[name]] = 0.0
        allp = np.concatenate(list(frames.values()))
        assert resolve_layout(25, xy=allp[..., :2], confidence=allp[..., 2]) == target


def test_ambiguous_25_without_face_or_neck_asks_for_layout(tmp_path, raw01):
    frames = {}
    for n, people in list(raw01.items())[:3]:
        p = people.copy()
        p[:, [0, 1, 2, 3, 4, 17, 18]] = 0.0  # no nose, eyes, ears, neck or head
        frames[n] = p
    _write_folder(tmp_path / "x", frames)
    with pytest.raises(InputFormatError, match="layout="):
        read_openpose_folder(tmp_path / "x", fps=60)
    t = read_openpose_folder(tmp_path / "x", fps=60, layout="BODY_25B")
    assert not t.visible[:, t.joints.index("head")].any()


def test_coco18_and_halpe26_layouts(tmp_path, cam01, raw01):
    for target in ("COCO_18", "HALPE_26"):
        _write_folder(tmp_path / target, _relayout(raw01, target))
        t = read_openpose_folder(tmp_path / target, fps=60)
        for joint in ("l_shoulder", "r_wrist", "l_knee", "r_ankle", "neck"):
            j = t.joints.index(joint)
            np.testing.assert_array_equal(t.xy[:, j], cam01.xy[:, cam01.joints.index(joint)])
    coco18 = read_openpose_folder(tmp_path / "COCO_18", fps=60)
    assert "l_heel" in coco18.missing and "l_toe" in coco18.missing
    # COCO-18 has no Head: head = midpoint of the ears (BODY_25B 3 LEar, 4 REar)
    p0 = raw01[0][0]
    np.testing.assert_allclose(coco18.xy[0, coco18.joints.index("head")],
                               (p0[3, :2] + p0[4, :2]) / 2, atol=1e-12)
    # frame 0's LEar has confidence 0.133: the ears' midpoint is invisible there
    assert not coco18.visible[0, coco18.joints.index("head")]


# --------------------------------------------------------------------------- people
def test_multi_person_tracking_on_raw_frames(cam01):
    raw = raw_people(RAW)
    assert sorted(raw) == list(range(33, 42))
    assert max(len(p) for p in raw.values()) == 3  # frame 37
    t = read_openpose_folder(RAW, fps=60, image_size=SIZE)
    assert t.n_frames == 9
    ref = cam01.frames(33, 42)
    both = ref.visible & t.visible
    # where Pose2Sim's associated participant is visible, the tracker found the same points
    np.testing.assert_array_equal(t.xy[both], ref.xy[both])
    np.testing.assert_array_equal(ref.visible & ~t.visible, np.zeros_like(ref.visible))
    # frame 37: OpenPose split the participant into an upper-body and a lower-body detection;
    # Pose2Sim kept only the upper body, the tracker merges the legs back in
    f37 = 37 - 33
    knee = t.joints.index("l_knee")
    assert not ref.visible[f37, knee] and t.visible[f37, knee]
    legs = raw[37][1]
    np.testing.assert_array_equal(t.xy[f37, knee], legs[B25B["l_knee"], :2])
    # the neighbouring frames agree with the merged knee to within 10 px (60 fps)
    assert np.linalg.norm(t.xy[f37, knee] - t.xy[f37 - 1, knee]) < 10
    no_merge = read_openpose_folder(RAW, fps=60, merge_distance=None)
    assert no_merge.visible[f37].sum() < t.visible[f37].sum()


def test_tracking_ignores_person_order(tmp_path):
    raw = raw_people(RAW)
    shuffled = {n: people[::-1] for n, people in raw.items()}  # participant is never first
    _write_folder(tmp_path / "rev", shuffled)
    a = read_openpose_folder(RAW, fps=60)
    b = read_openpose_folder(tmp_path / "rev", fps=60)
    assert_same_tracks(a, b)
    # person_index follows the list order instead: index 0 is now the bystander
    c = read_openpose_folder(tmp_path / "rev", fps=60, person_index=0)
    j = c.joints.index("neck")
    assert np.nanmax(np.abs(c.xy[:, j] - a.xy[:, j])) > 100


def test_person_index_and_empty_frames(tmp_path):
    raw = raw_people(RAW)
    t0 = read_openpose_folder(RAW, fps=60, person_index=0)
    f37 = 37 - 33
    assert not t0.visible[f37, t0.joints.index("l_knee")]  # no merging with person_index
    t2 = read_openpose_folder(RAW, fps=60, person_index=2)  # only frame 37 has a third person
    assert t2.visible.sum(axis=1)[[i for i in range(9) if i != f37]].sum() == 0
    # a frame with no person and a missing file are empty frames, the timing is kept
    frames = {n: raw[n] for n in raw if n != 35}
    frames[36] = np.zeros((0, 25, 3))
    _write_folder(tmp_path / "gaps", frames)
    g = read_openpose_folder(tmp_path / "gaps", fps=60)
    assert g.n_frames == 9
    assert not g.visible[35 - 33].any() and not g.visible[36 - 33].any()
    assert np.isnan(g.xy[35 - 33]).all() and (g.confidence[36 - 33] == 0).all()
    assert g.visible[34 - 33].any() and g.visible[37 - 33].any()


def test_tracking_gate_rejects_a_jump(tmp_path):
    raw = raw_people(RAW)
    frames = {n: raw[n][:1].copy() for n in raw}
    frames[38] = raw[38][1:2].copy()  # only the bystander, far away, in frame 38
    _write_folder(tmp_path / "jump", frames)
    t = read_openpose_folder(tmp_path / "jump", fps=60)
    assert not t.visible[38 - 33].any() and t.visible[39 - 33].sum() > 10
    loose = read_openpose_folder(tmp_path / "jump", fps=60, max_jump=None)
    assert loose.visible[38 - 33].any()


# --------------------------------------------------------------------------- COCO
def _coco_from_raw(raw, with_bystander=True):
    images, anns = [], []
    for n, people in raw.items():
        images.append({"id": 1000 + (len(raw) - len(images)), "file_name": f"frame_{n:05d}.jpg",
                       "width": SIZE[0], "height": SIZE[1]})
        for p in (people if with_bystander else people[:1]):
            kp = p[:17].copy()  # BODY_25B's first 17 points are COCO-17, in COCO order
            v = np.where(kp[:, 2] >= 0.3, 2, np.where(kp[:, 2] > 0, 1, 0))
            kp[:, 2] = v
            kp[v == 0, :2] = 0
            anns.append({"id": len(anns) + 1, "image_id": images[-1]["id"], "category_id": 1,
                         "iscrowd": 0, "num_keypoints": int((v > 0).sum()),
                         "keypoints": [float(x) for x in kp.ravel()]})
    return {"images": images[::-1], "annotations": anns,
            "categories": [{"id": 1, "name": "person",
                            "keypoints": [f"k{i}" for i in range(17)]}]}


def test_coco_dataset_style(tmp_path, cam01, raw01):
    path = tmp_path / "coco.json"
    path.write_text(json.dumps(_coco_from_raw(raw01, with_bystander=False)))
    assert detect_track_format(path) == "coco-json"
    t = read_tracks(path, fps=60)
    assert t.image_size == SIZE and t.n_frames == 100  # from 'images', ordered by file name
    assert set(t.missing) == {"lumbar", "thorax", "l_heel", "l_toe", "r_heel", "r_toe"}
    for joint in ("l_shoulder", "r_elbow", "l_hip", "r_knee", "l_ankle"):
        j, k = t.joints.index(joint), cam01.joints.index(joint)
        seen = np.isfinite(cam01.xy[:, k, 0])
        np.testing.assert_array_equal(t.xy[seen, j], cam01.xy[seen, k])
        # v = 1 (labelled, occluded) is visible: the position is known
        assert t.visible[seen, j].all()
    # COCO-17 has no Neck: shoulders' midpoint
    p0 = raw01[0][0]
    np.testing.assert_allclose(t.xy[0, t.joints.index("neck")], (p0[5, :2] + p0[6, :2]) / 2,
                               atol=1e-12)


def test_coco_result_style_scores_and_tracking(tmp_path, cam01, raw01):
    results = []
    for n, people in raw01.items():
        for p in list(people) + [people[0] * [0.4, 0.4, 1.0] + [20, 30, 0]]:  # + a bystander
            results.append({"image_id": n, "category_id": 1, "score": 0.9,
                            "keypoints": [float(x) for x in p[:17].ravel()]})
    path = tmp_path / "res.json"
    path.write_text(json.dumps(results[::-1]))
    t = read_coco_json(path, fps=60)
    assert t.n_frames == 100 and t.image_size == (0, 0)
    j, k = t.joints.index("l_wrist"), cam01.joints.index("l_wrist")
    np.testing.assert_array_equal(t.xy[:, j], cam01.xy[:, k])
    np.testing.assert_array_equal(t.visible[:, j], cam01.visible[:, k])
    np.testing.assert_array_equal(t.confidence[:, j], cam01.confidence[:, k])


def test_coco_track_id(tmp_path):
    data = _coco_from_raw(raw_people(RAW), with_bystander=True)
    rank = {}
    for a in data["annotations"]:  # 1st annotation of an image: track 5, then 7, 9
        rank[a["image_id"]] = rank.get(a["image_id"], -1) + 1
        a["track_id"] = 5 + 2 * rank[a["image_id"]]
    path = tmp_path / "pt.json"
    path.write_text(json.dumps(data))
    main = read_coco_json(path, fps=60, track_id=5)
    other = read_coco_json(path, fps=60, track_id=7)
    j = main.joints.index("l_hip")
    assert np.nanmin(np.abs(main.xy[:, j, 0] - other.xy[:, j, 0])) > 50


# --------------------------------------------------------------------------- DeepLabCut
SPELLINGS = {"nose": "Nose", "l_eye": "LeftEye", "r_eye": "eye_r", "l_ear": "L_Ear",
             "r_ear": "REar", "l_shoulder": "left_shoulder", "r_shoulder": "RShoulder",
             "l_elbow": "elbow_l", "r_elbow": "Right Elbow", "l_wrist": "LWrist",
             "r_wrist": "wrist.R", "l_hip": "LeftHip", "r_hip": "hip_r", "l_knee": "LKnee",
             "r_knee": "knee_right", "l_ankle": "l_ankle", "r_ankle": "RIGHTANKLE",
             "neck": "Neck", "head": "head", "l_big_toe": "LBigToe", "l_small_toe": "LSmallToe",
             "l_heel": "LHeel", "r_big_toe": "big_toe_r", "r_small_toe": "RSmallToe",
             "r_heel": "heel_R"}


def _dlc_text(raw, names, *, multi=False, extra=()):
    parts = [names[k] for k in LAYOUTS["BODY_25B"]] + list(extra)
    rows = ["scorer," + ",".join(["DLC_resnet50_demo"] * (3 * len(parts)))]
    if multi:
        rows.append("individuals," + ",".join(["ind1"] * (3 * len(parts))))
    rows.append("bodyparts," + ",".join(p for p in parts for _ in range(3)))
    rows.append("coords," + ",".join(["x", "y", "likelihood"] * len(parts)))
    for f, n in enumerate(sorted(raw)):
        p = raw[n][0]
        cells = [str(f)]
        for x, y, c in p:
            cells += ["", "", "0.0"] if c == 0 else [repr(x), repr(y), repr(c)]
        cells += ["1.0", "2.0", "0.9"] * len(extra)
        rows.append(",".join(cells))
    return "\n".join(rows) + "\n"


def test_deeplabcut_names_and_values(tmp_path, cam01, raw01):
    path = tmp_path / "dlc.csv"
    path.write_text(_dlc_text(raw01, SPELLINGS))
    assert detect_track_format(path) == "deeplabcut-csv"
    t = read_tracks(path, fps=60, image_size=SIZE)
    assert_same_tracks(t, cam01)


def test_deeplabcut_multi_animal_and_ignore_unknown(tmp_path, cam01, raw01):
    path = tmp_path / "ma.csv"
    path.write_text(_dlc_text(raw01, SPELLINGS, multi=True, extra=("tail", "box_corner")))
    notes = []
    t = read_deeplabcut_csv(path, fps=60, ignore_unknown=True, notes=notes)
    assert_same_tracks(t, cam01)
    assert len(notes) == 1 and "tail" in notes[0] and "box_corner" in notes[0]


def test_deeplabcut_labelled_data_without_likelihood(tmp_path):
    text = "\n".join([
        "scorer,,,me,me,me,me,me,me",
        "bodyparts,,,LeftHip,LeftHip,RightHip,RightHip,LKnee,LKnee",
        "coords,,,x,y,x,y,x,y",
        "labeled-data,clip,img000.png,10,20,30,20,12,50",
        "labeled-data,clip,img001.png,11,21,31,21,,",
        "labeled-data,clip,img002.png,12,22,32,22,14,52",
    ]) + "\n"
    path = tmp_path / "CollectedData_me.csv"
    path.write_text(text)
    t = read_deeplabcut_csv(path, fps=30)
    assert t.joints == ("pelvis", "l_hip", "l_knee", "r_hip")
    np.testing.assert_array_equal(t.xy[:, 0], [[20, 20], [21, 21], [22, 22]])
    assert t.visible[:, 0].all() and (t.confidence[:, 0] == 1).all()
    assert not t.visible[1, 2] and np.isnan(t.xy[1, 2]).all() and t.confidence[1, 2] == 0
    assert "head" in t.missing and "neck" in t.missing
