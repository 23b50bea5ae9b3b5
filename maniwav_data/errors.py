"""The package's one error hierarchy.

Every error the library raises on purpose derives from :class:`ManiwavError`. Each carries
the offending path (when there is one) and builds a one-line message, so the CLI can map
the whole hierarchy to ``ERROR: <path>: <problem>`` and an exit code in one place.
"""

from __future__ import annotations

from os import PathLike
from typing import Protocol, Union


class SupportsPath(Protocol):
    """A location that names itself by ``str()`` (a URL or an absolute path)."""

    url: str


# typing.Union, not `|`: the alias is evaluated at import, and the torch adapter runs on
# Python 3.9 (ManiWAV's stack), where `str | PathLike[str]` is a TypeError
Where = Union[str, "PathLike[str]", SupportsPath]
"""What an error (or a message) names: a path, a URL or a location."""


class ManiwavError(Exception):
    """Root of all maniwav-data errors.

    Args:
        message: what is wrong, one line, without the path.
        path: the file or folder the problem is about, if any (a path, a URL, or a
            :class:`~maniwav_data.store.location.Location`: kept as its text).
    """

    exit_code = 1

    def __init__(self, message: str, path: Where | None = None) -> None:
        self.message = " ".join(str(message).split())  # always one line
        self.path = None if path is None else str(path)
        super().__init__(self.one_line())

    def one_line(self) -> str:
        """The message as the CLI prints it: ``path: problem``."""
        return f"{self.path}: {self.message}" if self.path else self.message


class InputError(ManiwavError):
    """A source file or folder is missing, unreadable or not what it claims to be."""

    exit_code = 2


class MediaError(InputError):
    """An MP4/audio file cannot be probed or decoded (truncated, corrupt, missing a track)."""


class TelemetryError(InputError):
    """GPMF telemetry is malformed."""


class SchemaError(ManiwavError):
    """A file we wrote (or are asked to read) does not match its JSON Schema or version."""

    exit_code = 3


class WorkspaceError(ManiwavError):
    """A workspace is missing, incomplete, or a stage's prerequisite has not been run."""

    exit_code = 4


class ConfigError(ManiwavError):
    """Invalid options or parameters (bad ranges, unknown names, conflicting flags)."""

    exit_code = 2


class CalibrationError(ManiwavError):
    """Latency calibration could not produce a trustworthy estimate."""

    exit_code = 5


class UnsafePickleError(InputError):
    """A pickle tried to load something other than plain containers and numpy arrays."""


class ExportError(ManiwavError):
    """An export could not be completed."""

    exit_code = 6


class QualityCheckError(ManiwavError):
    """A report check of at least the requested severity fired (``--fail-on``)."""

    exit_code = 7


class StoredDataError(WorkspaceError):
    """Data a stage stored (a zarr chunk, an array's metadata) is missing or cannot be
    decoded: damage, never zeros. ``path`` is the store, the message names the key."""


class StorageError(ManiwavError):
    """A file or folder cannot be written: the disk is full, the folder is read-only or
    not ours. ``path`` is where the write failed."""
