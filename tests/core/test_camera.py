"""Camera path recovery (core.camera): exact on noise-free data, graceful under noise."""
from pathlib import Path

import numpy as np
import pytest

from core.camera import (camera_path_errors, look_at, nominal_focal_px, project_points,
                         recover_camera_path)
from core.errors import CancelledError, InvalidValueError, ShapeError, SolverError
from core.result import CameraPath
from core.types import Motion3D, Tracks2D

ROOT = Path(__file__).resolve().parents[2]
WALK = ROOT / "sample_data" / "mocap" / "walking" / "07_01.npz"
SIZE = (1920, 1080)
FOCAL = 1000.0


@pytest.fixture(scope="module")
def walk():
    m = Motion3D.load_npz(WALK)
    assert np.isfinite(m.positions).all()
    return m


# ------------------------------------------------------------------ synthetic cameras
def random_eyes(X, rng, *, moving, dist=(3.0, 10.0), elev=(-10.0, 30.0)):
    """Camera centres up to 10 m from the subject (Sec. 6.2.4): fixed, or on a random path."""
    F = len(X)
    centre = X.reshape(-1, 3).mean(0)
    el_lo, el_hi = np.deg2rad(elev)

    def point(az, el, d):
        return centre + np.asarray(d)[..., None] * np.stack(
            [np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], -1)

    if not moving:
        return np.repeat(point(rng.uniform(0, 2 * np.pi), rng.uniform(el_lo, el_hi),
                               rng.uniform(*dist))[None], F, 0)
    t = np.linspace(0, 1, F)
    az = rng.uniform(0, 2 * np.pi) + rng.uniform(-1.5, 1.5) * t \
        + 0.2 * np.sin(2 * np.pi * rng.uniform(0.5, 2) * t + rng.uniform(0, 6))
    el = np.clip(rng.uniform(el_lo, el_hi) + rng.uniform(-0.2, 0.2) * t, el_lo, el_hi)
    d0, d1 = rng.uniform(*dist, size=2)
    return point(az, el, d0 + (d1 - d0) * t)


def weak_tracks(X, joints, eyes, *, noise_frac=0.0, rng=None, fps=60.0, focal=FOCAL,
                visible=None, size=SIZE):
    """Weak perspective as the paper's evaluation: x = (f / d) R[:2] (X - target) + c."""
    target = X.mean(1)
    R = look_at(eyes, target)
    s = focal / np.linalg.norm(target - eyes, axis=1)
    Y = np.einsum("fij,fkj->fki", R, X - target[:, None])
    xy = s[:, None, None] * Y[..., :2] + np.array(size) / 2.0
    if noise_frac:
        height = X[..., 2].max() - X[..., 2].min()
        xy = xy + rng.normal(0, 1, xy.shape) * (noise_frac * height * s)[:, None, None]
    vis = np.ones(xy.shape[:2], bool) if visible is None else visible
    xy = np.where(vis[..., None], xy, np.nan)
    tr = Tracks2D(xy=xy, visible=vis, confidence=vis.astype(float), fps=fps, image_size=size,
                  joints=joints, source="synthetic-weak")
    return tr, R, s


def persp_tracks(X, joints, eyes, *, focal=FOCAL, noise_frac=0.0, rng=None, fps=60.0):
    R = look_at(eyes, X.mean(1))
    focal = np.broadcast_to(np.asarray(focal, float), (len(X),))
    Y = np.einsum("fij,fkj->fki", R, X - eyes[:, None])
    assert (Y[..., 2] > 0.5).all()
    xy = focal[:, None, None] * Y[..., :2] / Y[..., 2:] + np.array(SIZE) / 2.0
    if noise_frac:
        height = X[..., 2].max() - X[..., 2].min()
        s = focal / np.linalg.norm(X.mean(1) - eyes, axis=1)
        xy = xy + rng.normal(0, 1, xy.shape) * (noise_frac * height * s)[:, None, None]
    vis = np.ones(xy.shape[:2], bool)
    tr = Tracks2D(xy=xy, visible=vis, confidence=vis.astype(float), fps=fps, image_size=SIZE,
                  joints=joints, source="synthetic-perspective")
    return tr, R


