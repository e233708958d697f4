"""The MonoKinetics body as a Pinocchio model: an independent rigid-body dynamics reference.

Dev / test / benchmark only (``pip install pin==2.7.0``, the last release that works with the
numpy < 2 that the ``bpy`` wheel pins); nothing in ``core`` or ``addon`` imports it.

:func:`pinocchio_model` builds, from a :class:`core.physics.BodyModel`, a Pinocchio model with
the same generalised coordinates in the same order (``core.skeleton.DOF_NAMES``):

* root: three prismatic joints along world x, y, z (``q[0:3]``, the pelvis joint's world
  position), then revolute joints about z, x, y (``q[3:6]``; ``R_pelvis = Rz Rx Ry``);
* every internal DOF one revolute joint about its signed axis (``docs/physics.md``); the
  first joint of a segment sits at the segment's joint offset ``c_s`` in its parent's frame,
  the others of the same segment at the same point (consecutive axes intersect);
* the segment's mass, COM and inertia on the last joint of its chain; the intermediate bodies
  are massless.

Pinocchio's ``q`` and ``v`` then equal ours (``v`` = the time derivatives of the Euler angles
too, because every root rotation is its own 1-DOF joint), so ``pinocchio.aba`` /
``crba`` / ``rnea`` are directly comparable with :func:`core.physics.forward_dynamics`,
:func:`core.physics.mass_matrix` and :func:`core.physics.inverse_dynamics`.
"""
from __future__ import annotations

import numpy as np

from core import skeleton as sk
from core.physics.model import BodyModel

_UNIT = np.eye(3)


def pinocchio_model(body: BodyModel):
    """(pinocchio.Model, pinocchio.Data) of ``body`` (same q, v and gravity)."""
    import pinocchio as pin

    topo = body.topology
    model = pin.Model()
    model.gravity = pin.Motion(np.asarray(body.gravity, float), np.zeros(3))
    last_joint = {}                          # segment -> id of its last joint
    for s in range(sk.N_SEGMENTS):
        dofs = [int(k) for k in topo.seg_dofs[s]]
        parent = int(topo.parent[s])
        jid = 0 if parent < 0 else last_joint[parent]
        for i, k in enumerate(dofs):
            axis = _UNIT[int(topo.dof_axis[k])] * float(topo.dof_sign[k])
            if topo.dof_is_rot[k]:
                joint = pin.JointModelRevoluteUnaligned(*axis)
            else:
                joint = pin.JointModelPrismaticUnaligned(*axis)
            offset = np.asarray(body.joint_offset[s], float) if i == 0 else np.zeros(3)
            placement = pin.SE3(np.eye(3), offset)
            jid = model.addJoint(jid, joint, placement, sk.DOF_NAMES[k])
            inertia = (pin.Inertia(float(body.mass[s]), np.asarray(body.com[s], float),
                                   np.asarray(body.inertia[s], float))
                       if i == len(dofs) - 1 else pin.Inertia.Zero())
            model.appendBodyToJoint(jid, inertia, pin.SE3.Identity())
        last_joint[s] = jid
    if model.nq != sk.N_DOF or model.nv != sk.N_DOF:
        raise AssertionError(f"pinocchio model has nq={model.nq}, nv={model.nv}")
    names = list(model.names)[1:]
    if names != list(sk.DOF_NAMES):
        raise AssertionError(f"pinocchio joint order {names} != DOF_NAMES")
    return model, model.createData()


def add_contact_frames(pmodel, body: BodyModel) -> list:
    """Add one Pinocchio operational frame per contact point of ``body`` (on the last joint of
    its foot) to ``pmodel``; returns the frame ids in ``body.contact_names`` order.  Call
    ``pmodel.createData()`` afterwards."""
    import pinocchio as pin
    names = body.segment_names
    return [pmodel.addFrame(pin.Frame(
        f"c{c}", pmodel.getJointId(f"{names[seg]}.flexion"), 0,
        pin.SE3(np.eye(3), np.asarray(loc, float)), pin.FrameType.OP_FRAME))
        for c, (seg, loc) in enumerate(zip(body.contact_segment, body.contact_local))]
