"""Structure-of-arrays evaluation of the right-hand side for large batches (internal).

Same mathematics as :mod:`._engine` (world-frame spatial vectors, articulated-body
algorithm), different memory layout: the **batch axis is last and contiguous**, components
lead, e.g. rotations (3, 3, 13, B), spatial vectors (6, 13, B), articulated inertias
(6, 6, 13, B), slots (3, 13, B) [slot, segment, batch].  numpy's inner loops then run over B
(long, contiguous) instead of over a length-3 or length-6 axis, which is 5-10x faster per
element once B is in the tens; contractions are ``einsum`` calls whose inner loop is also
over B.  Segments are in the breadth-first order of :mod:`._engine`.

Rotations are built without forming elementary rotation matrices: multiplying by a rotation
about a coordinate axis ``a`` only mixes two columns, and every joint of a tree level turns
about the same coordinate axis in the same slot (checked at import; otherwise the level is
split into runs that do), so each slot is six elementwise passes over (3, n, B) arrays.
"""
from __future__ import annotations

from typing import Optional

import numpy as np

from . import _engine as eg

NSEG, NDOF = eg.NSEG, eg.NDOF
LEVELS, PARENT, LEVEL_K, LEVEL_PAR, LEVEL_GROUPS = (eg.LEVELS, eg.PARENT, eg.LEVEL_K,
                                                    eg.LEVEL_PAR, eg.LEVEL_GROUPS)
NLEV = eg.NLEV
SLOT_DOF_T = np.ascontiguousarray(eg.SLOT_DOF.T)            # (3, 13)
SLOT_MASK_T = (eg.SLOT_SIGN.T != 0).astype(float)[..., None]  # (3, 13, 1)
SLOT_SIGN_T = eg.SLOT_SIGN.T[..., None].astype(float)        # (3, 13, 1)
#: flat slot-major index (j * 13 + i) of every rotational DOF, in DOF order
ROT_FLAT = (eg.ROT_FLAT % 3) * NSEG + eg.ROT_FLAT // 3
ROT = eg.ROT


def _runs():
    """Per level: runs (slice, parent index, axes per slot) of segments whose slots turn
    about the same coordinate axes (padding slots take any axis: they do not turn)."""
    out = []
    for L, sl in enumerate(LEVELS):
        k = LEVEL_K[L]
        runs = []
        start = sl.start
        cur = None
        for i in range(sl.start, sl.stop):
            ax = tuple(int(eg.SLOT_AXIS[i, j]) if eg.SLOT_SIGN[i, j] != 0 else None
                       for j in range(k))
            if cur is not None and all(a is None or b is None or a == b
                                       for a, b in zip(ax, cur)):
                cur = tuple(b if a is None else a for a, b in zip(ax, cur))
                continue
            if cur is not None:
                runs.append((slice(start, i), cur))
            start, cur = i, ax
        runs.append((slice(start, sl.stop), cur))
        level = []
        for rs, axes in runs:
            axes = tuple(0 if a is None else a for a in axes)
            par = None if L == 0 else eg._parent_index(rs)
            level.append((rs, par, axes))
        out.append(level)
    return out


RUNS = _runs()
# identity padding of the joint-space inertia of padded slots, per level
_PADK = {}
for _L, _sl in enumerate(LEVELS):
    _k = LEVEL_K[_L]
    if _k > 1:
        p = np.zeros((_k, _k, _sl.stop - _sl.start, 1))
        for _i in range(_sl.start, _sl.stop):
            for _j in range(eg.NSLOT[_i], _k):
                p[_j, _j, _i - _sl.start] = 1.0
        _PADK[_L] = p if p.any() else None
_R1 = np.array([1, 2, 0])[:, None]
_R2 = np.array([2, 0, 1])[:, None]
_C1 = np.array([1, 2, 0])[None, :]
_C2 = np.array([2, 0, 1])[None, :]


