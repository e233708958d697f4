"""A tiny joint model made with the physical model itself (shared by the joint-model tests).

Four short sequences of the same body (bone lengths of CMU 07_01), each simulated from standing
with its own known Theta (spring rest postures: upright, trunk flexed, arms raised, knees and
hips bent), so every ``Theta_k`` is exact and no fit is needed; the base poses are the PCA of
these sequences and every ``D_k`` is Eq. (11) of its simulated joints.  Soft damping keeps the
explicit integrator's steps large (a few seconds for all four).
"""
from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np

from core import skeleton as sk
from core.nrsfm.model import fit_motion_model
from core.physics import BodyModel
from core.physics.fit import Theta
from core.train import SequenceFit, TrainingSequence, TrainSettings, assemble, simulate_theta
from core.types import Motion3D

ROOT = Path(__file__).resolve().parents[2]
FPS = 30.0
N_FRAMES = 10
POSTURES = (
    {},
    {"trunk.flexion": 0.35},
    {"l_upper_arm.flexion": 0.9, "r_upper_arm.flexion": 0.9},
    {"l_thigh.flexion": 0.35, "r_thigh.flexion": 0.35, "l_shank.flexion": 0.6,
     "r_shank.flexion": 0.6},
)


def settings() -> TrainSettings:
    return TrainSettings(category="synthetic", physics_category="lifting", n_components=6,
                         n_bases=6, ridge=1e-3, ridge_noise=0.0, n_neighbors=2)


def rest_posture(**angles: float) -> np.ndarray:
    names = sk.DOF_NAMES[6:]
    r = np.zeros(sk.N_INTERNAL_DOF)
    for k, v in angles.items():
        r[names.index(k)] = v
    return r


def known_theta(body: BodyModel, posture: dict) -> Theta:
    r = rest_posture(**posture)
    kap = np.full((2, sk.N_INTERNAL_DOF), 300.0)
    damp = np.full((2, sk.N_INTERNAL_DOF), 2.0)
    return Theta(q0=body.neutral_q(), qd0=np.zeros(sk.N_DOF), kappa=kap,
                 q_rest=np.stack([0.7 * r, r]), damping=damp, kappa_v=5.0e4, d_v=5.0e2,
                 d_h=5.0e2, category="lifting")


@lru_cache(maxsize=1)
def build():
    """(joint model, list of simulated Motion3D, list of known Theta)."""
    st = settings()
    src = Motion3D.load_npz(ROOT / "sample_data" / "mocap" / "walking" / "07_01.npz")
    body = BodyModel.from_motion(src, st.body_mass, table=st.table, contact=st.contact)
    edges = np.array([0, N_FRAMES // 2, N_FRAMES])
    from core.physics import contact_positions
    seqs, fits, motions, thetas = [], [], [], []
    for i, posture in enumerate(POSTURES):
        th = known_theta(body, posture)
        sim = simulate_theta(th.to_vector(), body.reference_pose, edges, FPS, N_FRAMES,
                             "lifting", st)
        motion = Motion3D(positions=sim.joint_positions(), fps=FPS, joints=sk.JOINTS,
                          source=f"synthetic posture {i}")
        clearance = float(contact_positions(body, th.q0)[:, 2].min())
        seqs.append(TrainingSequence(motion=motion, clip=f"posture{i}", file="<synthetic>",
                                     start=0, stop=N_FRAMES, synthetic=True,
                                     info={"posture": dict(posture)}))
        fits.append(SequenceFit(theta=th.to_vector(), edges=edges,
                                reference_pose=np.array(body.reference_pose),
                                clearance=clearance, diagnostics={"synthetic": True}))
        motions.append(motion)
        thetas.append(th)
    mm = fit_motion_model(motions, "synthetic", joints=sk.JOINTS, n_components=st.n_components,
                          n_bases=st.n_bases, ridge=st.ridge)
    jm = assemble(seqs, fits, mm, st, training={"note": "tests/core/jm_synthetic.py"})
    return jm, motions, thetas
