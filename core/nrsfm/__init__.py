"""Monocular 3D reconstruction (Sec. 3 of Zell et al. 2017): NRSfM with learned base poses.

* :mod:`core.nrsfm.basis`       the DCT trajectory basis ``B``.
* :mod:`core.nrsfm.model`       :class:`MotionModel`: PCA base poses ``Q_0..Q_k``, Eq. (11), files.
* :mod:`core.nrsfm.solver`      :func:`reconstruct`: the camera / weight solver of Eq. (6).
* :mod:`core.nrsfm.reference`   cvxpy formulations of both sub-problems (tests, benchmarks only).
* :mod:`core.nrsfm.synthetic`   weak-perspective projections of 3D motion (evaluation, tests).
* :mod:`core.nrsfm.validation`  choosing ``k``, ``b`` and the ridge by leave-one-sequence-out.
* :mod:`core.nrsfm.train`       ``python -m core.nrsfm.train``: a validated model file.

Everything except ``reference`` needs numpy only (Blender's bundled numpy is enough).

Typical use::

    from core.io import read_tracks
    from core.nrsfm import MotionModel, reconstruct
    model = MotionModel.load("sample_data/models/nrsfm_walking.npz", category="walking")
    rec = reconstruct(read_tracks("clip.csv"), model)
    rec.poses        # (F, J, 3) metres, camera frame;  rec.body_poses: model frame, Z up
"""
from .basis import dct_basis  # noqa: F401
from .model import MODEL_VERSION, MotionModel, canonical_poses, fit_motion_model  # noqa: F401
from .solver import Reconstruction, reconstruct  # noqa: F401
