"""Camera path recovery from known 2D-3D correspondences (Sec. 5, last paragraph; Sec. 6.2.4).

Once the physical simulation has given the body's 3D joints *with* global translation, every
frame is a classic resection problem: the 2D tracks and the 3D joints are known correspondences,
so the camera of each frame can be calibrated.  Pure numpy, batched over frames.

Camera models (world frame Z up; camera frame x right, y down, z forward = OpenCV)
----------------------------------------------------------------------------------
``weak_perspective``
    ``x = s R[:2] (X - C) + c`` with ``s`` pixels per metre, ``R`` the world-to-camera rotation,
    ``C`` the camera centre, ``c`` the principal point.  Fit: the affine 2x4 camera by linear
    least squares (exact, the offset decouples after centring), the nearest *scaled orthonormal*
    2x3 matrix (SVD: ``U V^T`` times the mean singular value; the third row is ``r1 x r2``, so
    ``R`` is exactly a proper rotation), then Gauss-Newton / Levenberg-Marquardt on the
    reprojection error over ``(rotation, log s, offset)``.

    A weak-perspective camera has no depth: only ``f / distance`` is observable.  The depth is
    fixed by a *nominal focal length* ``f`` (``focal_px``; default :func:`nominal_focal_px`, a
    60 degree horizontal field of view): the camera sits on its viewing axis at the distance
    ``f / s`` from the reference point ``X_ref`` (the mean of all joints of the frame, the depth
    a weak-perspective camera is the linearisation about), and its lateral position is where the
    principal point ``c`` looks: ``C = R^T [(c - o) / s, r3 . X_ref - f / s]`` for the fitted
    offset ``o``.  Position errors in depth therefore scale with the error of the nominal focal.

``perspective``
    ``x = f (R (X - C))[:2] / (R (X - C))[2] + c``: square pixels, no skew, the principal
    point at the image centre.  Fit: normalised DLT (Hartley: 2D points centred and scaled to a
    mean distance of sqrt 2, 3D points to sqrt 3) with >= 6 points, decomposition of ``P = K [R|t]``
    by Gram-Schmidt of the rows of ``P[:, :3]`` from the bottom (an RQ decomposition), then
    Levenberg-Marquardt over ``(rotation, C, log f)``.  The focal is *shared by the clip* by
    default (one value, solved jointly with all frames by eliminating the per-frame blocks:
    a Schur complement); ``zoom=True`` fits one focal per frame.

``perspective`` at a known focal
    The same model with ``f`` fixed (``focal_px``, or the nominal focal): Levenberg-Marquardt
    over ``(rotation, C)`` per frame from the weak-perspective fit placed at that focal.  With
    ``model="perspective"`` it is used when ``focal_px`` is given.

``auto`` (default)
    The weak-perspective model and the perspective model at the nominal (or given) focal have
    the same 6 parameters per frame, so the one with the lower residual wins.  The focal is
    estimated (one per clip, or per frame with ``zoom``) only when ``focal_px`` is not given and
    that divides the residual sum of squares by :data:`FOCAL_GAIN` (2) or more, and the fit
    does not run to its upper bound: the 3D a reconstruction gives is not exact, and the
    residual its errors leave lets the focal run off along the focal / distance ambiguity.
    Measured on seven held-out walking reconstructions (final error 0.28 m), 42 moving camera
    paths each projected by weak and by full perspective (true focal 1663 px): the estimated
    focal came out at 680-13700 px and put the camera 3.3 m (perspective data) and 10.3 m
    (weak-perspective data) off on average, against 0.86-0.91 m for either fixed-focal model;
    it cut the residual by 22 % at most (median 6 %), where with the true 3D it removes all of
    it.  (Before, a per-clip BIC chose between the weak model and the estimated focal; it
    assumes independent residuals, which the 3D's errors are not, and picked the estimated
    focal on 11 of the 42 weak-perspective paths.)

Degenerate frames (fewer than 4 visible points for weak perspective / 6 for perspective, or
visible 3D points that are coplanar or collinear) are interpolated from their neighbours
(position linearly, rotation along the geodesic, scale / focal in log) and flagged with
``residual_px = NaN``.  No usable frame at all raises :class:`SolverError`.

Smoothing (``smooth`` = Gaussian standard deviation in seconds, 0 = off) is a local *linear*
regression in time with Gaussian weights, so constant-velocity paths and pans are not biased
(not even at the clip's ends): positions and log scale / log focal directly, rotations in the
tangent space of SO(3) at each frame (``log(R_f^T R_g)``), then mapped back by the exponential:
no Euler angles anywhere.  The returned ``residual_px`` is the RMS point distance (pixels) of
the *returned* (smoothed) camera over the visible joints of each frame.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Dict, Optional, Sequence, Tuple

import numpy as np

from .errors import CancelledError, InvalidValueError, ShapeError, SolverError
from .result import CameraPath
from .skeleton import JOINTS
from .types import Tracks2D

__all__ = [
    "recover_camera_path",
    "project_points",
    "camera_path_errors",
    "nominal_focal_px",
    "look_at",
]

MODELS = ("auto", "weak_perspective", "perspective")
#: Minimum visible correspondences per frame.
MIN_POINTS = {"weak_perspective": 4, "perspective": 6}
#: Smallest / largest singular value of the centred visible 3D points below which a frame's
#: points count as coplanar (or collinear).
PLANARITY_TOL = 1e-3
#: ``model="auto"`` estimates the focal only when that divides the residual sum of squares by
#: at least this factor (see the module docstring).
FOCAL_GAIN = 2.0
_EPS = 1e-12

Progress = Optional[Callable[[float, str], None]]
Cancel = Optional[Callable[[], bool]]


# ------------------------------------------------------------------------- SO(3) helpers
def _skew(v: np.ndarray) -> np.ndarray:
    """(..., 3) -> (..., 3, 3) cross-product matrices."""
    z = np.zeros(v.shape[:-1])
    return np.stack([np.stack([z, -v[..., 2], v[..., 1]], -1),
                     np.stack([v[..., 2], z, -v[..., 0]], -1),
                     np.stack([-v[..., 1], v[..., 0], z], -1)], -2)


def _so3_exp(w: np.ndarray) -> np.ndarray:
    """Rodrigues: (..., 3) rotation vectors -> (..., 3, 3)."""
    th = np.linalg.norm(w, axis=-1)[..., None, None]
    K = _skew(w)
    small = th < 1e-8
    ths = np.where(small, 1.0, th)
    a = np.where(small, 1.0 - th ** 2 / 6.0, np.sin(ths) / ths)
    b = np.where(small, 0.5 - th ** 2 / 24.0, (1.0 - np.cos(ths)) / ths ** 2)
    return np.eye(3) + a * K + b * (K @ K)


def _so3_log(R: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotations -> (..., 3) rotation vectors (angle in [0, pi])."""
    tr = np.clip((np.trace(R, axis1=-2, axis2=-1) - 1.0) / 2.0, -1.0, 1.0)
    th = np.arccos(tr)
    v = np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0],
                  R[..., 1, 0] - R[..., 0, 1]], -1)
    s = np.sin(th)
    small = th < 1e-6
    out = np.where(small[..., None], 0.5 * v, v * (th / np.where(small, 1.0, 2.0 * s))[..., None])
    near_pi = th > np.pi - 1e-4
    if np.any(near_pi):  # axis from the symmetric part: R = 2 a a^T - I at pi
        Rp = R[near_pi]
        B = (Rp + np.eye(3)) / 2.0
        k = np.argmax(np.diagonal(B, axis1=-2, axis2=-1), axis=-1)
        a = B[np.arange(len(k)), :, k]
        a /= np.linalg.norm(a, axis=-1, keepdims=True)
        sgn = np.sign(np.einsum("ni,ni->n", a, v[near_pi]))
        sgn = np.where(sgn == 0, 1.0, sgn)
        out[near_pi] = a * (sgn * th[near_pi])[:, None]
    return out


