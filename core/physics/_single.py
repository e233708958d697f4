"""Right-hand side for ONE state (B = 1), written for the fewest numpy calls (internal).

A single simulation evaluates the right-hand side thousands of times on one state, where
every numpy call costs 0.4-1.3 us whatever its size (and creating a view 0.2 us).  Same
mathematics as :mod:`._engine` (world-frame spatial vectors about the origin,
composite-rigid-body mass matrix, Newton-Euler bias, one Cholesky solve), arranged for call
count:

* all views into persistent buffers are made once, in ``__init__``;
* the rotation products along the tree are 4 rounds of pointer jumping over the 39 joint
  slots (``X_k <- X_pred(k) X_k``, then ``pred <- pred(pred)``; the deepest chain has 10
  slots), one gather and one stacked ``matmul`` per round, which yields every partial product
  (hence every DOF axis) at once;
* tree sums are products with constant ancestor matrices over slots (twists, the twist before
  every slot, velocity products), constant operators (cross-product matrices, the spatial
  inertia feature map) are one GEMM;
* buffers keep their constant parts (translation rows of the subspaces, the augmented
  Cholesky matrix) between calls.

Segment order, slots and the internal DOF order are those of :mod:`._engine`.
"""
from __future__ import annotations

import numpy as np

from . import _engine as eg

NSEG, NDOF = eg.NSEG, eg.NDOF
NS = NSEG * 3                                                     # slots
SD39 = eg.SLOT_DOF.reshape(-1)                                    # slot -> DOF
EB = eg._EB.reshape(NS, 9)
EC = eg._EC.reshape(NS, 9)
ES = eg._ES.reshape(NS, 9)
_SEG = np.repeat(np.arange(NSEG), 3)                              # slot -> segment
_J = np.tile(np.arange(3), NSEG)                                  # slot -> slot index


def _jump_indices():
    """Predecessor arrays of the pointer-jumping rounds (index NS = identity)."""
    pred = np.empty(NS + 1, np.intp)
    pred[NS] = NS
    for k in range(NS):
        i, j = _SEG[k], _J[k]
        pred[k] = k - 1 if j > 0 else (NS if eg.PARENT[i] == NSEG else eg.PARENT[i] * 3 + 2)
    depth = np.zeros(NS + 1, int)
    for k in range(NS):
        d, p = 0, k
        while p != NS:
            p = pred[p]
            d += 1
        depth[k] = d
    rounds = []
    p = pred.copy()
    while (1 << len(rounds)) < depth.max():
        rounds.append(p.copy())
        p = p[p]
    return rounds


ROUNDS = _jump_indices()
# world axis of slot k = column AX_COL of the full product at slot k (its own rotation fixes it)
AX_IDX = ((np.arange(NS)[:, None] * 3 + np.arange(3)[None, :]) * 3
          + eg.SLOT_AXIS.reshape(-1)[:, None]).reshape(NSEG, 3, 3)
AX_SIGN = eg.SLOT_SIGN[:, :, None].astype(float)                 # (13, 3, 1)
R_ROWS = np.arange(NSEG) * 3 + 2                                  # slot row of each R
# ancestor matrices over 39 slots + 3 root translations (rows 39-41)
_A42 = np.zeros((NSEG + 1, NS + 3))             # twist of segment s (row 13: root's parent)
_STR = np.zeros((NS, NS + 3))                   # twist before slot k
_OWN = np.zeros((NSEG, NS))
for _s in range(NSEG):
    for _k in range(NS):
        if eg.ANC[_s, _SEG[_k]]:
            _A42[_s, _k] = 1.0
_A42[:, NS:] = 1.0
for _k in range(NS):
    _i, _j = _SEG[_k], _J[_k]
    for _l in range(NS):
        _a, _b = _SEG[_l], _J[_l]
        if (_a != _i and eg.ANC[_i, _a]) or (_a == _i and _b < _j):
            _STR[_k, _l] = 1.0
    _STR[_k, NS:] = 1.0
    _OWN[_i, _k] = 1.0
