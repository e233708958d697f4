"""MonoKinetics scientific core: pure numpy, never imports Blender.

Subpackages and modules
-----------------------
``core.errors``    the :class:`MonoKineticsError` family.
``core.skeleton``  the canonical joint set, bones and the paper's 13 segments / 29 DOF.
``core.types``     :class:`Tracks2D`, :class:`Motion3D`, :class:`ForcePlate`, :class:`Event`.
``core.io``        readers (and writers) of 2D track and 3D mocap files.
"""
from .errors import MonoKineticsError  # noqa: F401
from .types import Event, ForcePlate, Motion3D, Tracks2D  # noqa: F401

__version__ = "0.1.0"