def _project_so3(M: np.ndarray) -> np.ndarray:
    """Nearest proper rotation (Frobenius) to each (..., 3, 3) matrix."""
    u, _, vt = np.linalg.svd(M)
    d = np.sign(np.linalg.det(u @ vt))
    d = np.where(d == 0, 1.0, d)
    u = u.copy()
    u[..., :, 2] *= d[..., None]
    return u @ vt


def look_at(eye: np.ndarray, target: np.ndarray) -> np.ndarray:
    """(N, 3, 3) world-to-camera rotations of cameras at ``eye`` looking at ``target``.

    Camera x right (horizontal), y down, z forward; Z is world up.
    """
    eye = np.atleast_2d(np.asarray(eye, dtype=float))
    target = np.atleast_2d(np.asarray(target, dtype=float))
    fwd = target - eye
    fwd = fwd / np.linalg.norm(fwd, axis=1, keepdims=True)
    right = np.cross(fwd, [0.0, 0.0, 1.0])
    nr = np.linalg.norm(right, axis=1, keepdims=True)
    if (nr < 1e-9).any():
        raise InvalidValueError("camera looks straight up or down; 'right' is undefined")
    right = right / nr
    return np.stack([right, np.cross(fwd, right), fwd], axis=1)


def nominal_focal_px(image_size: Tuple[int, int], fov_deg: float = 60.0) -> float:
    """Focal length (pixels) of a ``fov_deg`` horizontal field of view for ``image_size``.

    Used to give a weak-perspective camera a depth.  Without an image size (``(0, 0)``) it is
    1000 px (a 60 degree view of a 1155 px wide image).
    """
    w = float(image_size[0]) if image_size and image_size[0] > 0 else 1154.7
    return 0.5 * w / np.tan(np.deg2rad(fov_deg) / 2.0)


# ----------------------------------------------------------------------------- projection
def _principal_point(cam: CameraPath) -> np.ndarray:
    if cam.principal_point is not None:
        return np.asarray(cam.principal_point, dtype=float)
    return np.asarray(cam.image_size, dtype=float) / 2.0


def project_points(camera: CameraPath, points: np.ndarray) -> np.ndarray:
    """Pixels of world points through a recovered camera path.

    Parameters
    ----------
    camera : CameraPath
    points : ndarray, shape (F, N, 3)
        World points per frame, m.

    Returns
    -------
    ndarray, shape (F, N, 2)
        Pixels (x right, y down).  NaN where a perspective camera sees a point behind it.
    """
    X = np.asarray(points, dtype=float)
    F = camera.position.shape[0]
    if X.ndim != 3 or X.shape[0] != F or X.shape[2] != 3:
        raise ShapeError(f"points must have shape ({F}, N, 3), got {X.shape}")
    c = _principal_point(camera)
    Y = np.einsum("fij,fkj->fki", camera.rotation, X - camera.position[:, None, :])
    if camera.model == "weak_perspective":
        return camera.scale[:, None, None] * Y[..., :2] + c
    if camera.model == "perspective":
        z = Y[..., 2:3]
        with np.errstate(divide="ignore", invalid="ignore"):
            out = camera.focal_px[:, None, None] * Y[..., :2] / z + c
        return np.where(z > 0, out, np.nan)
    raise InvalidValueError(f"unknown camera model {camera.model!r}; expected "
                            "'weak_perspective' or 'perspective'")


