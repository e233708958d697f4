"""The canonical skeleton and the common data types."""
import numpy as np
import pytest

from core import skeleton as sk
from core.errors import InputFormatError, InvalidValueError, ShapeError, UnknownJointError
from core.types import Event, ForcePlate, Motion3D, Tracks2D


def test_skeleton_is_a_tree_over_the_canonical_joints():
    assert sk.PARENT[sk.JOINTS[0]] is None
    for j in sk.JOINTS[1:]:
        # every parent comes earlier in canonical order, so a single pass does FK
        assert sk.JOINT_INDEX[sk.PARENT[j]] < sk.JOINT_INDEX[j], j
    assert len(sk.BONES) == len(sk.JOINTS) - 1


def test_thirteen_segments_twenty_nine_dof():
    assert sk.N_SEGMENTS == 13
    assert sk.N_DOF == 29 and sk.N_INTERNAL_DOF == 23
    per_joint = {s.name: len(s.dof) for s in sk.SEGMENTS}
    assert per_joint["trunk"] == 3 and per_joint["head"] == 2
    assert per_joint["l_upper_arm"] == per_joint["r_upper_arm"] == 3
    assert per_joint["l_forearm"] == per_joint["l_shank"] == per_joint["l_foot"] == 1
    assert per_joint["l_thigh"] == 3
    # every segment's bounding joints are canonical, parents exist and come first
    for i, s in enumerate(sk.SEGMENTS):
        assert s.proximal in sk.JOINT_INDEX and all(d in sk.JOINT_INDEX for d in s.distal)
        if s.parent is not None:
            assert sk.SEGMENT_INDEX[s.parent] < i
    assert len(set(sk.DOF_NAMES)) == 29


def test_mirror_is_an_involution():
    for j in sk.JOINTS:
        assert sk.MIRROR[sk.MIRROR[j]] == j
    assert sk.MIRROR["l_knee"] == "r_knee"


def test_unknown_joint_named():
    with pytest.raises(UnknownJointError, match="'l_kne'"):
        sk.joint_index("l_kne")


def _tracks(F=5, joints=("pelvis", "l_knee", "r_knee")):
    rng = np.random.default_rng(0)
    xy = rng.uniform(0, 500, (F, len(joints), 2))
    vis = np.ones((F, len(joints)), bool)
    return Tracks2D(xy=xy, visible=vis, confidence=vis.astype(float), fps=30,
                    image_size=(640, 480), joints=joints, source="t.csv")


def test_tracks_missing_and_roundtrip(tmp_path):
    t = _tracks()
    assert "head" in t.missing and "pelvis" not in t.missing
    t.save_npz(tmp_path / "t.npz")
    u = Tracks2D.load_npz(tmp_path / "t.npz")
    np.testing.assert_array_equal(u.xy, t.xy)  # exact: lossless npz
    assert u.joints == t.joints and u.image_size == (640, 480) and u.fps == 30


@pytest.mark.parametrize("kwargs, err, match", [
    (dict(joints=("pelvis", "l_knee", "l_knee")), UnknownJointError, "duplicate"),
    (dict(joints=("pelvis", "l_knee", "knee")), UnknownJointError, "'knee'"),
    (dict(joints=("l_knee", "pelvis", "r_knee")), UnknownJointError, "canonical order"),
    (dict(F=1), InvalidValueError, "at least 2 frames"),
])
def test_tracks_bad(kwargs, err, match):
    with pytest.raises(err, match=match):
        _tracks(**kwargs)


def test_tracks_visible_nan_is_an_error_naming_frame_and_joint():
    t = _tracks()
    xy = t.xy.copy()
    xy[3, 1, 0] = np.nan
    with pytest.raises(InvalidValueError, match=r"frame 3.*'l_knee'"):
        Tracks2D(xy=xy, visible=t.visible, confidence=t.confidence, fps=30,
                 image_size=(1, 1), joints=t.joints)
    vis = t.visible.copy()
    vis[3, 1] = False  # the same NaN is fine once masked as an occlusion
    Tracks2D(xy=xy, visible=vis, confidence=t.confidence, fps=30, image_size=(1, 1),
             joints=t.joints)


def test_tracks_shape_error_message():
    with pytest.raises(ShapeError, match=r"\(F, J, 2\), got \(120, 17\)"):
        Tracks2D(xy=np.zeros((120, 17)), visible=np.ones((120, 17)), confidence=np.ones((120, 17)),
                 fps=30, image_size=(1, 1), joints=sk.JOINTS[:17])


def test_motion_roundtrip_with_plates_and_events(tmp_path):
    rng = np.random.default_rng(1)
    pos = rng.normal(size=(10, 3, 3))
    plate = ForcePlate(force=rng.normal(size=(40, 3)), cop=rng.normal(size=(40, 3)),
                       moment=rng.normal(size=(40, 3)), rate=120.0, name="right",
                       corners=np.zeros((4, 3)))
    m = Motion3D(positions=pos, fps=30, joints=("pelvis", "l_hip", "r_hip"), source="x.bvh",
                 force_plates=(plate,), events=(Event("Foot Strike", 0.25, "Left"),), time0=0.4)
    m.save_npz(tmp_path / "m.npz")
    u = Motion3D.load_npz(tmp_path / "m.npz")
    np.testing.assert_array_equal(u.positions, m.positions)
    np.testing.assert_array_equal(u.force_plates[0].force, plate.force)
    assert u.force_plates[0].name == "right" and u.force_plates[0].rate == 120.0
    assert u.events == m.events and u.time0 == 0.4
    np.testing.assert_allclose(u.time[:2], [0.4, 0.4 + 1 / 30])  # float arithmetic only


def test_motion_resample_linear():
    t = np.arange(13) / 120.0
    pos = np.stack([t, 2 * t, np.ones_like(t)], axis=1)[:, None, :]
    m = Motion3D(positions=pos, fps=120, joints=("pelvis",))
    r = m.resample(30)
    assert r.n_frames == 4 and r.fps == 30
    np.testing.assert_allclose(r.positions[:, 0, 0], np.arange(4) / 30, atol=1e-12)


def test_npz_kind_and_version_checked(tmp_path):
    _tracks().save_npz(tmp_path / "t.npz")
    with pytest.raises(InputFormatError, match="expected 'Motion3D'"):
        Motion3D.load_npz(tmp_path / "t.npz")
    (tmp_path / "bad.npz").write_bytes(b"not a zip")
    with pytest.raises(InputFormatError, match="bad.npz"):
        Tracks2D.load_npz(tmp_path / "bad.npz")