A42, STR, OWN = _A42, _STR, _OWN
ANC, DESC, ANC1 = eg.ANC, eg.DESC, np.ascontiguousarray(eg.ANC[:, 1:])
CRM, CRF, EPS9, AMASK = eg.CRM, eg.CRF, eg.EPS9, eg.AMASK
# spatial inertia about the origin from the features [Ic (9), O = m c c^T (9), m c (3), m]:
# [[Ic + tr(O) 1 - O, [m c]x], [-[m c]x, m 1]]
G22 = np.zeros((22, 36))
for _a in range(3):
    for _b in range(3):
        G22[3 * _a + _b, 6 * _a + _b] = 1.0
        G22[9 + 3 * _a + _b, 6 * _a + _b] -= 1.0
        for _k in range(3):
            G22[18 + _k, 6 * _a + 3 + _b] = EPS9[_k, 3 * _a + _b]
            G22[18 + _k, 6 * (3 + _a) + _b] = -EPS9[_k, 3 * _a + _b]
    for _d in range(3):
        G22[9 + 4 * _a, 7 * _d] += 1.0                           # tr(O) on the diagonal
    G22[21, 7 * (3 + _a)] = 1.0
REAL = eg.REAL
EXT_OF_DOF = eg.EXT_OF_DOF
_EYE3 = np.eye(3)


class _Fused:
    """What the single-state and few-state paths (:mod:`._small`) share: the model's
    constants and the contact forces (Eq. 8) into the wrench buffer ``w`` (..., P, 6)."""

    #: shape of the folded contact parameters: (1,) for one state, (-1, 1) for a batch
    PARAM_SHAPE: tuple = (-1,)
    #: do the buffers have a leading batch axis?
    BATCHED = False

    def batched(self, a: np.ndarray) -> np.ndarray:
        """``a`` (a buffer or a part of ``last``) with a leading batch axis."""
        return a if self.BATCHED else a[None]

    def energy(self) -> np.ndarray:
        """Kinetic + gravitational energy (B,) of the last evaluation's states."""
        V, IV, com, _ = self.last
        return np.array([0.5 * float(np.vdot(V, IV))
                         - float(self.md.mass @ (com @ self.md.gravity))])

    def _model(self, md: eg.ModelData) -> None:
        self.md = md
        self.pts_loc = md.pts_col[:, 0]                               # (npts, 3, 1)
        self.no = NSEG - 1
        self.cseg = md.cseg
        self.P = md.n_contacts
        self.Id = md.inertia_d[:, 0]                                  # (13, 1, 3)
        self.Ib = md.inertia[:, 0] if not md.inertia_diag else None
        self.mass_c = md.mass[:, None]
        self.minus_g = -md.gravity
        self.cgroup = md.contact_group
        self.agg = md.contact_agg
        self.last = None
        self._contact = None                  # (ContactParams, folded constants)

    def _wrench_views(self) -> None:
        w = self.w
        self.w_m = w[..., :3, None]
        self.w_fz = w[..., 5]
        self.w_fxy = w[..., 3:5]
        self.w_F = w[..., 3:]
        if self.cgroup is not None:
            self.w_g = w.reshape(w.shape[:-2] + (-1, self.cgroup[1], 6))

    def _contact_constants(self, contact):
        """Eq. 8 with sigma(x) = (1 + tanh(x / 2)) / 2 and the halves folded into constants:
        g2 = 1 + tanh(s2 d / 2) (twice the gate), f2 = (kv d - dv vz) g2 (twice F_v),
        Fz = f2 (1 + tanh(s1 f2 / 4)) / 4, Fxy = -dh g2 vxy / 2."""
        if self._contact is None or self._contact[0] is not contact:
            c, shape = contact, self.PARAM_SHAPE

            def par(a, scale=1.0):
                a = np.asarray(a, float).reshape(-1)
                return scale * (a[:1].copy() if shape == (-1,) else a.reshape(shape))

            self._contact = (c, float(c.floor_height), 0.5 * c.s2, 0.25 * c.s1,
                             par(c.kappa_v), par(c.d_v), par(c.d_h, -0.5))
        return self._contact

    def _inverse_factor(self) -> np.ndarray:
        """``L^-T`` of the mass matrix from the Cholesky factor of the augmented ``aug``
        (:func:`core.physics._engine.cholesky_solve`)."""
        try:
            L = np.linalg.cholesky(self.aug)
        except np.linalg.LinAlgError:
            from ..errors import SolverError
            raise SolverError("mass matrix is not positive definite (degenerate model)") \
                from None
        return L[..., NDOF:, :NDOF]

    def _subtract_contact(self, fb: np.ndarray, Vx: np.ndarray, cpos: np.ndarray,
                          contact) -> None:
        """The contact wrenches (about the origin) of the points ``cpos`` (..., P, 3) moving
        with the segment twists ``Vx`` (..., 14, 6), subtracted from the bias ``fb``."""
        Vc = Vx.take(self.cseg, axis=-2)
        Kc = (cpos @ EPS9).reshape(cpos.shape[:-1] + (3, 3))
        vel = Vc[..., 3:] - (Kc @ Vc[..., :3, None])[..., 0]
        _, z0, hs2, qs1, kv, dv, mhdh = self._contact_constants(contact)
        d = np.subtract(z0, cpos[..., 2], out=self.z)                 # depth below the floor
        g2 = np.multiply(d, hs2, out=self.t1)
        np.tanh(g2, out=g2)
        g2 += 1.0
        f2 = np.multiply(d, kv, out=self.t2)
        f2 -= dv * vel[..., 2]
        f2 *= g2
        fz = self.w_fz
        np.multiply(f2, qs1, out=fz)
        np.tanh(fz, out=fz)
        fz += 1.0
        fz *= f2
        fz *= 0.25
        g2 *= mhdh
        np.multiply(vel[..., :2], g2[..., None], out=self.w_fxy)
        np.matmul(Kc, self.w_F[..., None], out=self.w_m)
        if self.cgroup is not None:
            fb[..., self.cgroup[0], :] -= self.w_g.sum(axis=-2)
        else:
            fb -= self.agg @ self.w