# --------------------------------------------------------------------- correspondences
@dataclass
class _Data:
    X: np.ndarray        # (F, K, 3) world points (0 where not usable)
    x: np.ndarray        # (F, K, 2) pixels (0 where not usable)
    w: np.ndarray        # (F, K) 1.0 where the correspondence is usable
    ref: np.ndarray      # (F, 3) depth reference: mean of all finite joints
    c: np.ndarray        # (2,) principal point
    n: np.ndarray        # (F,) usable points per frame
    nonplanar: np.ndarray  # (F,) bool


def _correspondences(world: np.ndarray, tracks: Tracks2D,
                     joints: Optional[Sequence[str]]) -> Tuple[_Data, Tuple[str, ...]]:
    world = np.asarray(world, dtype=float)
    src = tracks.source or None
    if world.ndim != 3 or world.shape[2] != 3:
        raise ShapeError(f"world_joints must have shape (F, J, 3), got {world.shape}")
    F, J, _ = world.shape
    if F != tracks.n_frames:
        raise ShapeError(f"world_joints has {F} frames, the tracks have {tracks.n_frames}",
                         path=src)
    if joints is None:
        if J == tracks.n_joints:
            joints = tracks.joints
        elif J == len(JOINTS):
            joints = JOINTS
        else:
            raise ShapeError(f"world_joints has {J} joints, the tracks {tracks.n_joints}; "
                             "pass joints= to say which", path=src)
    joints = tuple(joints)
    if len(joints) != J:
        raise ShapeError(f"{len(joints)} joint names for {J} world_joints columns")
    widx = {n: i for i, n in enumerate(joints)}
    pairs = [(widx[n], i) for i, n in enumerate(tracks.joints) if n in widx]
    if not pairs:
        raise InvalidValueError("the tracks and world_joints share no joint", path=src)
    wi = [p[0] for p in pairs]
    ti = [p[1] for p in pairs]
    X = world[:, wi]
    x = tracks.xy[:, ti]
    ok = tracks.visible[:, ti] & np.isfinite(X).all(axis=2) & np.isfinite(x).all(axis=2)
    w = ok.astype(float)
    X0 = np.where(ok[..., None], X, 0.0)
    x0 = np.where(ok[..., None], x, 0.0)
    fin = np.isfinite(world).all(axis=2)
    cnt = fin.sum(axis=1)
    ref = np.where(fin[..., None], world, 0.0).sum(axis=1) / np.maximum(cnt, 1)[:, None]
    ref = np.where((cnt > 0)[:, None], ref, np.nan)
    n = ok.sum(axis=1)
    # coplanarity of the usable 3D points per frame
    mean = (X0 * w[..., None]).sum(1) / np.maximum(n, 1)[:, None]
    Xc = (X0 - mean[:, None]) * w[..., None]
    sv = np.linalg.svd(Xc, compute_uv=False)  # (F, 3)
    nonplanar = (n >= 4) & (sv[:, 2] > PLANARITY_TOL * np.maximum(sv[:, 0], _EPS))
    ref = np.where(np.isfinite(ref), ref, mean)
    w_, h_ = tracks.image_size
    if w_ > 0 and h_ > 0:
        c = np.array([w_, h_], dtype=float) / 2.0
    else:  # no image size: the centre of the tracks' bounding box over the clip
        pts = tracks.xy[tracks.visible]
        c = (pts.min(axis=0) + pts.max(axis=0)) / 2.0 if len(pts) else np.zeros(2)
    return _Data(X0, x0, w, ref, c, n, nonplanar), joints


# ------------------------------------------------------------------ batched LM machinery
def _select(mask: np.ndarray, new: Dict[str, np.ndarray], old: Dict[str, np.ndarray]
            ) -> Dict[str, np.ndarray]:
    return {k: np.where(mask.reshape((-1,) + (1,) * (old[k].ndim - 1)), new[k], old[k])
            for k in old}


