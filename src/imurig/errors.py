"""The one exception family of imurig.

Every error raised for bad input is an :class:`ImuRigError` carrying where the problem was
(``file``, ``line`` or ``row``), what was expected and how to fix it; the CLI prints
``str(error)`` and exits with code 2.
"""

from __future__ import annotations


class ImuRigError(Exception):
    """A problem with the user's input, explained: what, where, what was expected, the fix."""

    def __init__(self, message: str, *, file=None, line: int | None = None,
                 expected: str | None = None, fix: str | None = None):
        super().__init__(message)
        self.message = message
        self.file = None if file is None else str(file)
        self.line = line
        self.expected = expected
        self.fix = fix

    def __str__(self) -> str:
        where = ""
        if self.file:
            where = self.file + (f":{self.line}" if self.line is not None else "") + ": "
        elif self.line is not None:
            where = f"line {self.line}: "
        parts = [where + self.message]
        if self.expected:
            parts.append(f"  expected: {self.expected}")
        if self.fix:
            parts.append(f"  fix: {self.fix}")
        return "\n".join(parts)


class FormatError(ImuRigError):
    """A file could not be read: wrong layout, header, cell or value."""


class RigError(ImuRigError):
    """A rig is unusable: no recognisable humanoid, broken hierarchy, unsupported skin."""


class MappingError(ImuRigError):
    """The sensor-to-bone assignment or the mapper's options do not fit the data."""