def truth_path(eyes, R):
    F = len(eyes)
    return CameraPath(position=eyes, rotation=R, model="weak_perspective", scale=np.ones(F),
                      focal_px=np.full(F, np.nan), image_size=SIZE, residual_px=np.zeros(F))


# ------------------------------------------------------------------------ exactness
@pytest.mark.parametrize("moving", [False, True])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_weak_perspective_exact_on_noise_free_paths(walk, moving, seed):
    rng = np.random.default_rng(seed)
    X = walk.positions
    eyes = random_eyes(X, rng, moving=moving)
    tr, R, s = weak_tracks(X, walk.joints, eyes)
    cam = recover_camera_path(X, tr, smooth=0.0, focal_px=FOCAL)
    assert cam.model == "weak_perspective"  # BIC: the extra focal buys nothing on affine data
    err = camera_path_errors(cam, truth_path(eyes, R))
    # noise-free data: only float rounding remains (1e-9 m at up to 10 m)
    assert err["position_max_m"] < 1e-9 and err["angle_deg"] < 1e-9 and err["rotation_deg"] < 1e-9
    np.testing.assert_allclose(cam.scale, s, rtol=1e-12)  # exact scale, px per m
    np.testing.assert_allclose(cam.rotation @ np.swapaxes(cam.rotation, 1, 2),
                               np.broadcast_to(np.eye(3), cam.rotation.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(cam.rotation), 1.0, atol=1e-12)  # proper
    assert np.nanmax(cam.residual_px) < 1e-8 and np.isnan(cam.focal_px).all()


@pytest.mark.parametrize("moving", [False, True])
@pytest.mark.parametrize("seed", [0, 1])
def test_perspective_exact_on_noise_free_paths(walk, moving, seed):
    rng = np.random.default_rng(10 + seed)
    X = walk.positions
    eyes = random_eyes(X, rng, moving=moving, dist=(2.5, 6.0))
    tr, R = persp_tracks(X, walk.joints, eyes, focal=1400.0)
    cam = recover_camera_path(X, tr, smooth=0.0)
    assert cam.model == "perspective"
    err = camera_path_errors(cam, truth_path(eyes, R))
    assert err["position_max_m"] < 1e-8 and err["angle_deg"] < 1e-8  # rounding only
    np.testing.assert_allclose(cam.focal_px, 1400.0, rtol=1e-10)
    reproj = project_points(cam, X)
    np.testing.assert_allclose(reproj, tr.xy, atol=1e-7)  # pixels; rounding only


def test_perspective_with_zoom_recovers_per_frame_focal(walk):
    rng = np.random.default_rng(5)
    X = walk.positions[:60]
    eyes = random_eyes(X, rng, moving=True, dist=(2.5, 5.0))
    focal = np.linspace(900.0, 1800.0, len(X))
    tr, R = persp_tracks(X, walk.joints, eyes, focal=focal)
    cam = recover_camera_path(X, tr, model="perspective", zoom=True, smooth=0.0)
    np.testing.assert_allclose(cam.focal_px, focal, rtol=1e-8)  # noise-free: exact
    err = camera_path_errors(cam, truth_path(eyes, R))
    assert err["position_max_m"] < 1e-7


def test_forced_weak_model_on_perspective_data_is_approximate(walk):
    X = walk.positions[:40]
    eyes = random_eyes(X, np.random.default_rng(3), moving=False, dist=(3.0, 3.0))
    tr, R = persp_tracks(X, walk.joints, eyes)
    cam = recover_camera_path(X, tr, model="weak_perspective", smooth=0.0, focal_px=FOCAL)
    assert cam.model == "weak_perspective"
    assert np.nanmean(cam.residual_px) > 0.5  # a real perspective effect at 3 m is not affine
    assert camera_path_errors(cam, truth_path(eyes, R))["angle_deg"] < 5.0


# ---------------------------------------------------------------------------- noise
def _mean_errors(walk, noise, seeds, moving, smooth=0.1):
    out = []
    for seed in seeds:
        rng = np.random.default_rng(100 + seed)
        X = walk.positions
        eyes = random_eyes(X, rng, moving=moving)
        tr, R, _ = weak_tracks(X, walk.joints, eyes, noise_frac=noise, rng=rng)
        cam = recover_camera_path(X, tr, focal_px=FOCAL, smooth=smooth)
        e = camera_path_errors(cam, truth_path(eyes, R))
        out.append((e["position_m"], e["angle_deg"]))
    return np.mean(out, axis=0)


def test_noise_degrades_gracefully(walk):
    seeds = range(4)
    e1 = _mean_errors(walk, 0.01, seeds, moving=True)
    e2 = _mean_errors(walk, 0.02, seeds, moving=True)
    print(f"\nweak-perspective moving paths, true 3D: 1 % noise {e1[0]:.3f} m {e1[1]:.2f} deg; "
          f"2 % noise {e2[0]:.3f} m {e2[1]:.2f} deg")
    # the targets (0.3 m, 5 deg) hold with the true 3D at 1-2 % of body height
    assert e1[0] < 0.3 and e1[1] < 5.0 and e2[0] < 0.3 and e2[1] < 5.0
    assert e1[0] > 1e-4 and e1[1] > 1e-3  # the noise is really there
    assert e2[0] > e1[0] and e2[1] > e1[1]  # twice the noise, larger errors (same seeds)


def test_smoothing_reduces_noise_on_a_static_camera(walk):
    raw = _mean_errors(walk, 0.02, range(2), moving=False, smooth=0.0)
    smooth = _mean_errors(walk, 0.02, range(2), moving=False, smooth=0.3)
    assert smooth[0] < 0.7 * raw[0] and smooth[1] < 0.7 * raw[1]


def test_smoothing_keeps_linear_motion_and_constant_pan_exact(walk):
    """Local linear smoothing: a dolly at constant velocity and a constant-rate pan survive."""
    X = walk.positions[:90]
    F = len(X)
    t = np.arange(F) / 60.0
    eyes = X.reshape(-1, 3).mean(0) + np.array([6.0, 0.0, 0.5]) + np.outer(t, [0.0, 1.2, 0.0])
    yaw = np.deg2rad(20.0) * t  # constant-rate pan about the vertical
    base = look_at(eyes[:1], X.reshape(-1, 3).mean(0)[None])[0]
    Rz = np.stack([np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0],
                             [0, 0, 1]]) for a in yaw])
    R = base @ np.swapaxes(Rz, 1, 2)  # world-to-camera of a camera yawing by +yaw
    Y = np.einsum("fij,fkj->fki", R, X - eyes[:, None])
    xy = FOCAL * Y[..., :2] / Y[..., 2:] + np.array(SIZE) / 2
    vis = np.ones((F, X.shape[1]), bool)
    tr = Tracks2D(xy=xy, visible=vis, confidence=vis * 1.0, fps=60.0, image_size=SIZE,
                  joints=walk.joints)
    cam = recover_camera_path(X, tr, model="perspective", smooth=0.25)
    err = camera_path_errors(cam, truth_path(eyes, R))
    # the smoother is exact for these paths up to the curvature of SO(3) (none for one axis)
    assert err["position_max_m"] < 1e-8 and err["rotation_deg"] < 1e-8