def _lm(state: Dict[str, np.ndarray], resid_jac, retract, cost_fn, *, frames: np.ndarray,
        shared: bool = False, n_iter: int = 50, tol: float = 1e-10) -> Dict[str, np.ndarray]:
    """Levenberg-Marquardt over independent per-frame problems (``frames`` selects them).

    ``resid_jac(state) -> r (F, M), J (F, M, P)``; ``retract(state, delta (F, P))``;
    ``cost_fn(state) -> (F,)`` (inf where the state is invalid).  With ``shared`` the last
    parameter is common to all selected frames: the per-frame blocks are eliminated (Schur
    complement) and the damping / acceptance is global.
    """
    sel = frames.astype(bool)
    cost = np.where(sel, cost_fn(state), 0.0)
    F = len(sel)
    lam = np.full(F, 1e-3)
    lam_g = 1e-3
    for _ in range(n_iter):
        r, J = resid_jac(state)
        r = np.where(sel[:, None], r, 0.0)
        J = np.where(sel[:, None, None], J, 0.0)
        Jt = np.swapaxes(J, 1, 2)
        H = Jt @ J
        g = (Jt @ r[..., None])[..., 0]
        P = H.shape[1]
        diag = np.diagonal(H, axis1=1, axis2=2) + 1e-9
        if not shared:
            A = H + (lam[:, None] * diag)[:, :, None] * np.eye(P)
            A[~sel] = np.eye(P)
            delta = -np.linalg.solve(A, g[..., None])[..., 0]
        else:
            Hpp = H[:, :-1, :-1] + (lam_g * diag[:, :-1])[:, :, None] * np.eye(P - 1)
            Hpp[~sel] = np.eye(P - 1)
            Hpf = H[:, :-1, -1]
            Hff = H[:, -1, -1] + lam_g * diag[:, -1]
            sol = np.linalg.solve(Hpp, np.stack([g[:, :-1], Hpf], axis=2))  # (F, P-1, 2)
            S = np.sum(np.where(sel, Hff - np.einsum("fp,fp->f", Hpf, sol[:, :, 1]), 0.0))
            rhs = -np.sum(np.where(sel, g[:, -1] - np.einsum("fp,fp->f", Hpf, sol[:, :, 0]),
                                   0.0))
            df = rhs / S if S > 0 else 0.0
            dp = -(sol[:, :, 0] + sol[:, :, 1] * df)
            delta = np.concatenate([dp, np.full((F, 1), df)], axis=1)
        delta = np.where(sel[:, None], delta, 0.0)
        new = retract(state, delta)
        new_cost = np.where(sel, cost_fn(new), 0.0)
        if not shared:
            acc = sel & (new_cost < cost)
            rel = np.where(acc, (cost - new_cost) / np.maximum(cost, _EPS), 0.0)
            state = _select(acc, new, state)
            cost = np.where(acc, new_cost, cost)
            lam = np.where(acc, lam * 0.3, np.minimum(lam * 10.0, 1e12))
            active = sel & ((acc & (rel > tol)) | (~acc & (lam < 1e12)))
            if not active.any():
                break
            step_small = np.abs(delta).max(axis=1) < 1e-13
            if np.all(step_small[sel] | ~active[sel]):
                break
        else:
            tot, new_tot = cost.sum(), new_cost.sum()
            if new_tot < tot:
                state, cost = new, new_cost
                lam_g *= 0.3
                if (tot - new_tot) / max(tot, _EPS) < tol:
                    break
            else:
                lam_g *= 10.0
                if lam_g > 1e12:
                    break
    return state


# ----------------------------------------------------------------------- weak perspective
def _weak_model(d: _Data, state):
    R, logs, o = state["R"], state["logs"], state["o"]
    s = np.exp(logs)
    Y = np.einsum("fij,fkj->fki", R, d.X)
    proj = s[:, None, None] * Y[..., :2] + o[:, None, :]
    return Y, proj


def _weak_resid_jac(d: _Data, state):
    Y, proj = _weak_model(d, state)
    s = np.exp(state["logs"])
    F, K = d.w.shape
    w = d.w[..., None]
    r = ((proj - d.x) * w).reshape(F, 2 * K)
    Jw = -s[:, None, None, None] * _skew(Y)[..., :2, :]            # (F, K, 2, 3)
    Js = (s[:, None, None] * Y[..., :2])[..., None]                 # (F, K, 2, 1)
    Jo = np.broadcast_to(np.eye(2), (F, K, 2, 2))
    J = np.concatenate([Jw, Js, Jo], axis=3) * w[..., None]
    return r, J.reshape(F, 2 * K, 6)


def _weak_retract(state, delta):
    return {"R": _so3_exp(delta[:, :3]) @ state["R"], "logs": state["logs"] + delta[:, 3],
            "o": state["o"] + delta[:, 4:6]}


def _weak_cost(d: _Data, state):
    _, proj = _weak_model(d, state)
    return np.sum(((proj - d.x) ** 2) * d.w[..., None], axis=(1, 2))


def _fit_weak(d: _Data, usable: np.ndarray) -> Dict[str, np.ndarray]:
    """Linear affine fit, nearest scaled orthonormal camera, LM refinement (batched)."""
    F = len(usable)
    n = np.maximum(d.n, 1)[:, None]
    w = d.w[..., None]
    Xm = (d.X * w).sum(1) / n
    xm = (d.x * w).sum(1) / n
    Xc = (d.X - Xm[:, None]) * w
    xc = (d.x - xm[:, None]) * w
    M = np.einsum("fki,fkj->fij", Xc, Xc)
    B = np.einsum("fki,fkj->fij", xc, Xc)                          # (F, 2, 3)
    M[~usable] = np.eye(3)
    A = np.linalg.solve(M, np.swapaxes(B, 1, 2)).swapaxes(1, 2)    # B M^-1  (M symmetric)
    A[~usable] = np.eye(3)[:2]
    u, sv, vt = np.linalg.svd(A, full_matrices=False)              # (F,2,2) (F,2) (F,2,3)
    R2 = u @ vt
    s = sv.mean(axis=1)
    R = np.concatenate([R2, np.cross(R2[:, 0], R2[:, 1])[:, None]], axis=1)
    s = np.where(usable & (s > 0), s, 1.0)
    o = xm - s[:, None] * np.einsum("fij,fj->fi", R[:, :2], Xm)
    state = {"R": R, "logs": np.log(s), "o": o}
    return _lm(state, lambda st: _weak_resid_jac(d, st), _weak_retract,
               lambda st: _weak_cost(d, st), frames=usable)


# ---------------------------------------------------------------------------- perspective
def _persp_model(d: _Data, state):
    Y = np.einsum("fij,fkj->fki", state["R"], d.X - state["C"][:, None, :])
    z = Y[..., 2]
    zs = np.where(np.abs(z) > 1e-9, z, 1e-9)
    f = np.exp(state["logf"])
    proj = f[:, None, None] * Y[..., :2] / zs[..., None] + d.c
    return Y, zs, proj


