"""Fused, low-overhead evaluation of kinematics and dynamics (internal; no public API).

The public functions of :mod:`.kinematics`, :mod:`.dynamics` and :mod:`.simulate` call this
module and convert its results to their documented layouts.  Everything here is plain numpy.

Why it looks like this (measured on the 2-core target machine, numpy 1.26, OpenBLAS)
----------------------------------------------------------------------------------
* A numpy call costs 0.3-1.5 us however small its arrays; a stacked ``matmul`` costs about
  30-40 ns per 3 x 3 or 6 x 6 product; an elementwise pass over 10^5 doubles about 20 us.  One
  state (B = 1) is therefore bound by the *number* of numpy calls, a batch of 256 by the number
  of passes over (segments x batch x 36) arrays.  Most helpers below have a "small" path (one
  ``matmul`` with a constant operator, e.g. a spatial cross product as a 6 x 6 matrix) and a
  "large" path (a few elementwise passes over component views).
* Layout is **segment-major**: arrays are (13, ..., B, ...) with the 13 segments in
  breadth-first order (:data:`ORDER`): a tree level is a contiguous slice, the children of one
  parent are adjacent, gathers over segments copy whole blocks and tree sums are slice sums.
* The DOFs of a joint are its **slots**: (13, 3, B) arrays, slot j of segment i holding the
  j-th rotational DOF of i's joint (root: rz, rx, ry; its translations are handled apart).
  1- and 2-DOF joints are padded with slots of zero motion subspace, so that a tree level is
  one batch of (n, k, B, 6) subspaces.  Springs, bias forces and accelerations live in this
  layout; the mass matrix uses the **internal DOF order** :data:`EXT_DOF` (3 translations,
  then the real slots in slot order).
* ``cos``/``sin`` are not vectorised for float64 in this numpy build (~9 ns per value) while
  ``tan`` is (~1 ns): large batches use the half-angle tangent.
* Forward dynamics: the articulated-body algorithm (ABA) for batches, the composite-rigid-body
  mass matrix with one Cholesky factorisation for a few states (fewer numpy calls); both in
  world-frame spatial vectors (angular part first, about the world origin).  They are
  cross-checked against the paper's TMT formulation (:mod:`.tmt`) and recursive Newton-Euler
  (:func:`.dynamics.inverse_dynamics`) by the tests.
"""
from __future__ import annotations

import weakref
from typing import Optional

import numpy as np

from .model import TOPOLOGY, BodyModel

_T = TOPOLOGY
NSEG = len(_T.parent)
NDOF = len(_T.dof_segment)
I3 = np.eye(3)

# --------------------------------------------------------------------------------------------
# model-independent constants: breadth-first order, slots, elementary rotations
# --------------------------------------------------------------------------------------------


def _bfs_order() -> np.ndarray:
    order = [0]
    for lvl in _T.levels[1:]:
        pos = {s: i for i, s in enumerate(order)}
        order += sorted(lvl.tolist(), key=lambda s: (pos[int(_T.parent[s])], s))
    return np.array(order)


#: internal index -> skeleton segment index
ORDER = _bfs_order()
#: skeleton segment index -> internal index
POS = np.empty(NSEG, np.intp)
POS[ORDER] = np.arange(NSEG)
#: internal parent index (root -> NSEG, a padding row)
PARENT = np.array([POS[_T.parent[s]] if _T.parent[s] >= 0 else NSEG for s in ORDER])
LEVELS = []
_start = 0
for _lvl in _T.levels:
    LEVELS.append(slice(_start, _start + len(_lvl)))
    _start += len(_lvl)
NLEV = len(LEVELS)

SLOT_DOF = _T.slot_dof[ORDER]                     # (13, 3) DOF index (0 for padding)
SLOT_SIGN = _T.slot_sign[ORDER]                   # (13, 3) +-1, 0 for padding
SLOT_AXIS = _T.slot_axis[ORDER]                   # (13, 3)
NSLOT = np.count_nonzero(SLOT_SIGN, axis=1)       # (13,)
LEVEL_K = [int(NSLOT[sl].max()) for sl in LEVELS]
LEVEL_PADDED = [bool(NSLOT[sl].min() < LEVEL_K[L]) for L, sl in enumerate(LEVELS)]
ROT = _T.rot_dofs                                 # (26,) rotational DOFs
#: flat slot index (i * 3 + j) of every rotational DOF, in DOF order
ROT_FLAT = np.array([POS[_T.dof_segment[k]] * 3
                     + int(np.flatnonzero((SLOT_DOF[POS[_T.dof_segment[k]]] == k)
                                          & (SLOT_SIGN[POS[_T.dof_segment[k]]] != 0))[0])
                     for k in ROT])
#: the real (non-padding) slots in slot order; internal DOF order = 3 translations + these
REAL = np.flatnonzero(SLOT_SIGN.reshape(-1) != 0)
EXT_DOF = np.concatenate([[0, 1, 2], SLOT_DOF.reshape(-1)[REAL]])   # ext position -> DOF
EXT_OF_DOF = np.empty(NDOF, np.intp)
EXT_OF_DOF[EXT_DOF] = np.arange(NDOF)

ANC = np.zeros((NSEG, NSEG))                      # [s, a] = 1: a is s or an ancestor of s
for _s in range(NSEG):
    _a = _s
    while _a < NSEG:
        ANC[_s, _a] = 1.0
        _a = PARENT[_a]
DESC = np.ascontiguousarray(ANC.T)


def _parent_index(sl: slice):
    """Parents of the segments in ``sl``: a slice when they are one segment (broadcast) or
    consecutive, else an index array."""
    p = PARENT[sl]
    if np.all(p == p[0]):
        return slice(int(p[0]), int(p[0]) + 1)
    if np.all(np.diff(p) == 1):
        return slice(int(p[0]), int(p[-1]) + 1)
    return p


def _groups(sl: slice):
    """How the children in level ``sl`` add into their parents: a list of (parent slice,
    child slice relative to the level, sum over the children?)."""
    out = []
    idx = list(range(sl.start, sl.stop))
    i = 0
    while i < len(idx):
        j = i
        while j + 1 < len(idx) and PARENT[idx[j + 1]] == PARENT[idx[i]]:
            j += 1
        if j > i:
            p = int(PARENT[idx[i]])
            out.append((slice(p, p + 1), slice(i, j + 1), True))
            i = j + 1
            continue
        j = i                  # a run of single children with consecutive parents
        while (j + 1 < len(idx) and PARENT[idx[j + 1]] == PARENT[idx[j]] + 1
               and (j + 2 >= len(idx) or PARENT[idx[j + 2]] != PARENT[idx[j + 1]])):
            j += 1
        out.append((slice(int(PARENT[idx[i]]), int(PARENT[idx[j]]) + 1), slice(i, j + 1),
                    False))
        i = j + 1
    return out