# ------------------------------------------------------------------- degenerate frames
def test_degenerate_frames_are_interpolated_and_flagged(walk):
    rng = np.random.default_rng(7)
    X = walk.positions[:50]
    eyes = random_eyes(X, rng, moving=False)
    vis = np.ones(X.shape[:2], bool)
    vis[10:13, 3:] = False  # 3 visible points: too few for any camera
    vis[0, 2:] = False      # the first frame too (held from its neighbour)
    tr, R, _ = weak_tracks(X, walk.joints, eyes, visible=vis)
    Xw = X.copy()
    Xw[30] = X[30] * np.array([1.0, 1.0, 0.0])  # coplanar 3D points in frame 30
    cam = recover_camera_path(Xw, tr, smooth=0.0, focal_px=FOCAL)
    bad = np.zeros(len(X), bool)
    bad[[0, 10, 11, 12, 30]] = True
    assert np.isnan(cam.residual_px[bad]).all() and np.isfinite(cam.residual_px[~bad]).all()
    # the camera does not move, so interpolating its position is exact (rounding only)
    np.testing.assert_allclose(cam.position, eyes, atol=1e-8)
    # it pans to follow the walker: fitted frames are exact, interpolated ones close
    e_good = camera_path_errors(_frames(cam, ~bad), truth_path(eyes[~bad], R[~bad]))
    e_bad = camera_path_errors(_frames(cam, bad), truth_path(eyes[bad], R[bad]))
    assert e_good["rotation_deg"] < 1e-8 and 1e-6 < e_bad["rotation_deg"] < 0.5