def _persp_resid_jac(d: _Data, state):
    Y, z, proj = _persp_model(d, state)
    f = np.exp(state["logf"])
    F, K = d.w.shape
    w = d.w[..., None]
    r = ((proj - d.x) * w).reshape(F, 2 * K)
    fz = (f[:, None] / z)[..., None, None]
    dP = np.zeros((F, K, 2, 3))
    dP[..., 0, 0] = 1.0
    dP[..., 1, 1] = 1.0
    dP[..., 0, 2] = -Y[..., 0] / z
    dP[..., 1, 2] = -Y[..., 1] / z
    dP = fz * dP
    Jw = dP @ (-_skew(Y))
    JC = dP @ (-state["R"][:, None])
    Jf = (proj - d.c)[..., None]
    J = np.concatenate([Jw, JC, Jf], axis=3) * w[..., None]
    return r, J.reshape(F, 2 * K, 7)


def _persp_cost(d: _Data, state):
    Y, z, proj = _persp_model(d, state)
    cost = np.sum(((proj - d.x) ** 2) * d.w[..., None], axis=(1, 2))
    behind = ((Y[..., 2] <= 1e-6) & (d.w > 0)).any(axis=1)
    return np.where(behind | ~np.isfinite(cost), np.inf, cost)


def _dlt(d: _Data, usable: np.ndarray):
    """Normalised DLT per frame -> (F, 3, 4) projection matrices (det P[:, :3] > 0, |p3| = 1)."""
    F, K = d.w.shape
    n = np.maximum(d.n, 1)[:, None]
    w = d.w[..., None]
    xm = (d.x * w).sum(1) / n
    Xm = (d.X * w).sum(1) / n
    dx = np.linalg.norm((d.x - xm[:, None]) * w, axis=2).sum(1) / n[:, 0]
    dX = np.linalg.norm((d.X - Xm[:, None]) * w, axis=2).sum(1) / n[:, 0]
    sx = np.sqrt(2.0) / np.maximum(dx, _EPS)
    sX = np.sqrt(3.0) / np.maximum(dX, _EPS)
    xn = (d.x - xm[:, None]) * sx[:, None, None]
    Xn = np.concatenate([(d.X - Xm[:, None]) * sX[:, None, None], np.ones((F, K, 1))], axis=2)
    Z = np.zeros((F, K, 4))
    r1 = np.concatenate([Xn, Z, -xn[..., :1] * Xn], axis=2)
    r2 = np.concatenate([Z, Xn, -xn[..., 1:] * Xn], axis=2)
    Amat = np.concatenate([r1, r2], axis=1) * np.concatenate([d.w, d.w], axis=1)[..., None]
    Amat[~usable] = np.eye(2 * K, 12)
    _, _, vt = np.linalg.svd(Amat, full_matrices=False)
    Pn = vt[:, -1].reshape(F, 3, 4)
    T2i = np.zeros((F, 3, 3))  # inverse of the 2D normalisation
    T2i[:, 0, 0] = T2i[:, 1, 1] = 1.0 / sx
    T2i[:, :2, 2] = xm
    T2i[:, 2, 2] = 1.0
    T3 = np.zeros((F, 4, 4))
    T3[:, :3, :3] = sX[:, None, None] * np.eye(3)
    T3[:, :3, 3] = -sX[:, None] * Xm
    T3[:, 3, 3] = 1.0
    P = T2i @ Pn @ T3
    sgn = np.sign(np.linalg.det(P[:, :, :3]))
    P = P * np.where(sgn == 0, 1.0, sgn)[:, None, None]
    P = P / np.maximum(np.linalg.norm(P[:, 2, :3], axis=1), _EPS)[:, None, None]
    return P


def _decompose(P: np.ndarray):
    """K R = P[:, :3] by Gram-Schmidt from the bottom row; returns f (F,), R, C."""
    M = P[:, :, :3]
    r3 = M[:, 2]
    cy = np.einsum("fi,fi->f", M[:, 1], r3)
    v2 = M[:, 1] - cy[:, None] * r3
    fy = np.linalg.norm(v2, axis=1)
    r2 = v2 / np.maximum(fy, _EPS)[:, None]
    cx = np.einsum("fi,fi->f", M[:, 0], r3)
    sk = np.einsum("fi,fi->f", M[:, 0], r2)
    v1 = M[:, 0] - cx[:, None] * r3 - sk[:, None] * r2
    fx = np.linalg.norm(v1, axis=1)
    r1 = v1 / np.maximum(fx, _EPS)[:, None]
    R = _project_so3(np.stack([r1, r2, r3], axis=1))
    with np.errstate(all="ignore"):
        C = -np.linalg.solve(M + 1e-15 * np.eye(3), P[:, :, 3:])[..., 0]
    return 0.5 * (fx + fy), R, C


def _weak_to_persp(d: _Data, weak, f: np.ndarray):
    """The perspective camera that reproduces a weak-perspective fit at focal ``f``."""
    R, s, o = weak["R"], np.exp(weak["logs"]), weak["o"]
    lat = (d.c - o) / s[:, None]
    depth = np.einsum("fi,fi->f", R[:, 2], d.ref) - f / s
    return np.einsum("fji,fj->fi", R, np.concatenate([lat, depth[:, None]], axis=1))


