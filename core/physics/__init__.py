"""The physical model of Sec. 4: a 13-segment, 29-DOF mass-spring body with ground contact.

Pinocchio-style split: an immutable :class:`BodyModel` (tree, offsets, inertias, contact
points), free functions over batches of states, and result objects.

>>> model = BodyModel.from_segment_lengths(lengths, body_mass=75.0)       # doctest: +SKIP
>>> q = model.neutral_q()                                                  # doctest: +SKIP
>>> qdd = forward_dynamics(model, q, np.zeros(29))                         # doctest: +SKIP
>>> res = simulate(model, q, qd0, t, SpringParams(300, 0, 5), ContactParams())  # doctest: +SKIP

Modules
-------
model       :class:`BodyModel`, conventions of axes, signs and contact points
kinematics  :func:`forward_kinematics`, :func:`joint_positions`, Jacobians
dynamics    :func:`forward_dynamics` (ABA / CRBA), :func:`inverse_dynamics` (RNEA), energy,
            momentum, :class:`Workspace` (mutable per-batch scratch, pinocchio's Data)
tmt         the paper's TMT formulation (Eq. 9): :func:`mass_matrix`, reference forward dynamics
forces      :class:`SpringParams` (Eq. 7), :class:`ContactParams` (Eq. 8)
integrate   :func:`dopri5`, batched Dormand-Prince 5(4) with dense output
simulate    :func:`simulate` -> :class:`SimulationResult`
ik          :func:`inverse_kinematics`
"""
from .dynamics import (Workspace, center_of_mass, forward_dynamics, inverse_dynamics,
                       kinetic_energy, momentum, point_wrenches, potential_energy)
from .forces import ContactParams, SpringParams
from .ik import IKResult, euler_zxy, inverse_kinematics
from .integrate import IntegrationStats, dopri5
from .kinematics import (Kinematics, contact_positions, forward_kinematics, joint_positions,
                         point_jacobian, segment_jacobians)
from .model import (BodyModel, bone_lengths_array, mean_bone_lengths, segment_shapes,
                    template_pose)
from .simulate import SimulationResult, energy, simulate, state_derivative
from .tmt import mass_matrix, tmt_forward_dynamics, tmt_terms

__all__ = [
    "BodyModel", "bone_lengths_array", "mean_bone_lengths", "segment_shapes", "template_pose",
    "Kinematics", "forward_kinematics", "joint_positions", "contact_positions",
    "point_jacobian", "segment_jacobians",
    "Workspace", "forward_dynamics", "inverse_dynamics", "kinetic_energy", "potential_energy",
    "momentum",
    "center_of_mass", "point_wrenches",
    "mass_matrix", "tmt_terms", "tmt_forward_dynamics",
    "SpringParams", "ContactParams",
    "dopri5", "IntegrationStats",
    "inverse_kinematics", "IKResult", "euler_zxy",
    "simulate", "SimulationResult", "state_derivative", "energy",
]
