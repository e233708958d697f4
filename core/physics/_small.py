"""Right-hand side for a FEW states (2 <= B < :data:`core.physics._engine.SMALL_BELOW`),
written for the fewest numpy calls (internal).

The per-phase search of the pipeline integrates batches of 3-27 states, where the batch-first
engine (:mod:`._engine`, a loop over the levels of the tree) costs 0.6-1.9 ms per right-hand
side, nearly all of it numpy's per-call overhead.  This is :mod:`._single`'s arrangement (the
rotation products along the tree by pointer jumping, tree sums as products with constant
ancestor matrices, the spatial inertias from a feature map, one Cholesky factorisation of the
augmented mass matrix) with a leading batch axis on every buffer, so that a batch costs about
as many numpy calls as one state.  Same mathematics and layout as :mod:`._single`; the
constants are its own.  Spring and contact parameters are shared or per member.
"""
from __future__ import annotations

import numpy as np

from . import _engine as eg
from ._single import (_Fused, A42, AX_SIGN, ANC, ANC1, CRF, CRM, DESC, EPS9, EXT_OF_DOF, G22, NDOF,
                      NS, NSEG, OWN, REAL, SD39, AMASK, EB, EC, ES, STR)

_EYE3 = np.eye(3)
_PARENT = eg.PARENT                                                 # root -> NSEG (identity)


def _segment_rounds():
    """Predecessor arrays of the pointer-jumping rounds over the 13 segments (index NSEG =
    identity): the deepest chain has 4 segments, so 2 rounds."""
    pred = np.append(_PARENT, NSEG)
    rounds, p = [], pred.copy()
    depth = max(int(eg.ANC[s].sum()) for s in range(NSEG))
    while (1 << len(rounds)) < depth:
        rounds.append(p.copy())
        p = p[p]
    return rounds


SEG_ROUNDS = _segment_rounds()
# local axis of slot (s, j) = column SLOT_AXIS[s, j] of the segment's partial product before
# the slot (a rotation fixes its own axis): slot 0 a constant unit vector, slot 1 a column of
# E0, slot 2 one of E0 E1; flat indices into E (39 x 9) and E0 E1 (13 x 9)
_AX = eg.SLOT_AXIS
AX0 = np.zeros((NSEG, 3))
AX0[np.arange(NSEG), _AX[:, 0]] = 1.0
AX1_IDX = (np.arange(NSEG)[:, None] * 27 + np.arange(3)[None, :] * 3 + _AX[:, 1:2])
AX2_IDX = (np.arange(NSEG)[:, None] * 9 + np.arange(3)[None, :] * 3 + _AX[:, 2:3])


