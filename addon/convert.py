"""The one boundary between MonoKinetics data and Blender's scene: units, axes and frame numbers.

Pure numpy (no ``bpy``), so the mapping can be read, and checked, without Blender.  The import
operators build an :class:`AnimationPlan` here from the core types *before* they create any
data-block; the Blender side (:mod:`.build`) only copies the plan into objects and F-curves.

Pixel -> scene mapping of 2D tracks (documented for users and tests)
--------------------------------------------------------------------
The image stands upright in the scene's XZ plane, facing -Y, its bottom edge on the ground and
centred on X = 0; one scene unit (metre) is ``pixels_per_unit`` pixels (1000 by default)::

    X = (x - W / 2) / pixels_per_unit
    Y = 0
    Z = (H - y) / pixels_per_unit          # image y grows downwards, scene Z upwards

with (W, H) the image size from the track file, or when the file does not say, the smallest
whole-pixel size holding every visible point (see :func:`image_extent`).

3D motion is already in metres, right-handed, Z up (the core's convention): no conversion.

Frames: sample ``f`` (0-based) of a file lands on scene frame ``first_frame + f``.

Occluded / missing points
-------------------------
``location`` is keyed only on frames where the point is valid (visible and finite), with LINEAR
interpolation, so the marker glides in a straight line through a gap and holds its first / last
value before / after.  ``scale`` is keyed CONSTANT, 1 on valid frames and 0 on the others (one
key at the first frame and one wherever validity changes), so an occluded marker vanishes.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Dict, List, Sequence, Tuple

import numpy as np

DEFAULT_PIXELS_PER_UNIT = 1000.0


def image_extent(xy: np.ndarray, visible: np.ndarray,
                 image_size: Tuple[int, int]) -> Tuple[int, int]:
    """(W, H) of the image in pixels.

    Parameters
    ----------
    xy : ndarray, shape (F, J, 2)
        Pixel coordinates.
    visible : ndarray of bool, shape (F, J)
        Valid points.
    image_size : (int, int)
        (W, H) from the file; (0, 0) when unknown.

    Returns
    -------
    (int, int)
        ``image_size`` when both are positive, else ``ceil`` of the largest visible x and y
        (at least 1 pixel each).
    """
    w, h = (int(v) for v in image_size)
    if w > 0 and h > 0:
        return w, h
    pts = xy[visible & np.isfinite(xy).all(axis=-1)]
    if pts.size == 0:
        return max(w, 1), max(h, 1)
    return (w if w > 0 else max(1, int(math.ceil(float(pts[:, 0].max())))),
            h if h > 0 else max(1, int(math.ceil(float(pts[:, 1].max())))))


def pixels_to_scene(xy: np.ndarray, image_wh: Tuple[int, int],
                    pixels_per_unit: float = DEFAULT_PIXELS_PER_UNIT) -> np.ndarray:
    """Map pixel coordinates (..., 2) to scene coordinates (..., 3) (see the module docstring)."""
    xy = np.asarray(xy, dtype=float)
    if xy.shape[-1] != 2:
        raise ValueError(f"pixel coordinates must have shape (..., 2), got {xy.shape}")
    if not pixels_per_unit > 0:
        raise ValueError(f"pixels_per_unit must be positive, got {pixels_per_unit}")
    w, h = image_wh
    out = np.zeros(xy.shape[:-1] + (3,))
    out[..., 0] = (xy[..., 0] - 0.5 * w) / pixels_per_unit
    out[..., 2] = (h - xy[..., 1]) / pixels_per_unit
    return out


def scene_to_pixels(points: np.ndarray, image_wh: Tuple[int, int],
                    pixels_per_unit: float = DEFAULT_PIXELS_PER_UNIT) -> np.ndarray:
    """Inverse of :func:`pixels_to_scene` (Y is ignored)."""
    p = np.asarray(points, dtype=float)
    w, h = image_wh
    out = np.empty(p.shape[:-1] + (2,))
    out[..., 0] = p[..., 0] * pixels_per_unit + 0.5 * w
    out[..., 1] = h - p[..., 2] * pixels_per_unit
    return out


def image_corners(image_wh: Tuple[int, int],
                  pixels_per_unit: float = DEFAULT_PIXELS_PER_UNIT) -> np.ndarray:
    """(4, 3) scene corners of the image plane: top-left, top-right, bottom-right, bottom-left."""
    w, h = image_wh
    px = np.array([[0.0, 0.0], [w, 0.0], [w, h], [0.0, h]])
    return pixels_to_scene(px, image_wh, pixels_per_unit)


def scene_fps(fps: float) -> Tuple[int, float]:
    """Blender's (render.fps, render.fps_base) for a frame rate in Hz (29.97 -> (30, 1.001))."""
    if not (math.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be positive, got {fps}")
    whole = max(1, int(round(fps)))
    return whole, whole / fps


@dataclass
class Channel:
    """Keys of one F-curve: ``data_path[index]`` takes ``values`` at ``frames``.

    ``interpolation`` is a Blender keyframe interpolation name ('LINEAR', 'CONSTANT', ...).
    """

    data_path: str
    index: int
    frames: np.ndarray
    values: np.ndarray
    interpolation: str = "LINEAR"
    group: str = "Object Transforms"

    def co(self) -> np.ndarray:
        """Flat [frame0, value0, frame1, value1, ...] as ``keyframe_points.foreach_set('co')``
        wants it."""
        return np.column_stack([self.frames, self.values]).astype(np.float64).ravel()


@dataclass
class MarkerPlan:
    """One animated empty: its joint, and the channels that animate it."""

    joint: str
    channels: List[Channel]
    rest_location: Tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass
class AnimationPlan:
    """Everything the Blender side needs to create one import, computed before any data-block."""

    name: str
    kind: str  # "tracks2d" or "motion3d"
    source: str
    fps: float
    first_frame: int
    n_frames: int
    markers: List[MarkerPlan]
    bounds: Tuple[float, float, float, float, float, float]  # xmin, ymin, zmin, xmax, ymax, zmax
    info: Dict[str, object] = field(default_factory=dict)
    image_wh: Tuple[int, int] = (0, 0)
    pixels_per_unit: float = DEFAULT_PIXELS_PER_UNIT
    image_corners: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))

    @property
    def last_frame(self) -> int:
        return self.first_frame + self.n_frames - 1


