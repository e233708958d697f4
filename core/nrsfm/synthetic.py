"""Monocular input made from 3D motion: weak-perspective cameras, static or moving (Sec. 6.2).

Conventions: a camera rotation ``R`` maps world (Z up) to the camera frame (x right, y down,
z forward, away from the camera); a weak-perspective camera projects a world point ``X`` of frame
``i`` to pixels ``x = s_i R_i[:2] X + o_i``.  ``s_i = focal / distance_i`` (pixels per metre).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional, Sequence, Tuple

import numpy as np

from ..errors import InvalidValueError, ShapeError
from ..types import Tracks2D

__all__ = ["CameraPath", "look_at", "random_camera_path", "project", "model_sequence"]


@dataclass(frozen=True)
class CameraPath:
    """Per-frame weak-perspective cameras.

    Attributes
    ----------
    rotations : (F, 3, 3) world -> camera.
    scales : (F,) pixels per metre.
    offsets : (F, 2) pixels.
    positions : (F, 3) camera centres (m, world), for camera-path evaluation.
    """

    rotations: np.ndarray
    scales: np.ndarray
    offsets: np.ndarray
    positions: np.ndarray


def look_at(eye: np.ndarray, target: np.ndarray) -> np.ndarray:
    """(N, 3, 3) world->camera rotations of cameras at ``eye`` (N, 3) looking at ``target``."""
    eye = np.atleast_2d(np.asarray(eye, dtype=float))
    target = np.atleast_2d(np.asarray(target, dtype=float))
    fwd = target - eye
    fwd /= np.linalg.norm(fwd, axis=1, keepdims=True)
    up = np.array([0.0, 0.0, 1.0])
    right = np.cross(fwd, up)
    nr = np.linalg.norm(right, axis=1, keepdims=True)
    if (nr < 1e-9).any():
        raise InvalidValueError("camera looks straight up or down; 'right' is undefined")
    right /= nr
    down = np.cross(fwd, right)
    return np.stack([right, down, fwd], axis=1)


def random_camera_path(
    centroids: np.ndarray,
    rng: np.random.Generator,
    *,
    moving: bool = False,
    distance: Tuple[float, float] = (3.0, 10.0),
    elevation_deg: Tuple[float, float] = (-10.0, 30.0),
    focal_px: float = 1000.0,
    image_size: Tuple[int, int] = (1920, 1080),
) -> CameraPath:
    """A random weak-perspective camera path looking at the subject.

    Parameters
    ----------
    centroids : ndarray, shape (F, 3)
        The subject's per-frame centre (world, m) the camera looks at.
    rng : numpy.random.Generator
    moving : bool
        False: one fixed camera position (panning to follow).  True: the position moves on a
        smooth random path (a random start and end point plus a random sinusoidal wobble), each
        point ``distance`` metres from the subject's mean position.
    distance : (min, max)
        Distance range (m) from the subject's mean position (up to 10 m as Sec. 6.2.4).
    elevation_deg : (min, max)
        Camera elevation above the subject's centre, degrees.
    focal_px : float
        Focal length in pixels; ``scale = focal_px / distance``.
    image_size : (width, height)
        The subject's mean position lands at the image centre.
    """
    c = np.asarray(centroids, dtype=float)
    if c.ndim != 2 or c.shape[1] != 3:
        raise ShapeError(f"centroids must have shape (F, 3), got {c.shape}")
    F = len(c)
    centre = np.nanmean(c, axis=0)

    def point(az: float, el: float, d: float) -> np.ndarray:
        return centre + d * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az),
                                      np.sin(el)])

    el_lo, el_hi = np.deg2rad(elevation_deg)
    if moving:
        t = np.linspace(0.0, 1.0, F)
        az0 = rng.uniform(0, 2 * np.pi)
        az = az0 + rng.uniform(-np.pi / 2, np.pi / 2) * t \
            + 0.2 * np.sin(2 * np.pi * rng.uniform(0.5, 2) * t + rng.uniform(0, 2 * np.pi))
        el = rng.uniform(el_lo, el_hi) + (rng.uniform(el_lo, el_hi) - rng.uniform(el_lo, el_hi)) \
            * 0.5 * t
        el = np.clip(el, el_lo, el_hi)
        d0, d1 = rng.uniform(*distance, size=2)
        dist = d0 + (d1 - d0) * t
        eye = np.stack([point(a, e, d) for a, e, d in zip(az, el, dist)])
    else:
        eye = np.repeat(point(rng.uniform(0, 2 * np.pi), rng.uniform(el_lo, el_hi),
                              rng.uniform(*distance))[None], F, axis=0)
    target = np.where(np.isfinite(c), c, centre)
    rot = look_at(eye, target)
    dist = np.linalg.norm(target - eye, axis=1)
    scales = focal_px / dist
    proj_centre = np.einsum("fpd,fd->fp", rot[:, :2], target) * scales[:, None]
    offsets = np.array(image_size, dtype=float) / 2.0 - proj_centre
    return CameraPath(rotations=rot, scales=scales, offsets=offsets, positions=eye)


def project(
    positions: np.ndarray,
    joints: Sequence[str],
    cameras: CameraPath,
    *,
    fps: float = 30.0,
    noise_px: float = 0.0,
    occlusion: float = 0.0,
    rng: Optional[np.random.Generator] = None,
    image_size: Tuple[int, int] = (1920, 1080),
    source: str = "synthetic",
) -> Tuple[Tracks2D, np.ndarray]:
    """Weak-perspective projection of world joint positions into :class:`Tracks2D`.

    Parameters
    ----------
    positions : ndarray, shape (F, J, 3)
        World positions (m).
    joints : sequence of str
    cameras : CameraPath
    noise_px : float
        Standard deviation of Gaussian noise added to every coordinate (pixels).
    occlusion : float
        Fraction of (frame, joint) points hidden at random.
    rng : numpy.random.Generator, optional
        Needed when ``noise_px`` or ``occlusion`` are non-zero.

    Returns
    -------
    tracks : Tracks2D
    camera_frame : ndarray, shape (F, J, 3)
        The ground truth in the camera frame, centred per frame on the mean of the joints.
    """
    pos = np.asarray(positions, dtype=float)
    if pos.ndim != 3 or pos.shape[2] != 3 or pos.shape[1] != len(joints):
        raise ShapeError(f"positions must have shape (F, {len(joints)}, 3), got {pos.shape}")
    F, J, _ = pos.shape
    rot = cameras.rotations
    xy = cameras.scales[:, None, None] * np.einsum("fpd,fjd->fjp", rot[:, :2], pos) \
        + cameras.offsets[:, None, :]
    visible = np.isfinite(xy).all(axis=2)
    if noise_px or occlusion:
        if rng is None:
            raise InvalidValueError("an rng is needed for noise or occlusion")
        if noise_px:
            xy = xy + rng.normal(0.0, noise_px, size=xy.shape)
        if occlusion:
            hide = rng.random((F, J)) < occlusion
            visible &= ~hide
    xy = np.where(visible[..., None], xy, np.nan)
    centred = pos - pos.mean(axis=1, keepdims=True)
    cam_frame = np.einsum("fpd,fjd->fjp", rot, centred)
    tracks = Tracks2D(xy=xy, visible=visible, confidence=visible.astype(float), fps=fps,
                      image_size=image_size, joints=tuple(joints), source=source)
    return tracks, cam_frame


def model_sequence(model, weights: np.ndarray, n_frames: int, rotations: np.ndarray,
                   scales: np.ndarray, offsets: np.ndarray, *, fps: float = 30.0
                   ) -> Tuple[Tracks2D, np.ndarray]:
    """Noise-free tracks generated by the model itself (for exact-recovery tests).

    ``rotations`` (F, 3, 3) map the model frame to the camera frame, ``scales`` (F,) pixels per
    metre, ``offsets`` (F, 2) pixels.  Returns the tracks and the camera-frame poses.
    """
    body = model.shapes(weights, n_frames)
    cams = CameraPath(rotations=np.asarray(rotations, dtype=float),
                      scales=np.asarray(scales, dtype=float),
                      offsets=np.asarray(offsets, dtype=float),
                      positions=np.zeros((n_frames, 3)))
    return project(body, model.joints, cams, fps=fps)
