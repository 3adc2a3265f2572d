"""The errors vsqp-link raises.

Every error a user can cause derives from :class:`VsqpLinkError` and also from the
builtin that fits it, so library users can catch either. Only the CLI turns them into
one line on stderr and an exit code.
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = [
    "read_text_file",
    "AirframeError",
    "BuildError",
    "ConfigError",
    "LinkError",
    "RecorderError",
    "PeerGone",
    "SequenceError",
    "VsqpLinkError",
]


class VsqpLinkError(Exception):
    """Base class of every error vsqp-link raises on purpose."""


class AirframeError(VsqpLinkError, ValueError):
    """An airframe file or value is invalid; the message names the field."""


class BuildError(VsqpLinkError, ImportError):
    """A compiled part of the package was not built (the message says how to build it)."""


class SequenceError(VsqpLinkError, ValueError):
    """A step sequence is unknown or invalid."""


class ConfigError(VsqpLinkError, ValueError):
    """A controller, plant or run setting is invalid."""


class RecorderError(VsqpLinkError, OSError):
    """The log cannot be written."""


class LinkError(VsqpLinkError, OSError):
    """A MAVLink port cannot be opened, or the flight controller does not answer."""


class PeerGone(LinkError):
    """The flight controller went away mid-run (a closed connection, or silence past the
    failsafe): the run ends with what was flown (``vsqp-link hil`` exits 4)."""


MAX_TEXT_FILE_BYTES = 16 * 2**20
"""The largest text file a user may name (an airframe, a sequence, a key): 16 MB."""


def read_text_file(path: Path, what: str, error: type[VsqpLinkError]) -> str:
    """The UTF-8 text of a file a user named, or ``error`` saying in words why not
    (``what``: "airframe file", "sequence file", ...).

    Parameters
    ----------
    path : Path
        The file; the error's message starts with it.
    what : str
        What the file is, in the error's words.
    error : type[VsqpLinkError]
        The error raised when the file cannot be read, is larger than 16 MB
        (:data:`MAX_TEXT_FILE_BYTES`) or is not UTF-8 text.
    """
    if os.path.isdir(path):
        raise error(f"{path}: cannot read {what}: it is a folder")
    if os.path.exists(path) and not os.path.isfile(path):  # a device or a pipe: no end
        raise error(f"{path}: cannot read {what}: not a regular file")
    try:
        with open(path, "rb") as f:
            data = f.read(MAX_TEXT_FILE_BYTES + 1)
        if len(data) > MAX_TEXT_FILE_BYTES:
            raise error(f"{path}: cannot read {what}: larger than {MAX_TEXT_FILE_BYTES} bytes")
        return data.decode("utf-8")
    except OSError as exc:
        raise error(f"{path}: cannot read {what}: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise error(f"{path}: not a text file (the {what} must be UTF-8 text)") from None