def _frames(cam, sel):
    return type("P", (), {"positions": cam.position[sel], "rotations": cam.rotation[sel]})()


def test_no_usable_frame_raises(walk):
    X = walk.positions[:5]
    vis = np.zeros(X.shape[:2], bool)
    vis[:, :3] = True
    tr, _, _ = weak_tracks(X, walk.joints, random_eyes(X, np.random.default_rng(0),
                                                       moving=False), visible=vis)
    with pytest.raises(SolverError, match="no frame has 4"):
        recover_camera_path(X, tr)
    vis[:, :5] = True
    tr5 = Tracks2D(xy=np.where(vis[..., None], np.nan_to_num(tr.xy), np.nan), visible=vis,
                   confidence=vis * 1.0, fps=60.0, image_size=SIZE, joints=walk.joints)
    with pytest.raises(SolverError, match="no frame has 6"):
        recover_camera_path(X, tr5, model="perspective")
    assert recover_camera_path(X, tr5).model == "weak_perspective"  # auto falls back


def test_occlusion_and_subset_of_joints(walk):
    rng = np.random.default_rng(11)
    X = walk.positions
    eyes = random_eyes(X, rng, moving=True)
    vis = rng.random(X.shape[:2]) > 0.3  # 30 % occluded
    tr, R, _ = weak_tracks(X, walk.joints, eyes, visible=vis)
    sub = tr.select([j for j in walk.joints if not j.endswith(("heel", "toe"))])
    cam = recover_camera_path(X, sub, joints=walk.joints, smooth=0.0, focal_px=FOCAL)
    good = np.isfinite(cam.residual_px)
    assert good.mean() > 0.9
    err = np.linalg.norm(cam.position - eyes, axis=1)
    assert err[good].max() < 1e-8  # noise-free: every fitted frame is exact
    assert err.max() < 0.2  # interpolated frames of a smooth path stay close


def test_unknown_image_size_sets_principal_point(walk):
    X = walk.positions[:30]
    eyes = random_eyes(X, np.random.default_rng(2), moving=False)
    tr, R, _ = weak_tracks(X, walk.joints, eyes)
    tr0 = Tracks2D(xy=tr.xy, visible=tr.visible, confidence=tr.confidence, fps=60.0,
                   image_size=(0, 0), joints=tr.joints)
    cam = recover_camera_path(X, tr0, smooth=0.0, focal_px=FOCAL)
    assert cam.principal_point is not None and cam.image_size == (0, 0)
    np.testing.assert_allclose(project_points(cam, X), tr.xy, atol=1e-8)  # still reprojects
    assert camera_path_errors(cam, truth_path(eyes, R))["rotation_deg"] < 1e-8


# --------------------------------------------------------------------- the API edges
def test_project_points_matches_the_explicit_formulas(walk):
    X = walk.positions[:4]
    eyes = random_eyes(X, np.random.default_rng(4), moving=True)
    R = look_at(eyes, X.mean(1))
    cam = CameraPath(position=eyes, rotation=R, model="perspective", scale=np.ones(4),
                     focal_px=np.full(4, 800.0), image_size=(640, 480), residual_px=np.zeros(4))
    Y = np.einsum("fij,fkj->fki", R, X - eyes[:, None])
    np.testing.assert_allclose(project_points(cam, X), 800 * Y[..., :2] / Y[..., 2:]
                               + [320, 240], atol=1e-9)
    weak = CameraPath(position=eyes, rotation=R, model="weak_perspective",
                      scale=np.full(4, 50.0), focal_px=np.full(4, np.nan),
                      image_size=(640, 480), residual_px=np.zeros(4))
    np.testing.assert_allclose(project_points(weak, X), 50 * Y[..., :2] + [320, 240],
                               atol=1e-9)