def marker_channels(points: np.ndarray, valid: np.ndarray, first_frame: int) -> List[Channel]:
    """Channels of one marker: location on valid frames, scale 1/0 (see the module docstring).

    Parameters
    ----------
    points : ndarray, shape (F, 3)
        Scene coordinates (anything where not ``valid``).
    valid : ndarray of bool, shape (F,)
        Frames where the point exists.
    first_frame : int
        Scene frame of sample 0.
    """
    points = np.asarray(points, dtype=float)
    valid = np.asarray(valid, dtype=bool) & np.isfinite(points).all(axis=1)
    frames = first_frame + np.arange(points.shape[0], dtype=float)
    channels = []
    if valid.any():
        for axis in range(3):
            channels.append(Channel("location", axis, frames[valid], points[valid, axis],
                                    "LINEAR"))
    change = np.flatnonzero(np.r_[True, valid[1:] != valid[:-1]])
    scale = valid[change].astype(float)
    for axis in range(3):
        channels.append(Channel("scale", axis, frames[change], scale, "CONSTANT"))
    return channels


def _rest(points: np.ndarray, valid: np.ndarray) -> Tuple[float, float, float]:
    ok = valid & np.isfinite(points).all(axis=1)
    if not ok.any():
        return (0.0, 0.0, 0.0)
    return tuple(float(v) for v in points[np.flatnonzero(ok)[0]])  # type: ignore[return-value]