def _fit_perspective(d: _Data, usable: np.ndarray, weak, *, zoom: bool,
                     logf_bounds: Tuple[float, float]):
    P = _dlt(d, usable)
    f0, R0, C0 = _decompose(P)
    lo, hi = logf_bounds
    f0 = np.clip(np.where(np.isfinite(f0) & (f0 > 0), f0, np.exp(lo)), np.exp(lo), np.exp(hi))
    fs = float(np.median(f0[usable])) if usable.any() else float(np.exp(lo))
    f_init = f0 if zoom else np.full(len(usable), fs)
    state = {"R": R0, "C": np.where(np.isfinite(C0), C0, 0.0), "logf": np.log(f_init)}
    # a frame whose DLT camera sees its points behind it (or is not finite) starts from the
    # weak-perspective fit placed at the initial focal
    alt = {"R": weak["R"], "C": _weak_to_persp(d, weak, f_init), "logf": np.log(f_init)}
    c_dlt = _persp_cost(d, state)
    c_alt = _persp_cost(d, alt)
    state = _select(~(c_dlt <= c_alt), alt, state)

    def retract(st, delta):
        return {"R": _so3_exp(delta[:, :3]) @ st["R"], "C": st["C"] + delta[:, 3:6],
                "logf": np.clip(st["logf"] + delta[:, 6], lo, hi)}

    return _lm(state, lambda st: _persp_resid_jac(d, st), retract,
               lambda st: _persp_cost(d, st), frames=usable, shared=not zoom, n_iter=60)


def _fit_perspective_fixed(d: _Data, usable: np.ndarray, weak, f: float):
    """The perspective model at the known focal ``f`` (pixels): Levenberg-Marquardt over
    ``(rotation, C)`` per frame from the weak-perspective fit placed at that focal."""
    F = len(usable)
    logf = np.full(F, np.log(f))
    state = {"R": weak["R"], "C": _weak_to_persp(d, weak, np.full(F, f)), "logf": logf}

    def resid_jac(st):
        r, J = _persp_resid_jac(d, st)
        return r, J[..., :6]

    def retract(st, delta):
        return {"R": _so3_exp(delta[:, :3]) @ st["R"], "C": st["C"] + delta[:, 3:6],
                "logf": st["logf"]}

    return _lm(state, resid_jac, retract, lambda st: _persp_cost(d, st), frames=usable,
               n_iter=60)


# ---------------------------------------------------------------- filling and smoothing
def _fill(valid: np.ndarray, pos: np.ndarray, rot: np.ndarray, logv: np.ndarray):
    """Interpolate invalid frames from their valid neighbours (hold at the ends)."""
    F = len(valid)
    idx = np.flatnonzero(valid)
    if len(idx) == F:
        return pos, rot, logv
    frames = np.arange(F)
    nxt = np.searchsorted(idx, frames)
    i1 = idx[np.clip(nxt, 0, len(idx) - 1)]
    i0 = idx[np.clip(nxt - 1, 0, len(idx) - 1)]
    i0 = np.where(frames < idx[0], i1, i0)
    span = np.where(i1 > i0, i1 - i0, 1)
    t = np.clip((frames - i0) / span, 0.0, 1.0)
    t = np.where(valid, 0.0, t)
    i0 = np.where(valid, frames, i0)
    i1 = np.where(valid, frames, i1)
    pos = (1 - t)[:, None] * pos[i0] + t[:, None] * pos[i1]
    logv = (1 - t) * logv[i0] + t * logv[i1]
    rel = _so3_log(np.swapaxes(rot[i0], 1, 2) @ rot[i1])
    rot = rot[i0] @ _so3_exp(t[:, None] * rel)
    return pos, rot, logv


def _local_linear(values: np.ndarray, weights: np.ndarray, sigma: float,
                  tangent=None) -> np.ndarray:
    """Gaussian-weighted local linear regression in time, evaluated at every frame.

    ``values`` (F, D); ``weights`` (F,) (0 = ignore the frame).  With ``tangent(f_idx, g_idx)
    -> (F, D)`` the neighbour values are given in the tangent space of each frame instead.
    """
    F = values.shape[0]
    h = int(np.ceil(3.0 * sigma))
    frames = np.arange(F)
    S0 = np.zeros(F); S1 = np.zeros(F); S2 = np.zeros(F)
    T0 = np.zeros(values.shape); T1 = np.zeros(values.shape)
    for k in range(-h, h + 1):
        g = frames + k
        inside = (g >= 0) & (g < F)
        gc = np.clip(g, 0, F - 1)
        wk = np.exp(-0.5 * (k / sigma) ** 2) * weights[gc] * inside
        y = values[gc] if tangent is None else tangent(frames, gc)
        S0 += wk; S1 += wk * k; S2 += wk * k * k
        T0 += wk[:, None] * y; T1 += (wk * k)[:, None] * y
    den = S0 * S2 - S1 ** 2
    ok = den > 1e-9 * np.maximum(S0 * S2, _EPS)
    lin = (S2[:, None] * T0 - S1[:, None] * T1) / np.where(ok, den, 1.0)[:, None]
    mean = T0 / np.maximum(S0, _EPS)[:, None]
    return np.where(ok[:, None], lin, mean)


def _smooth(sigma: float, weights: np.ndarray, pos, rot, logv):
    if sigma <= 0:
        return pos, rot, logv
    pos = _local_linear(pos, weights, sigma)
    logv = _local_linear(logv[:, None], weights, sigma)[:, 0]
    RT = np.swapaxes(rot, 1, 2)
    omega = _local_linear(np.zeros((len(rot), 3)), weights, sigma,
                          tangent=lambda f, g: _so3_log(RT[f] @ rot[g]))
    return pos, rot @ _so3_exp(omega), logv