class Small(_Fused):
    """Buffers and constants for evaluating one model's right-hand side on ``B`` states.

    After a call, ``aug`` (B, 58, 58) holds the augmented mass matrices (internal DOF order),
    ``S39`` (B, 39, 6) the world motion subspaces of the slots and ``last`` the tuple
    ``(V (B, 13, 6), IV (B, 13, 6, 1), com (B, 13, 3), cpos (B, P, 3))`` of the states.
    """

    PARAM_SHAPE = (-1, 1)
    BATCHED = True

    def energy(self) -> np.ndarray:
        V, IV, com, _ = self.last
        return 0.5 * np.einsum("bsk,bsk->b", V, IV[..., 0]) - (com @ self.md.gravity) @ \
            self.md.mass

    def __init__(self, md: eg.ModelData, B: int) -> None:
        self._model(md)
        self.B, P = B, self.P
        self.pts_seg = md.pts_seg
        # elementary rotations of the slots, E (B, 13, 3 slots, 3, 3), and E0 E1 per segment
        self.E = np.empty((B, NSEG, 3, 3, 3))
        self.E_flat = self.E.reshape(B, NS, 9)
        self.E0, self.E1, self.E2 = self.E[:, :, 0], self.E[:, :, 1], self.E[:, :, 2]
        self.L1 = np.empty((B, NSEG, 3, 3))
        # pointer jumping over the segments (row NSEG = identity); the rounds alternate buffers
        self.Ya = np.empty((B, NSEG + 1, 3, 3))
        self.Yb = np.empty((B, NSEG + 1, 3, 3))
        for Y in (self.Ya, self.Yb):
            Y[:, NSEG] = np.eye(3)
        self.axT = np.empty((B, NSEG, 3, 3))                          # local axes, slot rows
        self.axT[:, :, 0] = AX0
        self.axW = np.empty((B, NSEG, 3, 3))                          # world axes, slot rows
        self.S = np.empty((B, NSEG, 3, 6))
        self.S39 = self.S.reshape(B, NS, 6)
        self.S_ang, self.S_lin = self.S[..., :3], self.S[..., 3:]
        self.SQx = np.zeros((B, NS + 3, 6))                           # slot twists + root trans
        self.SQ39 = self.SQx[:, :NS]
        self.SQ_t = self.SQx[:, NS:, 3:]
        self.Vx = np.empty((B, NSEG + 1, 6))
        self.V = self.Vx[:, :NSEG]
        self.feats = np.zeros((B, NSEG, 22))
        self.feats[:, :, 21] = md.mass
        f = self.feats
        self.f_Ic = f[..., 0:9].reshape(B, NSEG, 3, 3)
        self.f_O = f[..., 9:18].reshape(B, NSEG, 3, 3)
        self.f_h = f[..., 18:21]
        self.Sx = np.zeros((B, NDOF, 6))
        self.Sx[:, 0, 3] = self.Sx[:, 1, 4] = self.Sx[:, 2, 5] = 1.0
        self.Sx3 = self.Sx[:, 3:]
        self.Fx = np.empty((B, NDOF, 6))
        self.Fx3, self.Fx0 = self.Fx[:, 3:], self.Fx[:, 0:3]
        self.aug = np.empty((B,) + eg._AUG.shape)
        self.aug[:] = eg._AUG
        self.aug_M = self.aug[:, :NDOF, :NDOF]
        self.rhs = np.empty((B, 1, NDOF))
        self.rhs0, self.rhs3 = self.rhs[:, 0, 0:3], self.rhs[:, 0, 3:]
        self.w = np.empty((B, P, 6))
        self._wrench_views()
        self.z = np.empty((B, P))
        self.t1 = np.empty((B, P))
        self.t2 = np.empty((B, P))

    def kinematics(self, q: np.ndarray):
        """(R (B, 13, 3, 3), origin, com (B, 13, 3), cpos (B, P, 3), ang (B, 39)) of q
        (B, 29); the world DOF axes (slot rows, unsigned) are left in ``self.axW``."""
        ang = q.take(SD39, axis=1)
        if ang.size > eg.TAN_MIN:           # cos/sin from the half-angle tangent (module doc
            t = np.tan(0.5 * ang)           # of core.physics._engine: vectorised, they are not)
            s = t * t
            s += 1.0
            np.divide(2.0, s, out=s)        # 2 / (1 + t^2)
            c = s - 1.0                     # (1 - t^2) / (1 + t^2)
            s *= t                          # 2 t / (1 + t^2)
        else:
            c, s = np.cos(ang), np.sin(ang)
        E = self.E_flat
        np.multiply(c[..., None], EC, out=E)
        E += EB
        E += s[..., None] * ES
        # the segments' joint rotations E0 E1 E2, then the world rotations along the tree
        L1 = np.matmul(self.E0, self.E1, out=self.L1)
        Ya, Yb = self.Ya, self.Yb
        np.matmul(L1, self.E2, out=Ya[:, :NSEG])
        for p in SEG_ROUNDS:
            np.matmul(Ya.take(p, axis=1), Ya, out=Yb)
            Ya, Yb = Yb, Ya
        R = Ya[:, :NSEG]
        # world axes: the parent's rotation times the local axes (module constants AX*)
        axT = self.axT
        self.E_flat.reshape(self.B, -1).take(AX1_IDX, axis=1, out=axT[:, :, 1])
        L1.reshape(self.B, -1).take(AX2_IDX, axis=1, out=axT[:, :, 2])
        np.matmul(axT, np.swapaxes(Ya.take(_PARENT, axis=1), -1, -2), out=self.axW)
        W = Ya.take(self.pts_seg, axis=1) @ self.pts_loc             # (B, npts, 3, 1)
        no = self.no
        origin = ANC1 @ W[:, :no, :, 0]
        origin += q[:, None, 0:3]
        com = origin + W[:, no:no + NSEG, :, 0]
        cpos = origin.take(self.cseg, axis=1)
        cpos += W[:, no + NSEG:, :, 0]
        return R, origin, com, cpos, ang

    def __call__(self, y: np.ndarray, springs: "eg.Springs", contact) -> np.ndarray:
        """qdd (B, 29) of the states y (B, 58)."""
        B = self.B
        q, qd = y[:, :NDOF], y[:, NDOF:]
        R, origin, com, cpos, ang = self.kinematics(q)
        # motion subspaces S (B, 13, 3, 6) = [a; p x a]
        S = self.S
        np.multiply(self.axW, AX_SIGN, out=self.S_ang)
        Ko = (origin @ EPS9).reshape(B, NSEG, 3, 3)                  # [p]x
        np.matmul(self.S_ang, np.swapaxes(Ko, -1, -2), out=self.S_lin)
        # twists (row 13: the root's parent, moving with the root translation)
        qds = qd.take(SD39, axis=1)
        np.multiply(self.S39, qds[..., None], out=self.SQ39)
        np.multiply(_EYE3, qd[:, None, 0:3], out=self.SQ_t)
        SQx = self.SQx
        Vx = np.matmul(A42, SQx, out=self.Vx)
        V = self.V
        # velocity-product accelerations c = sum_j (twist before slot j) x (S_j qd_j)
        Vb = STR @ SQx
        c = OWN @ ((Vb @ CRM).reshape(B, NS, 6, 6) @ self.SQ39[..., None])[..., 0]
        # spatial inertias about the origin
        X = R * self.Id if self.Ib is None else R @ self.Ib
        np.matmul(X, np.swapaxes(R, -1, -2), out=self.f_Ic)
        h = np.multiply(com, self.mass_c, out=self.f_h)
        np.multiply(h[..., None], com[..., None, :], out=self.f_O)
        I6 = (self.feats @ G22).reshape(B, NSEG, 6, 6)
        IV = I6 @ V[..., None]
        # bias forces with qdd = 0 (the world accelerating at -g), minus contact wrenches
        acc = ANC @ c
        acc[..., 3:] += self.minus_g
        fb = (I6 @ acc[..., None])[..., 0]
        fb += ((V @ CRF).reshape(B, NSEG, 6, 6) @ IV)[..., 0]
        if contact is not None:
            self._subtract_contact(fb, Vx, cpos, contact)
        ft = DESC @ fb
        # springs (Eq. 7) minus the bias, in slots
        rs = (S @ ft[..., None]).reshape(B, NS)
        if not springs.zero:
            rs += springs.d_rows * qds
            rs += springs.k_rows * (ang - springs.r_rows)
        # mass matrix (composite rigid bodies) in the internal DOF order
        Ic = (DESC @ I6.reshape(B, NSEG, 36)).reshape(B, NSEG, 6, 6)
        self.S39.take(REAL, axis=1, out=self.Sx3)
        (S @ Ic).reshape(B, NS, 6).take(REAL, axis=1, out=self.Fx3)
        self.Fx0[...] = Ic[:, 0, 3:]
        H = self.Sx @ np.swapaxes(self.Fx, -1, -2)
        H *= AMASK
        np.add(H, np.swapaxes(H, -1, -2), out=self.aug_M)
        np.negative(ft[:, 0, 3:], out=self.rhs0)
        rs.take(REAL, axis=1, out=self.rhs3)
        np.negative(self.rhs3, out=self.rhs3)
        Xi = self._inverse_factor()                                   # L^-T
        self.last = (V, IV, com, cpos)
        qdd = (Xi @ np.swapaxes(self.rhs @ Xi, -1, -2))[..., 0]
        return qdd.take(EXT_OF_DOF, axis=1)
