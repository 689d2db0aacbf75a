"""The exceptions of the ites package.

Every error the kernel reports is an :class:`ites.Error`; each class also derives from the
built-in exception a Python user would expect, so ``except ValueError`` catches a bad
configuration value or a bad input as usual.
"""

from __future__ import annotations

__all__ = [
    "Error",
    "ConfigError",
    "InputError",
    "StateError",
    "CheckpointError",
    "AgentMemoryError",
    "DivergedError",
    "EnvError",
    "RecordingError",
]


class Error(Exception):
    """Any error of the ites kernel."""


class ConfigError(Error, ValueError):
    """A configuration field is unknown, unparsable or out of range.

    ``field`` is the dotted name of the field (``"controller.td3.actor_lr"``; ``"set"`` for an
    unknown name given to :meth:`ites.Config.set`).
    """

    field: str = ""


class InputError(Error, ValueError):
    """A value handed to the agent has the wrong length, is not finite, or is out of range.

    ``what`` names the argument (``"obs"``, ``"achieved_goal"``, ``"reward"``, ...), ``index``
    the element (``None`` for a scalar or a length error).
    """

    what: str = ""
    index: int | None = None


class StateError(Error, RuntimeError):
    """The call is not valid in the agent's current state (e.g. ``act`` before ``begin_episode``)."""


class CheckpointError(Error, ValueError):
    """A checkpoint or policy file could not be read or written.

    ``kind`` is one of ``"corrupt"``, ``"version"``, ``"config_mismatch"``, ``"wrong_kind"``, ``"io"``.
    """

    kind: str = ""


class AgentMemoryError(Error, MemoryError):
    """The agent needs more memory (``needed`` bytes) than ``memory_limit`` or the system allows."""

    needed: int = 0
    limit: int | None = None


class DivergedError(Error, RuntimeError):
    """An update produced a non-finite loss or weight and was rolled back (``what`` says which)."""

    what: str = ""


class EnvError(Error, ValueError):
    """A built-in environment refused a call (unknown name, bad action, step before reset)."""


class RecordingError(Error, OSError):
    """A recording could not be written (an unwritable path, a full disk) or read.

    The agent is never affected: it keeps training, and nothing more is recorded after a
    failed write.
    """