# --------------------------------------------------------------------------- public API
def recover_camera_path(
    world_joints: np.ndarray,
    tracks: Tracks2D,
    *,
    joints: Optional[Sequence[str]] = None,
    model: str = "auto",
    smooth: float = 0.1,
    focal_px: Optional[float] = None,
    zoom: bool = False,
    progress: Progress = None,
    should_cancel: Cancel = None,
) -> CameraPath:
    """Recover the camera of every frame from the 3D joints and their 2D tracks.

    Parameters
    ----------
    world_joints : ndarray, shape (F, J, 3)
        3D joints with global translation (world frame, Z up, m), e.g. ``Result.positions``.
        NaN joints are left out.
    tracks : Tracks2D
        The 2D tracks of the same F frames; only visible points are used.
    joints : sequence of str, optional
        Canonical names of the J columns of ``world_joints``.  Default: ``tracks.joints`` when
        the counts agree, else all canonical joints when J = 21.
    model : {"auto", "weak_perspective", "perspective"}
        See the module docstring (``"auto"``: per clip, the lower residual).
    smooth : float
        Standard deviation (seconds) of the temporal smoothing of positions, rotations and
        scale / focal; 0 disables it.
    focal_px : float, optional
        The camera's focal length (pixels) when it is known: it places a weak-perspective
        camera at the distance ``focal_px / scale`` and is the perspective model's fixed focal.
        Default :func:`nominal_focal_px` of the tracks' image size for those two uses, and the
        perspective model estimates its focal (``model="perspective"``; ``"auto"`` when that
        pays, see the module docstring).
    zoom : bool
        Perspective with an estimated focal only: one focal per frame instead of one per clip.
    progress : callable(fraction, message), optional
    should_cancel : callable() -> bool, optional
        Checked between stages; True raises :class:`CancelledError`.

    Returns
    -------
    CameraPath
        ``position`` (F, 3) m, ``rotation`` (F, 3, 3) world to camera, ``scale`` (F,) pixels
        per metre (for the perspective model: the equivalent ``f / depth`` of the joints'
        mean), ``focal_px`` (F,) (NaN for weak perspective), ``residual_px`` (F,) RMS pixel
        distance of the visible joints, NaN on degenerate (interpolated) frames,
        ``principal_point`` set when the tracks have no image size.

    Raises
    ------
    ShapeError
        ``world_joints`` is not (F, J, 3), or its frames / joints do not match the tracks.
    InvalidValueError
        Unknown ``model``, negative ``smooth``, non-positive ``focal_px``, no shared joint.
    SolverError
        No frame has enough non-coplanar visible correspondences.
    CancelledError
        ``should_cancel()`` returned True.
    """
    if model not in MODELS:
        raise InvalidValueError(f"model must be one of {MODELS}, got {model!r}")
    if not isinstance(tracks, Tracks2D):
        raise InvalidValueError(f"tracks must be a Tracks2D, got {type(tracks).__name__}")
    if not (np.isfinite(smooth) and smooth >= 0):
        raise InvalidValueError(f"smooth must be >= 0 seconds, got {smooth}")
    if focal_px is not None and not (np.isfinite(focal_px) and focal_px > 0):
        raise InvalidValueError(f"focal_px must be positive, got {focal_px}")
    src = tracks.source or None

    def step(frac: float, msg: str) -> None:
        if should_cancel is not None and should_cancel():
            raise CancelledError("camera path recovery cancelled", path=src)
        if progress is not None:
            progress(frac, msg)

    step(0.0, "camera: correspondences")
    d, _ = _correspondences(world_joints, tracks, joints)
    F = d.w.shape[0]
    usable_w = d.nonplanar & (d.n >= MIN_POINTS["weak_perspective"])
    usable_p = d.nonplanar & (d.n >= MIN_POINTS["perspective"])
    need = usable_p if model == "perspective" else usable_w
    if not need.any():
        k = MIN_POINTS["perspective" if model == "perspective" else "weak_perspective"]
        raise SolverError(f"no frame has {k} or more visible, non-coplanar joints with known "
                          "3D positions; the camera cannot be recovered", path=src)
    f_nom = float(focal_px) if focal_px is not None else nominal_focal_px(tracks.image_size)
    L = float(max(tracks.image_size)) if max(tracks.image_size) > 0 else 2.0 * float(
        np.max(np.abs(d.c)) + 1.0)
    logf_bounds = (np.log(0.05 * L), np.log(100.0 * L))

    step(0.1, "camera: weak perspective fit")
    weak = _fit_weak(d, usable_w)
    chosen = "weak_perspective"
    persp = None
    if model == "perspective" and usable_p.any():
        step(0.35, "camera: perspective fit (DLT + Levenberg-Marquardt)")
        persp = (_fit_perspective(d, usable_p, weak, zoom=zoom, logf_bounds=logf_bounds)
                 if focal_px is None else
                 _fit_perspective_fixed(d, usable_p, weak, float(focal_px)))
        chosen = "perspective"
    elif model == "auto" and usable_p.any():
        step(0.35, "camera: perspective fits (nominal focal; estimated focal)")
        both = usable_w & usable_p
        rss_w = float(_weak_cost(d, weak)[both].sum())
        fixed = _fit_perspective_fixed(d, usable_p, weak, f_nom)
        rss_f = float(_persp_cost(d, fixed)[both].sum())
        # same parameter count (6 per frame): the lower residual wins
        if np.isfinite(rss_f) and rss_f < rss_w:
            chosen, persp = "perspective", fixed
        if focal_px is None:
            est = _fit_perspective(d, usable_p, weak, zoom=zoom, logf_bounds=logf_bounds)
            rss_e = float(_persp_cost(d, est)[both].sum())
            at_bound = np.median(est["logf"][both]) > logf_bounds[1] - 1e-3
            if (np.isfinite(rss_e) and not at_bound
                    and rss_e * FOCAL_GAIN < min(rss_w, rss_f)):
                chosen, persp = "perspective", est
    step(0.7, f"camera: {chosen.replace('_', ' ')}; filling and smoothing")
    if chosen == "perspective":
        valid = usable_p
        pos, rot, logv = persp["C"], persp["R"], persp["logf"]
    else:
        valid = usable_w
        s = np.exp(weak["logs"])
        rot = weak["R"]
        lat = (d.c - weak["o"]) / s[:, None]
        depth = np.einsum("fi,fi->f", rot[:, 2], d.ref) - f_nom / s
        pos = np.einsum("fji,fj->fi", rot, np.concatenate([lat, depth[:, None]], axis=1))
        logv = weak["logs"]
    pos, rot, logv = _fill(valid, pos, rot, logv)
    pos, rot, logv = _smooth(smooth * tracks.fps, valid.astype(float), pos, rot, logv)
    if chosen == "perspective":
        focal = np.exp(logv)
        depth = np.einsum("fi,fi->f", rot[:, 2], d.ref - pos)
        scale = focal / np.where(depth > 0, depth, np.nan)
    else:
        focal = np.full(F, np.nan)
        scale = np.exp(logv)
    w_, h_ = tracks.image_size
    pp = None if (w_ > 0 and h_ > 0) else (float(d.c[0]), float(d.c[1]))
    cam = CameraPath(position=pos, rotation=rot, model=chosen, scale=scale, focal_px=focal,
                     image_size=(int(w_), int(h_)), residual_px=np.full(F, np.nan),
                     principal_point=pp)
    proj = project_points(cam, d.X)
    err2 = np.sum((proj - d.x) ** 2, axis=2)
    with np.errstate(invalid="ignore"):
        rms = np.sqrt(np.sum(np.where(d.w > 0, err2, 0.0), axis=1) / np.maximum(d.n, 1))
    rms = np.where(valid & np.isfinite(rms), rms, np.nan)
    step(1.0, "camera: done")
    return CameraPath(position=pos, rotation=rot, model=chosen, scale=scale, focal_px=focal,
                      image_size=(int(w_), int(h_)), residual_px=rms, principal_point=pp)