def _bounds(points: np.ndarray) -> Tuple[float, ...]:
    """(xmin, ymin, zmin, xmax, ymax, zmax) of the finite rows of ``points`` (N, 3)."""
    p = points[np.isfinite(points).all(axis=-1)]
    if p.size == 0:
        return (0.0,) * 6
    return tuple(float(v) for v in np.r_[p.min(axis=0), p.max(axis=0)])


def plan_tracks(tracks, name: str, *, first_frame: int = 1,
                pixels_per_unit: float = DEFAULT_PIXELS_PER_UNIT) -> AnimationPlan:
    """:class:`AnimationPlan` of a :class:`core.types.Tracks2D` (markers on an image plane)."""
    wh = image_extent(tracks.xy, tracks.visible, tracks.image_size)
    pts = pixels_to_scene(tracks.xy, wh, pixels_per_unit)  # (F, J, 3)
    valid = tracks.visible & np.isfinite(tracks.xy).all(axis=2)
    markers = [MarkerPlan(j, marker_channels(pts[:, i], valid[:, i], first_frame),
                          _rest(pts[:, i], valid[:, i]))
               for i, j in enumerate(tracks.joints)]
    corners = image_corners(wh, pixels_per_unit)
    bounds = _bounds(np.concatenate([pts[valid], corners]))
    info = dict(frames=int(tracks.n_frames), joints=int(tracks.n_joints), fps=float(tracks.fps),
                occlusion=float(1.0 - valid.mean()), image_size=list(wh),
                missing=list(tracks.missing))
    return AnimationPlan(name=name, kind="tracks2d", source=str(tracks.source), fps=tracks.fps,
                         first_frame=first_frame, n_frames=tracks.n_frames, markers=markers,
                         bounds=bounds, info=info, image_wh=wh, pixels_per_unit=pixels_per_unit,
                         image_corners=corners)


def plan_motion(motion, name: str, *, first_frame: int = 1) -> AnimationPlan:
    """:class:`AnimationPlan` of a :class:`core.types.Motion3D` (one empty per joint)."""
    pos = motion.positions
    valid = np.isfinite(pos).all(axis=2)
    markers = [MarkerPlan(j, marker_channels(pos[:, i], valid[:, i], first_frame),
                          _rest(pos[:, i], valid[:, i]))
               for i, j in enumerate(motion.joints)]
    info = dict(frames=int(motion.n_frames), joints=len(motion.joints), fps=float(motion.fps),
                occlusion=float(1.0 - valid.mean()), missing=list(motion.missing),
                force_plates=len(motion.force_plates), events=len(motion.events))
    return AnimationPlan(name=name, kind="motion3d", source=str(motion.source), fps=motion.fps,
                         first_frame=first_frame, n_frames=motion.n_frames, markers=markers,
                         bounds=_bounds(pos[valid]), info=info)


def info_text(info: Dict[str, object]) -> str:
    """One line for the panel: '100 frames, 21 joints, 60 fps, 3.2 % occluded'."""
    fps = float(info.get("fps", 0.0))
    fps_s = f"{fps:.0f}" if abs(fps - round(fps)) < 1e-6 else f"{fps:.3g}"
    return (f"{info.get('frames', 0)} frames, {info.get('joints', 0)} joints, {fps_s} fps, "
            f"{100.0 * float(info.get('occlusion', 0.0)):.1f} % occluded")


def short_name(name: str, limit: int = 40) -> str:
    """A collection / object name prefix that leaves room for Blender's 63-byte ID names."""
    name = name.strip() or "import"
    while len(name.encode("utf-8")) > limit:
        name = name[:-1]
    return name


__all__: Sequence[str] = (
    "DEFAULT_PIXELS_PER_UNIT", "image_extent", "pixels_to_scene", "scene_to_pixels",
    "image_corners", "scene_fps", "Channel", "MarkerPlan", "AnimationPlan", "marker_channels",
    "plan_tracks", "plan_motion", "info_text", "short_name",
)