class BatchData:
    """Model constants in the structure-of-arrays layout (cached on the ModelData)."""

    def __init__(self, md: eg.ModelData) -> None:
        self.md = md
        loc = md.pts_col[:, 0, :, 0]                                  # (npts, 3)
        no = NSEG - 1
        off, com, cl = loc[:no], loc[no:no + NSEG], loc[no + NSEG:]
        comp = lambda a: tuple(np.ascontiguousarray(a[..., j])[..., None] for j in range(3))  # noqa: E731
        # child offsets per level (segments of the level, in their parents' frames)
        self.off_loc = [None] + [comp(off[sl.start - 1:sl.stop - 1]) for sl in LEVELS[1:]]
        self.com_loc = comp(com)
        self.cseg = md.cseg
        self.contact_loc = comp(cl)
        if md.contact_group is not None:
            sl, n = md.contact_group
            self.contact_loc_g = comp(cl.reshape(-1, n, 3))
        self.mass = md.mass                                          # (13,)
        self.mass_b = md.mass[:, None]                               # (13, 1)
        self.inertia_diag = md.inertia_diag
        Ib = md.inertia[:, 0]                                        # (13, 3, 3)
        self.inertia_d = np.ascontiguousarray(np.einsum("sii->is", Ib))[:, :, None]  # (3,13,1)
        self.inertia = np.ascontiguousarray(Ib.transpose(1, 2, 0))     # (3, 3, 13)
        self.gravity = md.gravity
        br = np.zeros((3, 3, NSEG, 1))
        for i in range(3):
            br[i, i, :, 0] = md.mass
        self.I6_br = br
        self.contact_group = md.contact_group


def batch_data(md: eg.ModelData) -> BatchData:
    bd = getattr(md, "_batch", None)
    if bd is None:
        bd = md._batch = BatchData(md)
    return bd


# --------------------------------------------------------------------------------------------
# small helpers on leading-component arrays
# --------------------------------------------------------------------------------------------

class Pool:
    """Arrays reused between evaluations (owned by one caller: an RHS or a Workspace).

    ``pool(name, shape)`` returns the same array for the same name and shape; its contents are
    valid until the next evaluation with this pool.  Reuse avoids the page faults of fresh
    large temporaries (about a third of the time at B = 256 when glibc returns freed memory
    to the system between calls)."""

    def __init__(self) -> None:
        self._a = {}

    def __call__(self, name: str, shape) -> np.ndarray:
        a = self._a.get(name)
        if a is None or a.shape != shape:
            a = self._a[name] = np.empty(shape)
        return a


def fresh(name: str, shape) -> np.ndarray:
    """The no-reuse pool."""
    return np.empty(shape)


def cross(a: np.ndarray, b: np.ndarray, out: Optional[np.ndarray] = None,
          tmp: Optional[np.ndarray] = None) -> np.ndarray:
    """Cross product over the FIRST axis (components lead); ``tmp`` (shape of one
    component) avoids temporaries."""
    shape = np.broadcast_shapes(a.shape, b.shape)
    if out is None:
        out = np.empty(shape)
    if tmp is None:
        tmp = np.empty(shape[1:])
    # out[1] holds a2 b0 until the end (unless out overlaps the inputs)
    t2 = np.multiply(a[2], b[0], out=out[1]) if not _overlaps(out, a, b) else a[2] * b[0]
    np.multiply(a[1], b[2], out=out[0])
    np.multiply(a[2], b[1], out=tmp)
    out[0] -= tmp
    np.multiply(a[0], b[1], out=out[2])
    np.multiply(a[1], b[0], out=tmp)
    out[2] -= tmp
    np.multiply(a[0], b[2], out=tmp)
    np.subtract(t2, tmp, out=out[1])
    return out


def _overlaps(out, a, b) -> bool:
    return np.may_share_memory(out, a) or np.may_share_memory(out, b)


def inv3(M: np.ndarray) -> np.ndarray:
    """Inverse of (3, 3, ...) matrices (adjugate / determinant)."""
    cof = M[_R1, _C1] * M[_R2, _C2]
    cof -= M[_R1, _C2] * M[_R2, _C1]
    det = np.einsum("i...,i...->...", M[0], cof[0])
    out = cof.swapaxes(0, 1)
    return out / det