def test_camera_path_errors_hand_made():
    F = 4
    pos = np.zeros((F, 3))
    R = np.broadcast_to(np.eye(3), (F, 3, 3))
    a = np.pi / 2
    yaw = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    est = type("P", (), {"positions": pos + [3.0, 4.0, 0.0],
                         "rotations": np.broadcast_to(yaw, (F, 3, 3))})()
    truth = CameraPath(position=pos, rotation=R, model="weak_perspective", scale=np.ones(F),
                       focal_px=np.ones(F), image_size=(1, 1), residual_px=np.ones(F))
    e = camera_path_errors(est, truth)
    np.testing.assert_allclose(e["position_m"], 5.0)   # 3-4-5
    np.testing.assert_allclose(e["angle_deg"], 0.0, atol=1e-12)  # yaw keeps the z axis
    np.testing.assert_allclose(e["rotation_deg"], 90.0)
    tilt = np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0.0]])
    est2 = type("P", (), {"positions": pos, "rotations": np.broadcast_to(tilt, (F, 3, 3))})()
    np.testing.assert_allclose(camera_path_errors(est2, truth)["angle_deg"], 90.0)
    # X_truth = yaw X_est + t: the camera turns by yaw^T and yaw (3, 4, 0) = (-4, 3, 0)
    e3 = camera_path_errors(est, truth, transform=(yaw, np.array([4.0, -3.0, 0.0])))
    np.testing.assert_allclose(e3["position_m"], 0.0, atol=1e-12)
    np.testing.assert_allclose(e3["rotation_deg"], 0.0, atol=1e-6)
    with pytest.raises(ShapeError):
        camera_path_errors(est, CameraPath(pos[:2], R[:2], "weak_perspective", np.ones(2),
                                           np.ones(2), (1, 1), np.ones(2)))


def test_bad_inputs(walk):
    X = walk.positions[:10]
    tr, _, _ = weak_tracks(X, walk.joints, random_eyes(X, np.random.default_rng(0),
                                                       moving=False))
    with pytest.raises(InvalidValueError, match="model"):
        recover_camera_path(X, tr, model="orthographic")
    with pytest.raises(InvalidValueError, match="smooth"):
        recover_camera_path(X, tr, smooth=-1)
    with pytest.raises(InvalidValueError, match="focal"):
        recover_camera_path(X, tr, focal_px=0.0)
    with pytest.raises(ShapeError, match="frames"):
        recover_camera_path(walk.positions[:9], tr)
    with pytest.raises(ShapeError, match=r"\(F, J, 3\)"):
        recover_camera_path(X[..., :2], tr)
    with pytest.raises(ShapeError, match="joints="):
        recover_camera_path(X[:, :7], tr)
    with pytest.raises(InvalidValueError, match="Tracks2D"):
        recover_camera_path(X, tr.xy)


def test_progress_and_cancel(walk):
    X = walk.positions[:10]
    tr, _, _ = weak_tracks(X, walk.joints, random_eyes(X, np.random.default_rng(0),
                                                       moving=False))
    seen = []
    recover_camera_path(X, tr, progress=lambda f, m: seen.append((f, m)))
    assert seen[0][0] == 0.0 and seen[-1][0] == 1.0
    assert all(b[0] >= a[0] for a, b in zip(seen, seen[1:]))
    with pytest.raises(CancelledError):
        recover_camera_path(X, tr, should_cancel=lambda: True)


def test_nominal_focal():
    np.testing.assert_allclose(nominal_focal_px((1920, 1080)), 960 / np.tan(np.pi / 6))
    np.testing.assert_allclose(nominal_focal_px((0, 0)), 1000.0, rtol=1e-4)


