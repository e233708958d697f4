"""One exception family for everything MonoKinetics raises on bad input or failed computation.

Every error carries enough context for a user to act on it: the file, and where it applies the
line, frame or joint at fault.  Messages are formatted as ``"<file>:<line>: <what>"`` or
``"<file>: frame <n>: <what>"`` so they read well in a terminal and in Blender's status bar.
"""
from __future__ import annotations

from pathlib import Path
from typing import Optional, Union

PathLike = Union[str, Path]


class MonoKineticsError(Exception):
    """Base class of every error MonoKinetics raises deliberately.

    Parameters
    ----------
    message : str
        What is wrong, in words a user can act on.
    path : str or Path, optional
        The file at fault.
    line : int, optional
        1-based line number in ``path``.
    frame : int, optional
        0-based frame index.
    joint : str, optional
        Name of the joint (or marker, channel, column) at fault.
    """

    def __init__(
        self,
        message: str,
        *,
        path: Optional[PathLike] = None,
        line: Optional[int] = None,
        frame: Optional[int] = None,
        joint: Optional[str] = None,
    ) -> None:
        self.message = message
        self.path = str(path) if path is not None else None
        self.line = line
        self.frame = frame
        self.joint = joint
        super().__init__(self._format())

    def _format(self) -> str:
        where = ""
        if self.path is not None:
            where = self.path
            if self.line is not None:
                where += f":{self.line}"
        parts = [where] if where else []
        if self.line is not None and self.path is None:
            parts.append(f"line {self.line}")
        if self.frame is not None:
            parts.append(f"frame {self.frame}")
        if self.joint is not None:
            parts.append(f"joint '{self.joint}'")
        prefix = ": ".join(parts)
        return f"{prefix}: {self.message}" if prefix else self.message


class InputFormatError(MonoKineticsError):
    """A file is not in the format it claims to be (wrong header, delimiter, truncated rows...)."""


class EmptyInputError(InputFormatError):
    """A file or folder holds no data at all."""


class InvalidValueError(MonoKineticsError):
    """A value is non-numeric, NaN/inf where not allowed, or outside its valid range."""


class UnknownJointError(MonoKineticsError):
    """A joint, marker or body-part name that no mapping knows, or that appears twice."""


class ShapeError(MonoKineticsError, ValueError):
    """An array passed to a public function has the wrong shape."""


class ModelFileError(MonoKineticsError):
    """A model file is missing, of the wrong version, or of the wrong category."""


class SolverError(MonoKineticsError):
    """A numerical method failed (diverged, did not converge, not enough data)."""


class CancelledError(MonoKineticsError):
    """The user cancelled a long computation through ``should_cancel()``."""