LEVEL_PAR = [None] + [_parent_index(sl) for sl in LEVELS[1:]]
LEVEL_GROUPS = [None] + [_groups(sl) for sl in LEVELS[1:]]

# elementary rotation of every slot, flattened 3 x 3: E = BASE + cos * KC + sin * KS
# (Rodrigues about a coordinate axis a: a a^T + c (I - a a^T) + s [a]x); padding -> identity
_EB = np.zeros((NSEG, 3, 9))
_EC = np.zeros((NSEG, 3, 9))
_ES = np.zeros((NSEG, 3, 9))
for _i in range(NSEG):
    for _j in range(3):
        if SLOT_SIGN[_i, _j] == 0:
            _EB[_i, _j, [0, 4, 8]] = 1.0
            continue
        _a = SLOT_AXIS[_i, _j]
        _b, _c = (_a + 1) % 3, (_a + 2) % 3
        _EB[_i, _j, 4 * _a] = 1.0
        _EC[_i, _j, 4 * _b] = _EC[_i, _j, 4 * _c] = 1.0
        _ES[_i, _j, 3 * _c + _b] = SLOT_SIGN[_i, _j]       # the DOF sign folded into sin
        _ES[_i, _j, 3 * _b + _c] = -SLOT_SIGN[_i, _j]
E_BASE = _EB[:, :, None]                          # (13, 3, 1, 9)
E_COS = _EC[:, :, None]
E_SIN = _ES[:, :, None]
# world axis of slot j = column SLOT_AXIS of the partial product P_src (P_0 = R_p E_0,
# P_1 = R_p E_0 E_1, P_2 = R); a level whose joints have k < 3 slots computes fewer of them
AX_SRC = np.zeros((NSEG, 3), np.intp)
for _L, _sl in enumerate(LEVELS):
    for _i in range(_sl.start, _sl.stop):
        for _j in range(3):
            AX_SRC[_i, _j] = _j if _j < LEVEL_K[_L] - 1 else 2
AX_SEG = np.arange(NSEG)[:, None]
AX_COL = SLOT_AXIS
AX_SIGN = SLOT_SIGN[:, :, None, None].astype(float)   # (13, 3, 1, 1)
# identity padding of the joint-space inertia of padded slots (ABA)
PAD = np.zeros((NSEG, 1, 3, 3))
for _i in range(NSEG):
    for _j in range(NSLOT[_i], 3):
        PAD[_i, 0, _j, _j] = 1.0
# Levi-Civita as (3, 9): [a]x = (a @ EPS9).reshape(3, 3)
EPS9 = np.zeros((3, 9))
for _i, _j, _k in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):
    EPS9[_k, 3 * _i + _j] = -1.0
    EPS9[_k, 3 * _j + _i] = 1.0
# spatial cross-product operators as 6 x 36 maps: crm(v) = [[w]x, 0; [v0]x, [w]x] (motion),
# crf(v) = -crm(v)^T = [[w]x, [v0]x; 0, [w]x] (force)
CRM = np.zeros((6, 36))
CRF = np.zeros((6, 36))
for _k in range(3):
    for _i in range(3):
        for _j in range(3):
            e = EPS9[_k, 3 * _i + _j]
            CRM[_k, 6 * _i + _j] = CRM[_k, 6 * (3 + _i) + 3 + _j] = e
            CRM[3 + _k, 6 * (3 + _i) + _j] = e
            CRF[_k, 6 * _i + _j] = CRF[_k, 6 * (3 + _i) + 3 + _j] = e
            CRF[3 + _k, 6 * _i + 3 + _j] = e
# spatial inertia about the origin, linear in the features
# [Ic (9), m c c^T (9), m |c|^2, m c (3), m]:  [[Ic + m(|c|^2 - c c^T), m [c]x], [-m [c]x, m 1]]
G6 = np.zeros((23, 36))
for _i in range(3):
    for _j in range(3):
        G6[3 * _i + _j, 6 * _i + _j] = 1.0
        G6[9 + 3 * _i + _j, 6 * _i + _j] = -1.0
        for _k in range(3):
            G6[19 + _k, 6 * _i + 3 + _j] = EPS9[_k, 3 * _i + _j]
            G6[19 + _k, 6 * (3 + _i) + _j] = -EPS9[_k, 3 * _i + _j]
    G6[18, 7 * _i] = 1.0
    G6[22, 7 * (3 + _i)] = 1.0