class Single(_Fused):
    """Buffers and constants for evaluating one model's right-hand side on single states."""

    def __init__(self, md: eg.ModelData) -> None:
        self._model(md)
        P = self.P
        self.pts_rows = R_ROWS[md.pts_seg]
        # pointer-jumping buffers (row NS = identity); an even number of rounds ends in Xa
        self.Xa = np.empty((NS + 1, 3, 3))
        self.Xb = np.empty((NS + 1, 3, 3))
        for X in (self.Xa, self.Xb):
            X[NS] = np.eye(3)
        self.Ea = self.Xa[:NS].reshape(NS, 9)
        self.buffers = [self.Xa, self.Xb]
        self.Xfin = self.buffers[len(ROUNDS) % 2]
        self.Xfin_flat = self.Xfin.reshape(-1)
        self.R = self.Xfin[R_ROWS]          # (a copy; refreshed per call, see __call__)
        self.S = np.empty((NSEG, 3, 6))
        self.S39 = self.S.reshape(NS, 6)
        self.S_ang, self.S_lin = self.S[:, :, :3], self.S[:, :, 3:]
        self.SQx = np.zeros((NS + 3, 6))                              # slot twists + root trans
        self.SQ39 = self.SQx[:NS]
        self.SQ_t = self.SQx[NS:, 3:]
        self.Vx = np.empty((NSEG + 1, 6))
        self.V = self.Vx[:NSEG]
        self.feats = np.zeros((NSEG, 22))
        self.feats[:, 21] = md.mass
        f = self.feats
        self.f_Ic = f[:, 0:9].reshape(NSEG, 3, 3)
        self.f_O = f[:, 9:18].reshape(NSEG, 3, 3)
        self.f_h = f[:, 18:21]
        self.Sx = np.zeros((NDOF, 6))
        self.Sx[0, 3] = self.Sx[1, 4] = self.Sx[2, 5] = 1.0
        self.Sx3 = self.Sx[3:]
        self.Fx = np.empty((NDOF, 6))
        self.Fx3, self.Fx0 = self.Fx[3:], self.Fx[0:3]
        self.aug = eg._AUG.copy()
        self.aug_M = self.aug[:NDOF, :NDOF]
        self.rhs = np.empty(NDOF)
        self.rhs0, self.rhs3 = self.rhs[0:3], self.rhs[3:]
        self.w = np.empty((P, 6))
        self._wrench_views()
        self.z = np.empty(P)
        self.t1 = np.empty(P)
        self.t2 = np.empty(P)

    def kinematics(self, q: np.ndarray):
        """(R (13, 3, 3), origin, com (13, 3), cpos (P, 3), ang (39,)) of q (29,); the world
        rotations of all slots are left in ``self.Xfin``."""
        ang = q.take(SD39)
        E = self.Ea
        np.multiply(np.cos(ang)[:, None], EC, out=E)
        E += EB
        E += np.sin(ang)[:, None] * ES
        Xa, Xb = self.buffers
        for p in ROUNDS:
            np.matmul(Xa.take(p, axis=0), Xa, out=Xb)
            Xa, Xb = Xb, Xa
        W = Xa.take(self.pts_rows, axis=0) @ self.pts_loc             # (npts, 3, 1)
        no = self.no
        origin = ANC1 @ W[:no, :, 0]
        origin += q[0:3]
        com = origin + W[no:no + NSEG, :, 0]
        cpos = origin.take(self.cseg, axis=0)
        cpos += W[no + NSEG:, :, 0]
        return Xa.take(R_ROWS, axis=0), origin, com, cpos, ang

    def __call__(self, y: np.ndarray, springs: "eg.Springs", contact) -> np.ndarray:
        """qdd (29,) of the state y (58,)."""
        q, qd = y[:NDOF], y[NDOF:]
        R, origin, com, cpos, ang = self.kinematics(q)
        # motion subspaces S (13, 3, 6) = [a; p x a]
        S = self.S
        np.multiply(self.Xfin_flat.take(AX_IDX), AX_SIGN, out=self.S_ang)
        Ko = (origin @ EPS9).reshape(NSEG, 3, 3)                      # [p]x
        np.matmul(self.S_ang, Ko.transpose(0, 2, 1), out=self.S_lin)
        # twists (row 13: the root's parent, moving with the root translation)
        qds = qd.take(SD39)
        np.multiply(self.S39, qds[:, None], out=self.SQ39)
        np.multiply(_EYE3, qd[0:3], out=self.SQ_t)
        SQx = self.SQx
        Vx = np.matmul(A42, SQx, out=self.Vx)
        V = self.V
        # velocity-product accelerations c = sum_j (twist before slot j) x (S_j qd_j)
        Vb = STR @ SQx
        c = OWN @ ((Vb @ CRM).reshape(NS, 6, 6) @ self.SQ39[:, :, None])[:, :, 0]
        # spatial inertias about the origin
        X = R * self.Id if self.Ib is None else R @ self.Ib
        np.matmul(X, R.transpose(0, 2, 1), out=self.f_Ic)
        h = np.multiply(com, self.mass_c, out=self.f_h)
        np.multiply(h[:, :, None], com[:, None, :], out=self.f_O)
        I6 = (self.feats @ G22).reshape(NSEG, 6, 6)
        IV = I6 @ V[:, :, None]
        # bias forces with qdd = 0 (the world accelerating at -g), minus contact wrenches
        acc = ANC @ c
        acc[:, 3:] += self.minus_g
        fb = (I6 @ acc[:, :, None])[:, :, 0]
        fb += ((V @ CRF).reshape(NSEG, 6, 6) @ IV)[:, :, 0]
        if contact is not None:
            self._subtract_contact(fb, Vx, cpos, contact)
        ft = DESC @ fb
        # springs (Eq. 7) minus the bias, in slots
        rs = np.einsum("sjk,sk->sj", S, ft).reshape(NS)
        if not springs.zero:
            rs += springs.d1 * qds
            rs += springs.k1 * (ang - springs.r1)
        # mass matrix (composite rigid bodies) in the internal DOF order
        Ic = (DESC @ I6.reshape(NSEG, 36)).reshape(NSEG, 6, 6)
        self.S39.take(REAL, axis=0, out=self.Sx3)
        (S @ Ic).reshape(NS, 6).take(REAL, axis=0, out=self.Fx3)
        self.Fx0[...] = Ic[0, 3:]
        H = self.Sx @ self.Fx.T
        H *= AMASK
        np.add(H, H.T, out=self.aug_M)
        rhs = self.rhs
        np.negative(ft[0, 3:], out=self.rhs0)
        rs.take(REAL, out=self.rhs3)
        np.negative(self.rhs3, out=self.rhs3)
        Xi = self._inverse_factor()                                   # L^-T
        self.last = (V, IV, com, cpos)
        return (Xi @ (rhs @ Xi)).take(EXT_OF_DOF)