# ------------------------------------------------------------ the paper-style numbers
def test_walking_clip_random_weak_paths_report(walk):
    """Sec. 6.2.4 protocol with the true 3D: random weak-perspective paths up to 10 m,
    noise 1-2 % of body height.  Prints the numbers; asserts the issue's targets."""
    rng = np.random.default_rng(2017)
    X = walk.positions
    res = []
    for i in range(12):
        eyes = random_eyes(X, rng, moving=bool(i % 2))
        noise = rng.uniform(0.01, 0.02)
        tr, R, _ = weak_tracks(X, walk.joints, eyes, noise_frac=noise, rng=rng)
        cam = recover_camera_path(X, tr, focal_px=FOCAL)
        e = camera_path_errors(cam, truth_path(eyes, R))
        res.append((e["position_m"], e["angle_deg"], cam.model == "weak_perspective"))
    res = np.array(res)
    print(f"\n07_01, 12 random weak paths (6 static, 6 moving), 1-2 % noise: "
          f"position {res[:, 0].mean():.3f} m, viewing angle {res[:, 1].mean():.2f} deg, "
          f"weak model chosen {int(res[:, 2].sum())}/12")
    assert res[:, 0].mean() < 0.3 and res[:, 1].mean() < 5.0
    assert res[:, 2].sum() >= 11  # BIC picks the true model (at most one slip in 12)


# ----------------------------------------------- model choice with the 3D's own errors
def _inexact(X, rng, size=0.03):
    """X with a smooth, structured error of a few cm per joint, as a reconstruction has."""
    F, J, _ = X.shape
    t = np.linspace(0.0, 1.0, F)[:, None, None]
    return X + size * (rng.normal(size=(1, J, 3)) + t * rng.normal(size=(1, J, 3)))


def test_auto_keeps_a_fixed_focal_when_the_3d_is_not_exact(walk):
    """With the 3D off by a few cm the free focal runs off along the focal / distance
    ambiguity; auto compares the weak model with the perspective one at the nominal focal
    (equal parameter counts) and does not estimate the focal."""
    f_nom = nominal_focal_px(SIZE)
    rng = np.random.default_rng(21)
    X = walk.positions
    est_pos, auto_pos, models = [], [], []
    for i in range(6):
        eyes = random_eyes(X, rng, moving=bool(i % 2))
        if i < 3:
            tr, R, _ = weak_tracks(X, walk.joints, eyes, focal=f_nom)
        else:
            tr, R = persp_tracks(X, walk.joints, eyes, focal=f_nom)
        Xe = _inexact(X, rng)
        auto = recover_camera_path(Xe, tr)
        est = recover_camera_path(Xe, tr, model="perspective")
        models.append(auto.model)
        if auto.model == "perspective":
            np.testing.assert_allclose(auto.focal_px, f_nom)   # the nominal one, fixed
        assert abs(np.log(np.median(est.focal_px) / f_nom)) > 0.1   # the free focal is off
        auto_pos.append(camera_path_errors(auto, truth_path(eyes, R))["position_m"])
        est_pos.append(camera_path_errors(est, truth_path(eyes, R))["position_m"])
    print(f"\n3D off by ~3 cm: camera position auto {np.mean(auto_pos):.2f} m, estimated "
          f"focal {np.mean(est_pos):.2f} m; models {models}")
    assert np.mean(auto_pos) < 0.5 * np.mean(est_pos)
    assert models[:3].count("weak_perspective") >= 2 and models[3:].count("perspective") >= 2


def test_a_known_focal_is_kept_fixed(walk):
    rng = np.random.default_rng(12)
    X = walk.positions[:60]
    eyes = random_eyes(X, rng, moving=True, dist=(2.5, 6.0))
    tr, R = persp_tracks(X, walk.joints, eyes, focal=1400.0)
    for model in ("perspective", "auto"):
        cam = recover_camera_path(X, tr, model=model, focal_px=1400.0, smooth=0.0)
        assert cam.model == "perspective"
        np.testing.assert_allclose(cam.focal_px, 1400.0)
        err = camera_path_errors(cam, truth_path(eyes, R))
        assert err["position_max_m"] < 1e-8 and err["angle_deg"] < 1e-8   # exact
    # a wrong known focal is not corrected: the camera sits at the distance it implies
    cam = recover_camera_path(X, tr, model="perspective", focal_px=1000.0, smooth=0.0)
    np.testing.assert_allclose(cam.focal_px, 1000.0)
    assert camera_path_errors(cam, truth_path(eyes, R))["position_m"] > 0.3