# composite-rigid-body assembly mask in the internal DOF order: H[k, l] = S_k . F_l is kept
# when k's segment is l's segment or an ancestor of it, halved on the joint's own block
_SEG_EXT = np.concatenate([[0, 0, 0], (REAL // 3)])
_AM = ANC[_SEG_EXT][:, _SEG_EXT].T.copy()
AMASK = _AM - 0.5 * (_AM * _AM.T)
_AUG = np.zeros((2 * NDOF, 2 * NDOF))
_AUG[NDOF:, :NDOF] = np.eye(NDOF)
_AUG[:NDOF, NDOF:] = np.eye(NDOF)
_AUG[NDOF:, NDOF:] = 1e20 * np.eye(NDOF)

#: stacks of at most this many small matrices use one ``matmul``; larger ones column sums
SMALL = 64
#: angle arrays larger than this use the half-angle tangent
TAN_MIN = 64
#: batches of at least this many states use the articulated-body algorithm, smaller ones the
#: composite-rigid-body mass matrix + Cholesky (fewer numpy calls)
ABA_MIN_BATCH = 12
#: batches of at least this many states use the structure-of-arrays engine (:mod:`._batch`)
BATCH_MIN = 12
#: batches below this many states (and single states with per-member parameters) take
#: :mod:`._small` (the single-state arrangement with a batch axis: fewest numpy calls,
#: composite-rigid-body mass matrix), and so do batches below :attr:`RHS.crba_below`.  A
#: right-hand side with contact, ms, best of 7 x 100, few-state / batch-first CRBA / default
#: path: 2 states 0.30 / 0.55 / 0.51, 3: 0.34 / 0.59 / 0.55, 6: 0.50 / 0.84 / 0.78, 12: 0.97 /
#: 1.13 / 1.28 (ABA), 20: 1.18 / 1.50 / 1.35, 27: 1.51 / 1.77 / 1.40
SMALL_BELOW = 20
#: segment x batch sizes up to this (every batch of this engine) build the spatial inertias
#: by one feature matmul
FEATS_MAX = NSEG * (BATCH_MIN - 1)


# --------------------------------------------------------------------------------------------
# small dense helpers (size-adaptive)
# --------------------------------------------------------------------------------------------

def cross(a: np.ndarray, b: np.ndarray, out: Optional[np.ndarray] = None) -> np.ndarray:
    """Cross product over the last axis (broadcasting)."""
    if out is None and max(a.size, b.size) <= 3 * SMALL:
        return ((a @ EPS9).reshape(a.shape[:-1] + (3, 3)) @ b[..., None])[..., 0]
    if out is None:
        out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    np.multiply(a1, b2, out=out[..., 0])
    out[..., 0] -= a2 * b1
    np.multiply(a2, b0, out=out[..., 1])
    out[..., 1] -= a0 * b2
    np.multiply(a0, b1, out=out[..., 2])
    out[..., 2] -= a1 * b0
    return out


def skew(a: np.ndarray) -> np.ndarray:
    """Cross-product matrices (..., 3, 3) of vectors (..., 3)."""
    return (a @ EPS9).reshape(a.shape[:-1] + (3, 3))


def crossm(v: np.ndarray, m: np.ndarray) -> np.ndarray:
    """Spatial motion cross product ``v x m`` over the last axis (6 = angular, linear)."""
    if max(v.size, m.size) <= 6 * SMALL:
        return ((v @ CRM).reshape(v.shape[:-1] + (6, 6)) @ m[..., None])[..., 0]
    out = np.empty(np.broadcast_shapes(v.shape, m.shape))
    w, v0, mw = v[..., :3], v[..., 3:], m[..., :3]
    cross(w, mw, out=out[..., :3])
    cross(w, m[..., 3:], out=out[..., 3:])
    out[..., 3:] += cross(v0, mw)
    return out


def crossf(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Spatial force cross product ``v x* f`` (6 = moment, force)."""
    if max(v.size, f.size) <= 6 * SMALL:
        return ((v @ CRF).reshape(v.shape[:-1] + (6, 6)) @ f[..., None])[..., 0]
    out = np.empty(np.broadcast_shapes(v.shape, f.shape))
    w, F = v[..., :3], f[..., 3:]
    cross(w, f[..., :3], out=out[..., :3])
    out[..., :3] += cross(v[..., 3:], F)
    cross(w, F, out=out[..., 3:])
    return out


def mv(M: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``M v`` over the last two / one axes."""
    if M.size <= SMALL * M.shape[-1] * M.shape[-2]:
        return (M @ v[..., None])[..., 0]
    out = M[..., :, 0] * v[..., 0, None]
    for j in range(1, M.shape[-1]):
        out += M[..., :, j] * v[..., j, None]
    return out


def mtv(M: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``M^T v`` over the last two / one axes."""
    if M.size <= SMALL * M.shape[-1] * M.shape[-2]:
        return (v[..., None, :] @ M)[..., 0, :]
    out = M[..., 0, :] * v[..., 0, None]
    for j in range(1, M.shape[-2]):
        out += M[..., j, :] * v[..., j, None]
    return out


def mm(A: np.ndarray, B: np.ndarray, out: Optional[np.ndarray] = None) -> np.ndarray:
    """``A B`` for stacks of small (m, k) x (k, n) matrices with k <= 3."""
    if A.size <= SMALL * A.shape[-1] * A.shape[-2]:
        return np.matmul(A, B, out=out)
    if out is None:
        out = np.empty(np.broadcast_shapes(A.shape[:-1] + (B.shape[-1],),
                                           B.shape[:-2] + (A.shape[-2], B.shape[-1])))
    np.multiply(A[..., :, 0, None], B[..., None, 0, :], out=out)
    for j in range(1, A.shape[-1]):
        out += A[..., :, j, None] * B[..., None, j, :]
    return out


def dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Inner product over the last axis."""
    return np.einsum("...i,...i->...", a, b)


_R1 = np.array([1, 2, 0])[:, None]
_R2 = np.array([2, 0, 1])[:, None]
_C1 = np.array([1, 2, 0])[None, :]
_C2 = np.array([2, 0, 1])[None, :]


def inv3(M: np.ndarray) -> np.ndarray:
    """Closed-form inverse of (..., 3, 3) matrices (adjugate / determinant)."""
    if M.size <= 9 * SMALL:
        cof = M[..., _R1, _C1] * M[..., _R2, _C2] - M[..., _R1, _C2] * M[..., _R2, _C1]
        det = np.sum(M[..., 0, :] * cof[..., 0, :], axis=-1)
        return np.swapaxes(cof, -1, -2) / det[..., None, None]
    m = [[M[..., i, j] for j in range(3)] for i in range(3)]
    out = np.empty(M.shape)
    for i in range(3):               # cofactor C_ij goes to out[j, i] (adjugate)
        i1, i2 = (i + 1) % 3, (i + 2) % 3
        for j in range(3):
            j1, j2 = (j + 1) % 3, (j + 2) % 3
            c = out[..., j, i]
            np.multiply(m[i1][j1], m[i2][j2], out=c)
            c -= m[i1][j2] * m[i2][j1]
    det = m[0][0] * out[..., 0, 0]
    det += m[0][1] * out[..., 1, 0]
    det += m[0][2] * out[..., 2, 0]
    out /= det[..., None, None]
    return out


def inv2(M: np.ndarray) -> np.ndarray:
    """Closed-form inverse of (..., 2, 2) matrices."""
    out = np.empty(M.shape)
    idet = 1.0 / (M[..., 0, 0] * M[..., 1, 1] - M[..., 0, 1] * M[..., 1, 0])
    np.multiply(M[..., 1, 1], idet, out=out[..., 0, 0])
    np.multiply(M[..., 0, 0], idet, out=out[..., 1, 1])
    np.multiply(M[..., 0, 1], -idet, out=out[..., 0, 1])
    np.multiply(M[..., 1, 0], -idet, out=out[..., 1, 0])
    return out


def solve6(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Solve symmetric positive definite (..., 6, 6) systems by 3 x 3 block elimination."""
    A11, A12, A22 = A[..., :3, :3], A[..., :3, 3:], A[..., 3:, 3:]
    b1, b2 = b[..., :3], b[..., 3:]
    A22i = inv3(A22)
    G = mm(A12, A22i)
    A21 = np.swapaxes(A12, -1, -2)
    x = np.empty(b.shape)
    x1 = x[..., :3]
    x1[...] = mv(inv3(A11 - mm(G, A21)), b1 - mv(G, b2))
    x[..., 3:] = mv(A22i, b2 - mv(A21, x1))
    return x


# --------------------------------------------------------------------------------------------
# per-model constants and per-batch-size buffers
# --------------------------------------------------------------------------------------------

class ModelData:
    """Constants of one :class:`BodyModel` in the internal layout (cached per model)."""

    def __init__(self, model: BodyModel) -> None:
        self.model = model
        off = np.asarray(model.joint_offset)[ORDER]                  # (13, 3) in the parent
        com = np.asarray(model.com)[ORDER]
        self.cseg = POS[np.asarray(model.contact_segment)]           # (P,)
        self.n_contacts = P = len(self.cseg)
        # points fixed in segments: child offsets (in the parent), COMs, contact points
        self.pts_seg = np.concatenate([PARENT[1:], np.arange(NSEG), self.cseg])
        loc = np.concatenate([off[1:], com, np.asarray(model.contact_local)])
        self.pts_col = loc[:, None, :, None]                          # (npts, 1, 3, 1)
        self.pts_b = [loc[:, None, j, None] for j in range(3)]       # (npts, 1, 1) each
        self.anc1 = np.ascontiguousarray(ANC[:, 1:])                  # (13, 12) offsets -> origins
        self.site_seg = POS[np.asarray(model.site_segment)]
        self.site_local = np.asarray(model.site_local)
        self.mass = np.asarray(model.mass)[ORDER].copy()             # (13,)
        self.mass3 = self.mass[:, None, None]                         # (13, 1, 1)
        Ib = np.asarray(model.inertia)[ORDER]
        self.inertia = Ib[:, None]                                    # (13, 1, 3, 3)
        self.inertia_diag = bool(np.all(Ib == np.einsum("sii->si", Ib)[:, :, None] * I3))
        self.inertia_d = np.einsum("sii->si", Ib)[:, None, None, :]  # (13, 1, 1, 3)
        self.gravity = np.asarray(model.gravity, dtype=float).copy()
        # contact points grouped by segment: (segment slice, points per segment)
        segs = np.unique(self.cseg)
        counts = [int(np.sum(self.cseg == s)) for s in segs]
        grouped = (P > 0 and len(set(counts)) == 1 and np.all(np.diff(segs) == 1)
                   and np.array_equal(self.cseg, np.repeat(segs, counts[0])))
        self.contact_group = (slice(int(segs[0]), int(segs[-1]) + 1), counts[0]) \
            if grouped else None
        self.contact_agg = (self.cseg[None, :] == np.arange(NSEG)[:, None]).astype(float)


class BufferCache:
    """Per-batch-size :class:`Buffers`, owned by one caller (an RHS or a Workspace)."""

    def __init__(self, md: ModelData) -> None:
        self.md = md
        self._by_b = {}

    def __call__(self, B: int) -> "Buffers":
        buf = self._by_b.get(B)
        if buf is None:
            if len(self._by_b) > 4:
                self._by_b.clear()
            buf = self._by_b[B] = Buffers(self.md, B)
        return buf


class Buffers:
    """Arrays with constant parts, reused between evaluations of one batch size."""

    def __init__(self, md: ModelData, B: int) -> None:
        self.feats = np.zeros((NSEG, B, 23))
        self.feats[..., 22] = md.mass[:, None]
        self.Sx = np.zeros((NDOF, B, 6))            # subspaces in the internal DOF order
        for i in range(3):
            self.Sx[i, :, 3 + i] = 1.0
        self.Fx = np.empty((NDOF, B, 6))
        self.aug = np.empty((B, 2 * NDOF, 2 * NDOF))
        self.aug[:] = _AUG
        self.Vx = np.zeros((NSEG + 1, B, 6))        # twists + the root's "parent" twist


_CACHE: "weakref.WeakKeyDictionary[BodyModel, ModelData]" = weakref.WeakKeyDictionary()


def model_data(model: BodyModel) -> ModelData:
    md = _CACHE.get(model)
    if md is None:
        md = _CACHE[model] = ModelData(model)
    return md


# --------------------------------------------------------------------------------------------
# kinematics
# --------------------------------------------------------------------------------------------

class State:
    """Internal-layout quantities of one batch of states (filled step by step).

    q, qd (B, 29); ang, qds (13, 3, B) slot angles and rates; P (3, 13, B, 3, 3) partial
    rotation products (P[2] = R); origin, com (13, B, 3); cpos (P, B, 3); S (13, 3, B, 6);
    V (13, B, 6) twists; c (13, B, 6) velocity-product accelerations; I6 (13, B, 6, 6);
    IV (13, B, 6) spatial momenta.
    """

    __slots__ = ("B", "buf", "q", "qd", "ang", "P", "R", "origin", "com", "cpos", "S", "qds",
                 "V", "c", "I6", "IV")

    def __init__(self, B: int, buf: Buffers) -> None:
        self.B, self.buf = B, buf
        self.qd = self.S = self.V = self.c = self.I6 = self.IV = None


def slots(x: np.ndarray) -> np.ndarray:
    """(B, 29) DOF values -> (13, 3, B) slots (padding slots hold DOF 0's value)."""
    return x.T[SLOT_DOF]


def fk(md: ModelData, q: np.ndarray, buffers: Optional[BufferCache] = None) -> State:
    """Rotations, partial products (DOF axes), origins, COMs and contact points of q (B, 29).

    ``buffers`` (owned by the caller) supplies reusable arrays; without it they are fresh."""
    B = q.shape[0]
    st = State(B, buffers(B) if buffers is not None else Buffers(md, B))
    st.q = q
    ang = st.ang = q.T[SLOT_DOF]                                      # (13, 3, B)
    if ang.size > TAN_MIN:
        t = np.tan(0.5 * ang)
        c = t * t
        s = 1.0 + c
        np.divide(2.0, s, out=s)            # s = 2 / (1 + t^2)
        c *= -0.5
        c += 0.5
        c *= s                              # c = (1 - t^2) / (1 + t^2)
        s *= t                              # s = 2 t / (1 + t^2)
    else:
        c, s = np.cos(ang), np.sin(ang)
    E = c[..., None] * E_COS
    E += E_BASE
    E += s[..., None] * E_SIN
    E = E.reshape(NSEG, 3, B, 3, 3)
    E0, E1, E2 = E[:, 0], E[:, 1], E[:, 2]                            # (13, B, 3, 3)
    P = st.P = np.empty((3, NSEG, B, 3, 3))
    P0, P1, R = P[0], P[1], P[2]
    st.R = R
    P0[0] = E0[0]                                                     # root: R_parent = I
    mm(E0[0:1], E1[0:1], out=P1[0:1])
    mm(P1[0:1], E2[0:1], out=R[0:1])
    for L in range(1, NLEV):
        sl, k = LEVELS[L], LEVEL_K[L]
        Rp = R[LEVEL_PAR[L]]
        if k == 1:
            mm(Rp, E0[sl], out=R[sl])
        elif k == 2:
            mm(Rp, E0[sl], out=P0[sl])
            mm(P0[sl], E1[sl], out=R[sl])
        else:
            mm(Rp, E0[sl], out=P0[sl])
            mm(P0[sl], E1[sl], out=P1[sl])
            mm(P1[sl], E2[sl], out=R[sl])
    # points fixed in segments: child offsets, COMs, contact points
    Rg = R[md.pts_seg]                                               # (npts, B, 3, 3)
    if Rg.size <= 9 * SMALL:
        W = (Rg @ md.pts_col)[..., 0]
    else:
        l0, l1, l2 = md.pts_b
        W = Rg[..., 0] * l0
        W += Rg[..., 1] * l1
        W += Rg[..., 2] * l2
    n = NSEG - 1
    origin = st.origin = (md.anc1 @ W[:n].reshape(n, -1)).reshape(NSEG, B, 3)
    origin += q[:, 0:3]
    st.com = origin + W[n:n + NSEG]
    st.cpos = origin[md.cseg]
    st.cpos += W[n + NSEG:]
    return st


def axes(st: State) -> np.ndarray:
    """World DOF axes (13, 3, B, 3) (zero for padding slots)."""
    ax = st.P[AX_SRC, AX_SEG, :, :, AX_COL]                          # (13, 3, B, 3)
    ax *= AX_SIGN
    return ax


def points(st: State, seg: np.ndarray, local: np.ndarray) -> np.ndarray:
    """World positions (n, B, 3) of points ``local`` (n, 3) fixed in internal segments."""
    return st.origin[seg] + mv(st.R[seg], local[:, None, :])


def motion(md: ModelData, st: State, qd: np.ndarray) -> State:
    """Motion subspaces S (13, 3, B, 6), twists V, velocity-product accelerations c."""
    B = st.B
    st.qd = qd
    S = st.S = np.empty((NSEG, 3, B, 6))
    ax = axes(st)
    S[..., :3] = ax
    if ax.size <= 9 * SMALL:
        S[..., 3:] = cross(st.origin[:, None], ax)
    else:
        cross(st.origin[:, None], ax, out=S[..., 3:])
    qds = st.qds = qd.T[SLOT_DOF]                                      # (13, 3, B)
    SQ = S * qds[..., None]                                            # (13, 3, B, 6)
    Vj = SQ.sum(axis=1)                                                # (13, B, 6)
    Vj[0, :, 3:] += qd[:, 0:3]                                         # root translation
    Vx = st.buf.Vx                                                     # row 13: [0, v_root]
    np.matmul(ANC, Vj.reshape(NSEG, -1), out=Vx[:NSEG].reshape(NSEG, -1))
    Vx[NSEG, :, 3:] = qd[:, 0:3]
    st.V = Vx[:NSEG].copy()
    # c = sum_j (twist before slot j) x (S_j qd_j); the twist before slot 0 is the parent's
    Vb = np.cumsum(SQ, axis=1)
    Vb -= SQ
    Vb += Vx[PARENT][:, None]
    st.c = crossm(Vb, SQ).sum(axis=1)
    return st


def inertias(md: ModelData, st: State) -> State:
    """Spatial inertias about the world origin (13, B, 6, 6) and momenta I V (13, B, 6)."""
    B, R, com = st.B, st.R, st.com
    Rt = np.swapaxes(R, -1, -2)
    X = R * md.inertia_d if md.inertia_diag else mm(R, md.inertia)    # R I
    if B * NSEG <= FEATS_MAX:
        f = st.buf.feats                          # [Ic (9), m c c^T (9), m |c|^2, m c, m]
        np.matmul(X, Rt, out=f[..., 0:9].reshape(NSEG, B, 3, 3))
        h = np.multiply(com, md.mass3, out=f[..., 19:22])
        np.multiply(h[..., :, None], com[..., None, :], out=f[..., 9:18].reshape(NSEG, B, 3, 3))
        np.einsum("sbi,sbi->sb", h, com, out=f[..., 18])
        st.I6 = (f @ G6).reshape(NSEG, B, 6, 6)
    else:
        I6 = st.I6 = np.empty((NSEG, B, 6, 6))
        TL = I6[..., :3, :3]
        mm(X, Rt, out=TL)                                             # R I R^T
        h = com * md.mass3
        TL -= h[..., :, None] * com[..., None, :]
        mc2 = dot(h, com)                                             # m |c|^2
        for i in range(3):
            TL[..., i, i] += mc2
        TR = I6[..., :3, 3:]
        TR[..., 0, 0] = TR[..., 1, 1] = TR[..., 2, 2] = 0.0
        np.negative(h[..., 2], out=TR[..., 0, 1])
        TR[..., 0, 2] = h[..., 1]
        TR[..., 1, 0] = h[..., 2]
        np.negative(h[..., 0], out=TR[..., 1, 2])
        np.negative(h[..., 1], out=TR[..., 2, 0])
        TR[..., 2, 1] = h[..., 0]
        np.negative(TR, out=I6[..., 3:, :3])
        BR = I6[..., 3:, 3:]
        BR[...] = 0.0
        m = md.mass[:, None]
        BR[..., 0, 0] = BR[..., 1, 1] = BR[..., 2, 2] = m
    st.IV = mv(st.I6, st.V)
    return st


def state(md: ModelData, q: np.ndarray, qd: np.ndarray,
          buffers: Optional[BufferCache] = None) -> State:
    st = fk(md, q, buffers)
    motion(md, st, qd)
    inertias(md, st)
    return st


# --------------------------------------------------------------------------------------------
# dynamics
# --------------------------------------------------------------------------------------------

def aba(md: ModelData, st: State, tau_s: np.ndarray, f_ext: Optional[np.ndarray] = None,
        tau_root: Optional[np.ndarray] = None, f_seg: Optional[slice] = None) -> np.ndarray:
    """Articulated-body algorithm: qdd (B, 29) in DOF order.

    ``tau_s`` (13, 3, B) joint forces in slots (padding ignored); ``f_ext`` external wrenches
    about the world origin, (13, B, 6) or, with ``f_seg``, only those of the segments in that
    slice; ``tau_root`` (B, 6) root generalised forces.

    Per tree depth (leaves first) with the k <= 3 DOFs of each joint as rows ``St`` (k x 6):
    ``U^T = St IA``, ``D = U^T St^T``, ``u = tau - St pA``, ``Ia = IA - U D^-1 U^T``,
    ``pa = pA + Ia c + U D^-1 u``, accumulated into the parents; then the root's 6 x 6 system
    and a forward pass ``qdd = D^-1 (u - U^T a')``, ``a = a' + S qdd``.
    """
    B, S, c = st.B, st.S, st.c
    pA = crossf(st.V, st.IV)
    if f_ext is not None:
        if f_seg is None:
            pA -= f_ext
        else:
            pA[f_seg] -= f_ext
    IA = st.I6.copy()
    saved = []
    for L in range(NLEV - 1, 0, -1):
        sl, k = LEVELS[L], LEVEL_K[L]
        IAl, pAl = IA[sl], pA[sl]
        if k == 1:
            s = S[sl, 0]                                              # (n, B, 6)
            U = mv(IAl, s)
            Di = 1.0 / dot(U, s)
            u = tau_s[sl, 0] - dot(s, pAl)
            DU = U * Di[..., None]
            Ia = IAl - U[..., :, None] * DU[..., None, :]
            pa = mv(Ia, c[sl])
            pa += pAl
            pa += DU * u[..., None]
            saved.append((Di, u, DU, s))
        else:
            St = np.swapaxes(S[sl, :k], 1, 2)                         # (n, B, k, 6)
            Ut = St @ IAl                                             # U^T (IA symmetric)
            Dm = Ut @ np.swapaxes(St, -1, -2)
            if LEVEL_PADDED[L]:
                Dm += PAD[sl, :, :k, :k]
            Di = inv3(Dm) if k == 3 else inv2(Dm)
            u = np.swapaxes(tau_s[sl, :k], 1, 2) - mv(St, pAl)        # (n, B, k)
            DUt = mm(Di, Ut)
            Ia = IAl - np.swapaxes(Ut, -1, -2) @ DUt
            pa = mv(Ia, c[sl])
            pa += pAl
            pa += mtv(DUt, u)
            saved.append((Di, u, DUt, St))
        for par, ch, summed in LEVEL_GROUPS[L]:
            if summed:
                IA[par] += Ia[ch].sum(axis=0)
                pA[par] += pa[ch].sum(axis=0)
            else:
                IA[par] += Ia[ch]
                pA[par] += pa[ch]
    # floating root: the 6-DOF joint transmits f = S0^-T tau_root
    f0 = -pA[0]
    A = np.swapaxes(S[0, :, :, :3], 0, 1).swapaxes(-1, -2)           # (B, 3, 3) cols = axes
    p0 = st.origin[0]
    if tau_root is not None and np.any(tau_root):
        F = tau_root[:, 0:3]
        n = mv(inv3(np.swapaxes(A, -1, -2)), tau_root[:, 3:6]) - cross(F, p0)
        f0 = f0 + np.concatenate([n, F], axis=-1)
    a0 = solve6(IA[0], f0)
    x = a0 - c[0]
    x[:, 3:] += md.gravity                                            # a_world = -g
    qs = np.empty((NSEG, 3, B))
    qs[0] = mv(inv3(A), x[:, :3]).T
    qdd = np.empty((B, NDOF))
    qdd[:, 0:3] = x[:, 3:] - cross(p0, x[:, :3])
    acc = np.empty((NSEG, B, 6))
    acc[0] = a0
    for L, (Di, u, DU, St) in zip(range(1, NLEV), saved[::-1]):
        sl, k = LEVELS[L], LEVEL_K[L]
        ap = acc[LEVEL_PAR[L]] + c[sl]
        if k == 1:
            qj = Di * u
            qj -= dot(DU, ap)
            np.multiply(St, qj[..., None], out=acc[sl])
            acc[sl] += ap
            qs[sl, 0] = qj
        else:
            qj = mv(Di, u)
            qj -= mv(DU, ap)
            acc[sl] = mtv(St, qj)
            acc[sl] += ap
            qs[sl, :k] = np.swapaxes(qj, 1, 2)
    qdd[:, ROT] = qs.reshape(NSEG * 3, B)[ROT_FLAT].T
    return qdd


def dof_subspaces(st: State) -> np.ndarray:
    """Motion subspaces in DOF order (B, 29, 6)."""
    B = st.B
    S29 = np.zeros((B, NDOF, 6))
    S29[:, 0, 3] = S29[:, 1, 4] = S29[:, 2, 5] = 1.0
    S29[:, ROT] = st.S.reshape(NSEG * 3, B, 6)[ROT_FLAT].transpose(1, 0, 2)
    return S29


def mass_matrix_ext(md: ModelData, st: State) -> np.ndarray:
    """Joint-space mass matrix (B, 29, 29) in the internal DOF order :data:`EXT_DOF`, by
    composite rigid bodies: ``M_kl = S_k^T Ic_l S_l`` for k at or above l in the tree."""
    B, buf = st.B, st.buf
    Ic = (DESC @ st.I6.reshape(NSEG, -1)).reshape(NSEG, B, 6, 6)
    F39 = (st.S[..., None, :] @ Ic[:, None])[..., 0, :]               # (13, 3, B, 6)
    Sx, Fx = buf.Sx, buf.Fx
    st.S.reshape(NSEG * 3, B, 6).take(REAL, axis=0, out=Sx[3:])
    F39.reshape(NSEG * 3, B, 6).take(REAL, axis=0, out=Fx[3:])
    Fx[0:3] = Ic[0, :, :, 3:].transpose(2, 0, 1)
    H = Sx.transpose(1, 0, 2) @ Fx.transpose(1, 2, 0)
    H *= AMASK
    return H


def crba(md: ModelData, st: State, tau_s: np.ndarray, f_ext: Optional[np.ndarray] = None,
         tau_root: Optional[np.ndarray] = None, f_seg: Optional[slice] = None) -> np.ndarray:
    """qdd (B, 29) = M^-1 (tau - bias): composite-rigid-body mass matrix, a world-frame
    Newton-Euler bias and one Cholesky solve; arguments as :func:`aba` (here the root's
    rotational forces come from the root's slots of ``tau_s``, only its translational ones
    from ``tau_root``)."""
    B, buf = st.B, st.buf
    I6, c = st.I6, st.c
    H = mass_matrix_ext(md, st)
    aug = buf.aug
    np.add(H, np.swapaxes(H, -1, -2), out=aug[:, :NDOF, :NDOF])
    # bias: forces with qdd = 0 (the world accelerating at -g)
    acc = (ANC @ c.reshape(NSEG, -1)).reshape(NSEG, B, 6)
    acc[..., 3:] -= md.gravity
    f = mv(I6, acc)
    f += crossf(st.V, st.IV)
    if f_ext is not None:
        if f_seg is None:
            f -= f_ext
        else:
            f[f_seg] -= f_ext
    ft = (DESC @ f.reshape(NSEG, -1)).reshape(NSEG, B, 6)
    rhs_s = tau_s - np.einsum("sjbk,sbk->sjb", st.S, ft)
    rhs = np.empty((NDOF, B))
    np.negative(ft[0, :, 3:].T, out=rhs[0:3])
    if tau_root is not None:
        rhs[0:3] += tau_root[:, 0:3].T
    rhs_s.reshape(NSEG * 3, B).take(REAL, axis=0, out=rhs[3:])
    x = cholesky_solve(aug, rhs.T)
    return x[:, EXT_OF_DOF]


def cholesky_solve(aug: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Solve ``M x = b`` (B, n) given the augmented matrix ``[[M, I], [I, c I]]`` (B, 2n, 2n).

    ``np.linalg.solve`` (LU) is multi-threaded by OpenBLAS even at n = 29 and takes 0.02-6 ms
    per call on a loaded machine; ``cholesky`` is not.  The Cholesky factor of the augmented
    matrix (c huge, only there to keep it positive definite) holds ``L^-T`` in its lower-left
    block, so ``M^-1 b = L^-T (L^-T)^T b`` needs no triangular solve.
    """
    X = inverse_factor(aug)                                          # L^-T
    return (X @ (b[:, None, :] @ X)[:, 0, :, None])[..., 0]


def inverse_factor(aug: np.ndarray, what: str = "mass matrix") -> np.ndarray:
    """``L^-T`` (B, n, n) of ``M = L L^T`` from the augmented matrix ``[[M, I], [I, c I]]``
    (B, 2n, 2n) (see :func:`cholesky_solve`): ``M^-1 b = X X^T b``.  A matrix that is not
    positive definite is a :class:`SolverError` naming ``what``."""
    n = aug.shape[-1] // 2
    try:
        L = np.linalg.cholesky(aug)
    except np.linalg.LinAlgError:
        from ..errors import SolverError
        raise SolverError(f"{what} is not positive definite (degenerate model)") from None
    return L[:, n:, :n]


def spd_solve(M: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Solve SPD systems (B, n, n) x = (B, n) with one Cholesky factorisation (see
    :func:`cholesky_solve`)."""
    n = M.shape[-1]
    if n == NDOF:
        aug = _AUG
    else:
        aug = np.zeros((2 * n, 2 * n))
        aug[n:, :n] = aug[:n, n:] = np.eye(n)
        aug[n:, n:] = 1e20 * np.eye(n)
    A = np.empty((M.shape[0], 2 * n, 2 * n))
    A[:] = aug
    A[:, :n, :n] = M
    return cholesky_solve(A, b)


def mass_matrix(md: ModelData, st: State) -> np.ndarray:
    """Joint-space mass matrix (B, 29, 29) in DOF order."""
    H = mass_matrix_ext(md, st)
    M = H + np.swapaxes(H, -1, -2)
    return M[:, EXT_OF_DOF][:, :, EXT_OF_DOF]


# --------------------------------------------------------------------------------------------
# contact, springs and the simulation right-hand side
# --------------------------------------------------------------------------------------------

def contact_wrenches(md: ModelData, st: State, contact):
    """Contact forces (P, B, 3) and the wrenches they exert on the contact segments, about
    the world origin: (wrenches, segment slice) with wrenches (n, B, 6), or (13, B, 6) and
    None when the contact points are not grouped by segment."""
    pos = st.cpos                                                    # (P, B, 3)
    Vc = st.V[md.cseg]                                               # (P, B, 6)
    small = pos.size <= 3 * SMALL
    if small:
        K = skew(pos)
        vel = Vc[..., 3:] - (K @ Vc[..., :3, None])[..., 0]
    else:
        vel = cross(Vc[..., :3], pos)
        vel += Vc[..., 3:]
    w = np.empty(Vc.shape)
    F = contact.forces_pb(pos, vel, out=w[..., 3:])
    if small:
        w[..., :3] = (K @ F[..., None])[..., 0]
    else:
        cross(pos, F, out=w[..., :3])
    if md.contact_group is not None:
        sl, n = md.contact_group
        return F, w.reshape(-1, n, st.B, 6).sum(axis=1), sl
    return F, (md.contact_agg @ w.reshape(md.n_contacts, -1)).reshape(NSEG, st.B, 6), None


class Springs:
    """Joint springs of one phase (Eq. 7) in slot layout."""

    def __init__(self, springs) -> None:
        k, r, d = (np.asarray(getattr(springs, n), dtype=float) for n in
                   ("kappa", "q_rest", "damping"))
        self.kappa, self.q_rest, self.damping = k, r, d
        self.zero = not (np.any(k) or np.any(d))

        def to_slots(a):
            full = np.zeros(a.shape[:-1] + (NDOF,))
            full[..., 6:] = a
            return slots(full.reshape(-1, NDOF)) * (SLOT_SIGN[..., None] != 0)

        self.k_s, self.r_s, self.d_s = to_slots(k), to_slots(r), to_slots(d)
        # (B or 1, 39) slot rows (the few-state path); flat (39,) ones of unbatched parameters
        # (the single-state path)
        self.k_rows, self.r_rows, self.d_rows = (np.ascontiguousarray(a.reshape(NSEG * 3, -1).T)
                                                 for a in (self.k_s, self.r_s, self.d_s))
        self.batched = self.k_s.shape[2] > 1 or self.r_s.shape[2] > 1 or self.d_s.shape[2] > 1
        if not self.batched:
            self.k1, self.r1, self.d1 = self.k_rows[0], self.r_rows[0], self.d_rows[0]

    def torques(self, st: State) -> np.ndarray:
        """Joint torques (13, 3, B) of a state."""
        if self.zero:
            return np.zeros((NSEG, 3, st.B))
        tau = self.r_s - st.ang
        tau *= self.k_s
        tau -= self.d_s * st.qds
        return tau

    def energy(self, q: np.ndarray) -> np.ndarray:
        if self.zero:
            return np.zeros(q.shape[0])
        return 0.5 * np.sum(self.kappa * (q[:, 6:] - self.q_rest) ** 2, axis=-1)


class RHS:
    """``y' = f(t, y)`` of the model for states ``y = [q, qd]`` (B, 58): gravity, joint
    springs (Eq. 7), ground contact (Eq. 8), no root forces.

    Keeps the internal state of the last evaluation (``last_y``, ``last``) so that checks of
    the accepted state (energy, penetration) can reuse it.
    """

    def __init__(self, model: BodyModel, springs, contact) -> None:
        from . import _batch
        self.md = model_data(model)
        self.springs = Springs(springs)
        self.contact = contact
        self.last_y: Optional[np.ndarray] = None
        self.last = None
        self.last_aug: Optional[np.ndarray] = None    # the last CRBA's augmented matrix
        self._b = _batch
        self.bd = _batch.batch_data(self.md)
        self.bsprings = _batch.Springs(self.springs)
        self.single = None
        self.small: dict = {}                          # batch size -> _small.Small
        self.buffers = BufferCache(self.md)
        self.pool = _batch.Pool()
        #: batches smaller than this take a composite-rigid-body path (the few-state one of
        #: :mod:`._small`) whatever :data:`SMALL_BELOW`, :data:`ABA_MIN_BATCH` and
        #: :data:`BATCH_MIN` say (set by an integrator that needs the mass matrix,
        #: :data:`core.physics.rosw.CRBA_BELOW`); 0: the size thresholds decide
        self.crba_below = 0

    def __call__(self, t: float, y: np.ndarray) -> np.ndarray:
        md = self.md
        if y.shape[0] == 1 and not self.springs.batched:
            if self.single is None:
                from ._single import Single
                self.single = Single(md)
            out = np.empty(y.shape)
            out[0, :NDOF] = y[0, NDOF:]
            out[0, NDOF:] = self.single(y[0], self.springs, self.contact)
            self.last_y, self.last = y, self.single
            self.last_aug = self.single.aug
            return out
        if y.shape[0] < max(SMALL_BELOW, self.crba_below):
            B = y.shape[0]
            sm = self.small.get(B)
            if sm is None:
                from ._small import Small
                sm = self.small[B] = Small(md, B)
            out = np.empty(y.shape)
            out[:, :NDOF] = y[:, NDOF:]
            out[:, NDOF:] = sm(y, self.springs, self.contact)
            self.last_y, self.last, self.last_aug = y, sm, sm.aug
            return out
        if y.shape[0] >= max(BATCH_MIN, self.crba_below):
            qdd, st = self._b.rhs(self.bd, self.bsprings, self.contact, y, self.pool)
            self.last_y, self.last, self.last_aug = y, st, None
            out = np.empty(y.shape)
            out[:, :NDOF] = y[:, NDOF:]
            out[:, NDOF:] = qdd.T
            return out
        st = state(md, y[:, :NDOF], y[:, NDOF:], self.buffers)
        f_ext = f_seg = None
        if self.contact is not None:
            _, f_ext, f_seg = contact_wrenches(md, st, self.contact)
        tau = self.springs.torques(st)
        if st.B >= max(ABA_MIN_BATCH, self.crba_below):
            qdd = aba(md, st, tau, f_ext, f_seg=f_seg)
            aug = None
        else:
            qdd = crba(md, st, tau, f_ext, f_seg=f_seg)
            aug = st.buf.aug
        self.last_y, self.last, self.last_aug = y, st, aug
        out = np.empty(y.shape)
        out[:, :NDOF] = y[:, NDOF:]
        out[:, NDOF:] = qdd
        return out

    def linearisation(self, y: np.ndarray):
        """``(M, S, cpos)`` of the last evaluation when it was at ``y`` itself (the same
        array) and went through the mass matrix (the single-state, few-state and composite-
        rigid-body paths), else None: the mass matrix
        (B, 29, 29), the world-frame motion subspaces (B, 29, 6) (angular, linear at the
        origin) and the contact points (B, P, 3), all copies in DOF order.  Lets a
        linearisation at an accepted state (:class:`core.physics.rosw.BodyDamping`) skip the
        kinematics and the mass matrix the right-hand side has just computed."""
        if y is not self.last_y or self.last_aug is None:
            return None
        st, B = self.last, y.shape[0]
        M = self.last_aug[..., :NDOF, :NDOF].reshape(B, NDOF, NDOF)[:, EXT_OF_DOF][:, :,
                                                                             EXT_OF_DOF]
        S = np.zeros((B, NDOF, 6))
        if isinstance(st, State):
            S[:, 3:] = np.swapaxes(st.S.reshape(NSEG * 3, B, 6)[REAL], 0, 1)
            cpos = np.swapaxes(st.cpos, 0, 1).copy()
        else:                                   # the single- and few-state paths
            S[:, 3:] = st.batched(st.S39)[:, REAL]
            cpos = st.batched(st.last[3]).copy()
        S[:, 0:3, 3:] = np.eye(3)               # root translation
        return M, S[:, EXT_OF_DOF], cpos

    def energy(self, y: np.ndarray) -> np.ndarray:
        """Kinetic + gravitational + spring energy (B,) of states ``y`` (B, 58)."""
        if y is not self.last_y or self.last is None:
            self.last_y, self.last = y, state(self.md, y[:, :NDOF], y[:, NDOF:], self.buffers)
        st = self.last
        if isinstance(st, self._b.BState):
            e = self._b.state_energy(self.bd, st)
        elif isinstance(st, State):
            e = state_energy(self.md, st)
        else:                                   # the single- and few-state paths
            e = st.energy()
        return e + self.springs.energy(y[:, :NDOF])

    def contact_heights(self, y: np.ndarray) -> np.ndarray:
        """Heights (B, P) of the contact points of states ``y``."""
        st = self.last if (y is self.last_y and self.last is not None) else \
            fk(self.md, y[:, :NDOF], self.buffers)
        if isinstance(st, self._b.BState):
            return st.cpos[2].T
        if isinstance(st, State):
            return st.cpos[..., 2].T
        return st.batched(st.last[3])[..., 2]


def state_energy(md: ModelData, st: State) -> np.ndarray:
    """Kinetic + gravitational energy (B,) of a state with inertias."""
    ke = 0.5 * np.einsum("sbk,sbk->b", st.V, st.IV)
    return ke - np.einsum("s,sbk,k->b", md.mass, st.com, md.gravity)


# --------------------------------------------------------------------------------------------
# conversions to the public (batch-first, skeleton-order) layouts
# --------------------------------------------------------------------------------------------

def seg_to_public(a: np.ndarray) -> np.ndarray:
    """(13, B, ...) internal -> (B, 13, ...) skeleton order."""
    return np.ascontiguousarray(np.swapaxes(a[POS], 0, 1))


def seg_from_public(a: np.ndarray) -> np.ndarray:
    """(B, 13, ...) skeleton order -> (13, B, ...) internal."""
    return np.ascontiguousarray(np.swapaxes(a, 0, 1)[ORDER])


def slots_to_dof(a: np.ndarray) -> np.ndarray:
    """(13, 3, B, ...) slots -> (B, 26, ...) rotational DOFs in DOF order."""
    r = a.reshape((NSEG * 3,) + a.shape[2:])[ROT_FLAT]
    return np.ascontiguousarray(np.swapaxes(r, 0, 1))
