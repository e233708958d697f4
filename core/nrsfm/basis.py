"""The DCT trajectory basis ``B`` (f x b) of Sec. 3, Eq. (5).

Column ``m`` of ``B`` samples the ``m``-th DCT-II cosine at the ``f`` frame centres of the clip:

    ``B[i, m] = c_m cos(pi * m * (2 i + 1) / (2 f))``,  ``c_0 = 1``, ``c_m = sqrt(2)`` (m > 0).

Scaling.  The columns are orthogonal with ``B^T B = f I_b`` (for ``b <= f``), i.e. the orthonormal
DCT-II scaled by ``sqrt(f)``.  With this scaling a weight matrix ``D`` means the same trajectory
whatever the clip length: ``D[0]`` is the clip mean of the shape coefficients and ``D[m]`` the
amplitude of the ``m``-th half-cosine over the clip, so weights of clips of different lengths can
be compared (the k-NN of Sec. 5 needs that).
"""
from __future__ import annotations

import numpy as np

from ..errors import InvalidValueError

__all__ = ["dct_basis"]


def dct_basis(n_frames: int, n_bases: int) -> np.ndarray:
    """DCT-II trajectory basis, shape ``(n_frames, n_bases)``, with ``B^T B = n_frames * I``.

    Parameters
    ----------
    n_frames : int
        Clip length ``f`` (>= 1).
    n_bases : int
        Number of basis functions ``b`` (>= 1).  ``b > f`` is allowed (the extra columns then
        alias lower frequencies and ``B`` is rank deficient); the solver never asks for that.

    Returns
    -------
    ndarray, shape (n_frames, n_bases)
    """
    f, b = int(n_frames), int(n_bases)
    if f < 1 or b < 1:
        raise InvalidValueError(f"DCT basis needs n_frames >= 1 and n_bases >= 1, got {f}, {b}")
    i = np.arange(f)[:, None]
    m = np.arange(b)[None, :]
    basis = np.cos(np.pi * m * (2 * i + 1) / (2.0 * f))
    basis[:, 1:] *= np.sqrt(2.0)
    return basis