def _path_arrays(cam, what: str) -> Tuple[np.ndarray, np.ndarray]:
    """(position, rotation) of a core.result.CameraPath or anything with positions/rotations."""
    pos = getattr(cam, "position", None)
    if pos is None:
        pos = getattr(cam, "positions", None)
    rot = getattr(cam, "rotation", None)
    if rot is None:
        rot = getattr(cam, "rotations", None)
    if pos is None or rot is None:
        raise InvalidValueError(f"{what} needs position(s) (F, 3) and rotation(s) (F, 3, 3)")
    pos = np.asarray(pos, dtype=float)
    rot = np.asarray(rot, dtype=float)
    if pos.ndim != 2 or pos.shape[1] != 3 or rot.shape != (pos.shape[0], 3, 3):
        raise ShapeError(f"{what}: positions must be (F, 3) and rotations (F, 3, 3), got "
                         f"{pos.shape} and {rot.shape}")
    return pos, rot


def camera_path_errors(estimate, truth, *,
                       transform: Optional[Tuple[np.ndarray, np.ndarray]] = None
                       ) -> Dict[str, float]:
    """Camera path errors as Sec. 6.2.4 reports them.

    Parameters
    ----------
    estimate, truth
        :class:`core.result.CameraPath` objects, or any object with ``position(s)`` (F, 3)
        and world-to-camera ``rotation(s)`` (F, 3, 3) (e.g. ``core.nrsfm.synthetic.CameraPath``).
    transform : (rotation (3, 3), translation (3,)), optional
        Maps the estimate's world frame into the truth's: ``X_truth = rotation @ X_est +
        translation`` (e.g. the rigid alignment of the reconstructed body to the ground truth).

    Returns
    -------
    dict
        ``position_m``: mean distance between the camera centres (m); ``position_median_m``,
        ``position_max_m``; ``angle_deg``: mean angle between the viewing axes (degrees);
        ``rotation_deg``: mean geodesic angle between the full orientations (degrees);
        ``n_frames``: frames compared (frames with a non-finite estimate are left out).
    """
    pe, re_ = _path_arrays(estimate, "estimate")
    pt, rt = _path_arrays(truth, "truth")
    if pe.shape != pt.shape:
        raise ShapeError(f"estimate has {pe.shape[0]} frames, truth {pt.shape[0]}")
    if transform is not None:
        Rt, t = (np.asarray(a, dtype=float) for a in transform)
        if Rt.shape != (3, 3) or t.shape != (3,):
            raise ShapeError("transform must be (rotation (3, 3), translation (3,))")
        pe = pe @ Rt.T + t
        re_ = re_ @ Rt.T
    ok = np.isfinite(pe).all(1) & np.isfinite(re_).all((1, 2)) & np.isfinite(pt).all(1) \
        & np.isfinite(rt).all((1, 2))
    if not ok.any():
        raise InvalidValueError("no frame where both camera paths are finite")
    dist = np.linalg.norm(pe[ok] - pt[ok], axis=1)
    a, b = re_[ok, 2], rt[ok, 2]
    ang = np.degrees(np.arctan2(np.linalg.norm(np.cross(a, b), axis=1),
                                np.einsum("fi,fi->f", a, b)))
    geo = np.degrees(np.linalg.norm(_so3_log(re_[ok] @ np.swapaxes(rt[ok], 1, 2)), axis=1))
    return {"position_m": float(dist.mean()), "position_median_m": float(np.median(dist)),
            "position_max_m": float(dist.max()), "angle_deg": float(ang.mean()),
            "rotation_deg": float(geo.mean()), "n_frames": int(ok.sum())}