def inv2(M: np.ndarray) -> np.ndarray:
    out = np.empty(M.shape)
    idet = 1.0 / (M[0, 0] * M[1, 1] - M[0, 1] * M[1, 0])
    np.multiply(M[1, 1], idet, out=out[0, 0])
    np.multiply(M[0, 0], idet, out=out[1, 1])
    np.multiply(M[0, 1], -idet, out=out[0, 1])
    np.multiply(M[1, 0], -idet, out=out[1, 0])
    return out


def solve6(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Solve symmetric positive definite (6, 6, B) systems (6, B) by 3 x 3 blocks."""
    A11, A12, A22 = A[:3, :3], A[:3, 3:], A[3:, 3:]
    A21 = A12.swapaxes(0, 1)
    A22i = inv3(A22)
    G = np.einsum("ik...,kj...->ij...", A12, A22i)
    Sc = A11 - np.einsum("ik...,kj...->ij...", G, A21)
    x = np.empty(b.shape)
    r1 = b[:3] - np.einsum("ij...,j...->i...", G, b[3:])
    x[:3] = np.einsum("ij...,j...->i...", inv3(Sc), r1)
    r2 = b[3:] - np.einsum("ij...,j...->i...", A21, x[:3])
    x[3:] = np.einsum("ij...,j...->i...", A22i, r2)
    return x


# --------------------------------------------------------------------------------------------
# kinematics and spatial quantities
# --------------------------------------------------------------------------------------------

def local_points(R: np.ndarray, loc, out: Optional[np.ndarray] = None,
                 tmp: Optional[np.ndarray] = None) -> np.ndarray:
    """World offsets ``R l`` (3, ..., B) of local points given as the three component arrays
    ``loc`` (each broadcasting against R's trailing axes)."""
    l0, l1, l2 = loc
    if out is None:
        out = np.multiply(R[:, 0], l0)
    else:
        np.multiply(R[:, 0], l0, out=out)
    if tmp is None:
        tmp = np.empty(out.shape)
    np.multiply(R[:, 1], l1, out=tmp)
    out += tmp
    np.multiply(R[:, 2], l2, out=tmp)
    out += tmp
    return out


class BState:
    """Structure-of-arrays quantities of one batch (see the module docstring for shapes)."""

    __slots__ = ("B", "bd", "qT", "qdT", "ang", "R", "AX", "origin", "com", "cpos", "S", "qds",
                 "V", "c", "I6", "IV")


def fk(bd: BatchData, qT: np.ndarray, P=fresh) -> BState:
    """Rotations R (3, 3, 14, B) (row 13: identity), world slot axes AX (3, 3, 13, B)
    [slot, xyz], origins, COMs (3, 13, B) and contact points (3, P, B) of ``qT`` (29, B)."""
    B = qT.shape[1]
    st = BState()
    st.B, st.bd, st.qT = B, bd, qT
    sh = (3, NSEG, B)
    ang = qT.take(SLOT_DOF_T, axis=0, out=P("ang", sh))          # (3, 13, B)
    ang *= SLOT_MASK_T                                               # padding slots: angle 0
    st.ang = ang
    t = np.multiply(ang, 0.5, out=P("t", sh))
    np.tan(t, out=t)
    c = np.multiply(t, t, out=P("c", sh))
    s = np.add(c, 1.0, out=P("s", sh))
    np.divide(2.0, s, out=s)                  # 2 / (1 + t^2)
    c *= -0.5
    c += 0.5
    c *= s                                    # (1 - t^2) / (1 + t^2) = cos
    s *= t                                    # 2 t / (1 + t^2) = sin
    s *= SLOT_SIGN_T
    R = P("R", (3, 3, NSEG + 1, B))
    R[:, :, NSEG] = eg.I3[:, :, None]
    AX = P("AX", (3, 3, NSEG, B))
    AX.fill(0.0)  # slots a joint does not use stay 0 (x 0 below would keep NaN garbage)
    tmp1, tmp2 = P("fk1", sh), P("fk2", sh)
    for L, level in enumerate(RUNS):
        for rs, par, axes in level:
            X = R[:, :, rs]
            if par is None:
                X[...] = eg.I3[:, :, None, None]
            else:
                X[...] = R[:, :, par]
            n = rs.stop - rs.start
            t1, t2 = tmp1[:, :n], tmp2[:, :n]
            for j, a in enumerate(axes):
                b_, c_ = (a + 1) % 3, (a + 2) % 3
                cj, sj = c[j, rs], s[j, rs]
                Xb, Xc = X[:, b_], X[:, c_]
                np.multiply(Xb, cj, out=t1)
                np.multiply(Xc, sj, out=t2)
                t1 += t2
                Xc *= cj
                np.multiply(Xb, sj, out=t2)
                Xc -= t2
                Xb[...] = t1
                AX[j, :, rs] = X[:, a]
    AX *= SLOT_SIGN_T[:, None]
    st.R, st.AX = R, AX
    # points fixed in segments: origins level by level, COMs, contact points
    origin = P("origin", sh)
    origin[:, 0] = qT[0:3]
    for L in range(1, NLEV):
        sl, par = LEVELS[L], LEVEL_PAR[L]
        o = origin[:, sl]
        n = sl.stop - sl.start
        local_points(R[:, :, par], bd.off_loc[L], out=o, tmp=tmp1[:, :n])
        o += origin[:, par]
    st.origin = origin
    st.com = local_points(R[:, :, :NSEG], bd.com_loc, out=P("com", sh), tmp=tmp1)
    st.com += origin
    cs = bd.contact_group[0] if bd.contact_group is not None else None
    if cs is not None:
        n = bd.contact_group[1]
        cp = local_points(R[:, :, cs, None], bd.contact_loc_g)      # (3, nseg, n, B)
        cp += origin[:, cs, None]
        st.cpos = cp.reshape(3, -1, B)
    else:
        st.cpos = local_points(R[:, :, bd.cseg], bd.contact_loc)
        st.cpos += origin[:, bd.cseg]
    return st


def motion(bd: BatchData, st: BState, qdT: np.ndarray, P=fresh) -> BState:
    """Subspaces S (3, 6, 13, B) [slot, component], twists V (6, 13, B), velocity-product
    accelerations c (6, 13, B)."""
    B = st.B
    st.qdT = qdT
    sh = (3, NSEG, B)
    S = P("S", (3, 6, NSEG, B))
    S[:, :3] = st.AX
    tmp = P("mo0", sh)
    cross(st.origin[:, None], st.AX.swapaxes(0, 1), out=S[:, 3:].swapaxes(0, 1),
          tmp=P("mo1", (3, NSEG, B)))
    qds = st.qds = qdT.take(SLOT_DOF_T, axis=0, out=P("qds", sh))  # (3, 13, B)
    V = P("V", (6, NSEG + 1, B))                                      # col 13: root's parent
    Vj = np.einsum("jasB,jsB->asB", S, qds, out=P("Vj", (6, NSEG, B)))  # joint twists
    V[:, :NSEG] = Vj
    V[3:, 0] += qdT[0:3]
    V[:3, NSEG] = 0.0
    V[3:, NSEG] = qdT[0:3]
    for L in range(1, NLEV):
        V[:, LEVELS[L]] += V[:, LEVEL_PAR[L]]
    # c = sum_j (twist before slot j) x (S_j qd_j) = V x Vj + [w_in; p x w_in] with
    # w_in = w0 x w1 + (w0 + w1) x w2 (all slots of a joint act about its point p)
    w, v = V[:3, :NSEG], V[3:, :NSEG]
    wj, vj = Vj[:3], Vj[3:]
    c = P("c", (6, NSEG, B))
    ca, cl = c[:3], c[3:]
    t1 = tmp[0]
    cross(w, wj, out=ca, tmp=t1)
    cross(w, vj, out=cl, tmp=t1)
    X = P("mo2", sh)
    cl += cross(v, wj, out=X, tmp=t1)
    w0 = np.multiply(S[0, :3], qds[0], out=P("w0", sh))
    w1 = np.multiply(S[1, :3], qds[1], out=P("w1", sh))
    w2 = np.multiply(S[2, :3], qds[2], out=P("w2", sh))
    w_in = cross(w0, w1, out=P("win", sh), tmp=t1)
    w0 += w1
    w_in += cross(w0, w2, out=X, tmp=t1)
    ca += w_in
    cl += cross(st.origin, w_in, out=X, tmp=t1)
    st.S, st.V, st.c = S, V[:, :NSEG], c
    return st


def inertias(bd: BatchData, st: BState, P=fresh) -> BState:
    """Spatial inertias about the origin I6 (6, 6, 13, B) and momenta IV (6, 13, B)."""
    B = st.B
    R = st.R[:, :, :NSEG]
    com = st.com
    X = P("inX", (3, 3, NSEG, B))
    if bd.inertia_diag:
        np.multiply(R, bd.inertia_d[None], out=X)                    # R diag(I)
    else:
        np.einsum("aksB,kls->alsB", R, bd.inertia, out=X)
    I6 = P("I6", (6, 6, NSEG, B))
    TL = I6[:3, :3]
    np.einsum("aksB,bksB->absB", X, R, out=TL)                       # R I R^T
    h = np.multiply(com, bd.mass_b, out=P("inh", (3, NSEG, B)))      # m c
    TL -= np.multiply(h[:, None], com[None], out=X)
    mc2 = np.einsum("asB,asB->sB", h, com)
    for i in range(3):
        TL[i, i] += mc2
    TR = I6[:3, 3:]                                                  # m [c]x
    TR[0, 0] = TR[1, 1] = TR[2, 2] = 0.0
    np.negative(h[2], out=TR[0, 1])
    TR[0, 2] = h[1]
    TR[1, 0] = h[2]
    np.negative(h[0], out=TR[1, 2])
    np.negative(h[1], out=TR[2, 0])
    TR[2, 1] = h[0]
    np.negative(TR, out=I6[3:, :3])
    I6[3:, 3:] = bd.I6_br
    st.I6 = I6
    st.IV = np.einsum("absB,bsB->asB", I6, st.V, out=P("IV", (6, NSEG, B)))
    return st


def crossf(v: np.ndarray, f: np.ndarray, out: Optional[np.ndarray] = None,
           tmp: Optional[np.ndarray] = None) -> np.ndarray:
    """Spatial force cross product ``v x* f`` over the first axis (6 = moment, force);
    ``tmp`` has the shape of a 3-vector field."""
    if out is None:
        out = np.empty(np.broadcast_shapes(v.shape, f.shape))
    if tmp is None:
        tmp = np.empty((3,) + out.shape[1:])
    w = v[:3]
    cross(w, f[:3], out=out[:3], tmp=tmp[0])
    cross(w, f[3:], out=out[3:], tmp=tmp[0])
    out[:3] += cross(v[3:], f[3:], out=tmp)
    return out


# --------------------------------------------------------------------------------------------
# articulated-body algorithm
# --------------------------------------------------------------------------------------------

def aba(bd: BatchData, st: BState, tau_s: np.ndarray, f_ext: Optional[np.ndarray] = None,
        f_seg: Optional[slice] = None, tau_root: Optional[np.ndarray] = None,
        inplace: bool = False, P=fresh) -> np.ndarray:
    """Generalised accelerations (29, B) in DOF order.

    ``tau_s`` (3, 13, B) joint forces in slots; ``f_ext`` wrenches about the origin (6, 13, B)
    or, with ``f_seg``, (6, n, B) on the segments of that slice; ``tau_root`` (6, B).
    ``inplace`` lets the articulated inertias overwrite ``st.I6``; ``P`` is a :class:`Pool`.
    """
    B, S, c = st.B, st.S, st.c
    if st.I6 is None:                        # consumed by an earlier in-place call
        inertias(bd, st, P)
    pA = crossf(st.V, st.IV, out=P("pA", (6, NSEG, B)), tmp=P("ab0", (3, NSEG, B)))
    if f_ext is not None:
        if f_seg is None:
            pA -= f_ext
        else:
            pA[:, f_seg] -= f_ext
    IA = st.I6 if inplace else st.I6.copy()
    if inplace:
        st.I6 = None                         # recomputed by inertias() if needed again
    saved = []
    for L in range(NLEV - 1, 0, -1):
        sl, k = LEVELS[L], LEVEL_K[L]
        n = sl.stop - sl.start
        IAl, pAl, cl = IA[:, :, sl], pA[:, sl], c[:, sl]
        if k == 1:
            s = S[0, :, sl]                                          # (6, n, B)
            U = np.einsum("abnB,bnB->anB", IAl, s, out=P(f"U{L}", (6, n, B)))
            Di = 1.0 / np.einsum("anB,anB->nB", U, s)
            u = tau_s[0, sl] - np.einsum("anB,anB->nB", s, pAl)
            DU = U * Di
            Us, DUs = U[None], DU[None]
            saved.append((Di, u, DU, s))
            # pa = Ia c + pA + U D^-1 u with Ia c = IA c - U (D^-1 U^T c)
            pa = np.einsum("abnB,bnB->anB", IAl, cl)
            pa += pAl
            pa += U * (Di * u - np.einsum("anB,anB->nB", DU, cl))
        else:
            St = S[:k, :, sl]                                        # (k, 6, n, B)
            U = np.einsum("abnB,jbnB->janB", IAl, St,                # IA S_j
                          out=P(f"U{L}", (k, 6, n, B)))
            D = np.einsum("janB,ianB->ijnB", U, St)
            if _PADK.get(L) is not None:
                D += _PADK[L]
            Di = inv3(D) if k == 3 else inv2(D)
            u = tau_s[:k, sl] - np.einsum("janB,anB->jnB", St, pAl)
            DU = P(f"DU{L}", U.shape)                                # D^-1 U^T
            tmp = P(f"ab1_{L}", (6, n, B))
            for i in range(k):
                np.multiply(Di[i, 0], U[0], out=DU[i])
                for j in range(1, k):
                    DU[i] += np.multiply(Di[i, j], U[j], out=tmp)
            Us, DUs = U, DU
            saved.append((Di, u, DU, St))
            pa = np.einsum("abnB,bnB->anB", IAl, cl)
            pa += pAl
            w = np.einsum("ijnB,jnB->inB", Di, u)                    # D^-1 u - D^-1 U^T c
            w -= np.einsum("janB,anB->jnB", DU, cl)
            pa += np.einsum("janB,jnB->anB", U, w)
        # articulated inertia passed to the parent: Ia = IA - sum_j U_j (D^-1 U^T)_j^T
        for par, ch, summed in LEVEL_GROUPS[L]:
            if summed:
                IA[:, :, par] += IAl[:, :, ch].sum(axis=2, keepdims=True)
                IA[:, :, par] -= np.einsum("janB,jbnB->abB", Us[:, :, ch], DUs[:, :, ch])[
                    :, :, None]
                pA[:, par] += pa[:, ch].sum(axis=1, keepdims=True)
            else:
                IAp = IA[:, :, par]
                IAp += IAl[:, :, ch]
                nc = ch.stop - ch.start
                outer = P(f"outer{L}_{nc}", (6, 6, nc, B))
                for j in range(Us.shape[0]):
                    IAp -= np.multiply(Us[j, :, None, ch], DUs[j, None, :, ch], out=outer)
                pA[:, par] += pa[:, ch]
    # floating root: the 6-DOF joint transmits f = S0^-T tau_root
    f0 = -pA[:, 0]
    A = S[:, :3, 0].swapaxes(0, 1)                                  # (3, 3, B) cols = axes
    p0 = st.origin[:, 0]
    if tau_root is not None and np.any(tau_root):
        F = tau_root[0:3]
        n = np.einsum("ij...,j...->i...", inv3(A.swapaxes(0, 1)), tau_root[3:6]) - cross(F, p0)
        f0 = f0 + np.concatenate([n, F], axis=0)
    a0 = solve6(IA[:, :, 0], f0)
    x = a0 - c[:, 0]
    x[3:] += bd.gravity[:, None]                                      # a_world = -g
    qs = P("qs", (3, NSEG, B))
    qs[:, 0] = np.einsum("ij...,j...->i...", inv3(A), x[:3])
    qdd = P("qdd", (NDOF, B))
    np.subtract(x[3:], cross(p0, x[:3]), out=qdd[0:3])
    acc = P("acc", (6, NSEG, B))
    acc[:, 0] = a0
    for L, (Di, u, DU, St) in zip(range(1, NLEV), saved[::-1]):
        sl, k = LEVELS[L], LEVEL_K[L]
        ap = acc[:, LEVEL_PAR[L]] + c[:, sl]
        if k == 1:
            qj = Di * u
            qj -= np.einsum("anB,anB->nB", DU, ap)
            np.multiply(St, qj, out=acc[:, sl])
            acc[:, sl] += ap
            qs[0, sl] = qj
        else:
            qj = np.einsum("ijnB,jnB->inB", Di, u)
            qj -= np.einsum("janB,anB->jnB", DU, ap)
            np.einsum("janB,jnB->anB", St, qj, out=acc[:, sl])
            acc[:, sl] += ap
            qs[:k, sl] = qj
    qdd[ROT] = qs.reshape(NSEG * 3, B)[ROT_FLAT]
    return qdd


# --------------------------------------------------------------------------------------------
# contact, springs and the right-hand side
# --------------------------------------------------------------------------------------------

def contact_wrenches(bd: BatchData, st: BState, contact, P=fresh):
    """Contact forces (3, P, B) and wrenches (6, n, B) on the contact segments (slice), or
    (6, 13, B) and None when the points are not grouped by segment."""
    pos = st.cpos                                                    # (3, P, B)
    Vc = st.V[:, bd.cseg]                                            # (6, P, B)
    vel = cross(Vc[:3], pos, out=P("cvel", pos.shape))
    vel += Vc[3:]
    w = P("cw", Vc.shape)
    F = w[3:]
    contact.forces_soa(pos, vel, out=F)
    cross(pos, F, out=w[:3])
    if bd.contact_group is not None:
        sl, n = bd.contact_group
        return F, w.reshape(6, -1, n, st.B).sum(axis=2), sl
    agg = bd.md.contact_agg                                          # (13, P)
    return F, np.einsum("sp,apB->asB", agg, w), None


class Springs:
    """Joint springs of one phase (Eq. 7) in slot-major layout (3, 13, 1 or B)."""

    def __init__(self, springs: "eg.Springs") -> None:
        self.zero = springs.zero
        t = lambda a: np.ascontiguousarray(a.transpose(1, 0, 2))  # noqa: E731
        self.k_s, self.r_s, self.d_s = t(springs.k_s), t(springs.r_s), t(springs.d_s)

    def torques(self, st: BState) -> np.ndarray:
        if self.zero:
            return np.zeros((3, NSEG, st.B))
        tau = self.r_s - st.ang
        tau *= self.k_s
        tau -= self.d_s * st.qds
        return tau


def state(bd: BatchData, qT: np.ndarray, qdT: np.ndarray, P=fresh) -> BState:
    st = fk(bd, qT, P)
    motion(bd, st, qdT, P)
    inertias(bd, st, P)
    return st


def rhs(bd: BatchData, springs: Springs, contact, y: np.ndarray, P=fresh):
    """(qdd (29, B), state) for states y (B, 58); the results live in the pool ``P``."""
    yT = np.ascontiguousarray(y.T)
    st = state(bd, yT[:NDOF], yT[NDOF:], P)
    f_ext = f_seg = None
    if contact is not None:
        _, f_ext, f_seg = contact_wrenches(bd, st, contact, P)
    tau = springs.torques(st)
    # the articulated inertias overwrite I6 (the momenta IV stay, for the energy checks)
    qdd = aba(bd, st, tau, f_ext, f_seg=f_seg, inplace=True, P=P)
    return qdd, st


def state_energy(bd: BatchData, st: BState) -> np.ndarray:
    """Kinetic + gravitational energy (B,)."""
    ke = 0.5 * np.einsum("asB,asB->B", st.V, st.IV)
    return ke - np.einsum("s,asB,a->B", bd.mass, st.com, bd.gravity)
