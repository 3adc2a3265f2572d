"""The paths a user names, checked before anything is read or written.

An output is refused in one line (:class:`~vsqp_link.errors.ConfigError`) where
writing it would fail midway, block or do harm:

* a name longer than the file system takes (255 bytes a part on most);
* a folder that cannot be written (tried: a file made and dropped in it), or a file
  where a folder must be;
* a FIFO, device or socket: a writer's open would wait for a reader, or never end;
* a loop of symbolic links;
* one of the command's inputs, by device and inode, whatever the spelling (a hard
  link, ``./log.mcap``);
* an existing file of another kind than the one written: a log is never replaced by a
  TOML, nor a sequence by a figure (:class:`FileKind`).

Nothing here blocks: a path is looked at with ``stat``, and a regular file opened
non-blocking to read its first bytes (a FIFO put in its place meanwhile is seen by
``fstat`` and refused). An input is refused in one line for the same reasons, or for
not being there. :func:`write_output` writes a whole file beside the old one and
renames it over it, so a failure midway leaves what was there.
"""

from __future__ import annotations

import codecs
import contextlib
import errno
import json
import os
import re
import secrets
import shutil
import stat
import tempfile
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

from vsqp_link.errors import MAX_TEXT_FILE_BYTES, ConfigError, VsqpLinkError

__all__ = [
    "FIGURE_SUFFIXES",
    "FileKind",
    "JSON_TEXT",
    "MCAP_LOG",
    "NPZ_ARCHIVE",
    "PARAMS_FILE",
    "TOML_TEXT",
    "figure_kind",
    "file_name_part",
    "input_file",
    "output_file",
    "output_folder",
    "write_output",
]

_HEAD = 64
"""The bytes of an existing file its kind is told by (its magic number)."""


@dataclass(frozen=True)
class FileKind:
    """A kind of file a command writes, and how an existing one is told to be of it.

    Attributes
    ----------
    name : str
        In words, for the one line ("an MCAP log").
    holds : Callable[[bytes], bool]
        Whether a file whose first bytes (or, with ``whole``, whole content) these are
        is of the kind.
    whole : bool
        Test the whole file (text formats), not its first bytes.
    """

    name: str
    holds: Callable[[bytes], bool]
    whole: bool = False


def _text(data: bytes) -> str | None:
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        return None


def _is_toml(data: bytes) -> bool:
    from vsqp_link.usertext import load_toml

    text = _text(data)
    try:
        return text is not None and isinstance(load_toml(text, "", VsqpLinkError), dict)
    except VsqpLinkError:
        return False


def _is_json(data: bytes) -> bool:
    try:
        json.loads(data)
    except (ValueError, RecursionError):
        return False
    return True


def _is_params(data: bytes) -> bool:
    from vsqp_link.px4_params import parse_params

    text = _text(data)
    try:
        return text is not None and parse_params(text, "") is not None
    except VsqpLinkError:
        return False


MCAP_MAGIC = b"\x89MCAP0\r\n"


MCAP_LOG = FileKind("an MCAP log", lambda head: head.startswith(MCAP_MAGIC))
NPZ_ARCHIVE = FileKind(
    "a NumPy .npz archive", lambda head: head.startswith((b"PK\x03\x04", b"PK\x05\x06"))
)
TOML_TEXT = FileKind("TOML", _is_toml, whole=True)
JSON_TEXT = FileKind("JSON", _is_json, whole=True)
PARAMS_FILE = FileKind("a QGroundControl .params file", _is_params, whole=True)


def _svg(head: bytes) -> bool:
    return head.lstrip().startswith((b"<?xml", b"<svg", b"<!DOCTYPE svg"))


FIGURE_SUFFIXES: dict[str, tuple[str, Callable[[bytes], bool]]] = {
    ".png": ("a PNG image", lambda h: h.startswith(b"\x89PNG\r\n\x1a\n")),
    ".pdf": ("a PDF document", lambda h: h.startswith(b"%PDF")),
    ".svg": ("an SVG image", _svg),
    ".svgz": ("a compressed SVG image", lambda h: h.startswith(b"\x1f\x8b")),
    ".jpg": ("a JPEG image", lambda h: h.startswith(b"\xff\xd8\xff")),
    ".jpeg": ("a JPEG image", lambda h: h.startswith(b"\xff\xd8\xff")),
    ".tif": ("a TIFF image", lambda h: h.startswith((b"II*\x00", b"MM\x00*"))),
    ".tiff": ("a TIFF image", lambda h: h.startswith((b"II*\x00", b"MM\x00*"))),
    ".webp": ("a WebP image", lambda h: h[:4] == b"RIFF" and h[8:12] == b"WEBP"),
    ".eps": ("a PostScript figure", lambda h: h.startswith(b"%!PS")),
    ".ps": ("a PostScript figure", lambda h: h.startswith(b"%!PS")),
}
"""The figure formats whose files are told by their first bytes; a figure of another
format matplotlib writes (raw, rgba, pgf) replaces only an empty file."""


def figure_kind(path: Path) -> FileKind:
    """The kind of figure ``path`` names, by its extension."""
    name, holds = FIGURE_SUFFIXES.get(
        path.suffix.lower(), (f"a figure ({path.suffix})", lambda _: False)
    )
    return FileKind(name, holds)


_KNOWN: tuple[FileKind, ...] = (
    MCAP_LOG,
    FileKind("a PX4 ULog", lambda h: h.startswith(b"ULog\x01\x12\x35")),
    *(figure_kind(Path(f"x{s}")) for s in FIGURE_SUFFIXES),
    FileKind("a zip archive", NPZ_ARCHIVE.holds),
)


def _described(head: bytes) -> str:
    """What a file whose first bytes are ``head`` is, in words."""
    for kind in _KNOWN:
        if kind.holds(head):
            return kind.name
    try:  # (the head may end inside a character)
        text = codecs.getincrementaldecoder("utf-8")().decode(head, final=False)
    except UnicodeDecodeError:
        return "binary data"
    return "binary data" if "\x00" in text else "text"


_TYPES = (
    (stat.S_ISREG, "a file"),
    (stat.S_ISDIR, "a folder"),
    (stat.S_ISFIFO, "a FIFO (named pipe)"),
    (stat.S_ISCHR, "a character device"),
    (stat.S_ISBLK, "a block device"),
    (stat.S_ISSOCK, "a socket"),
)


def _what(mode: int) -> str:
    """What a file is, by its type, in words."""
    return next((name for test, name in _TYPES if test(mode)), "neither a file nor a folder")


def _said(where: str, exc: OSError) -> ConfigError:
    """An OS error on ``where`` as the one line."""
    if exc.errno == errno.ELOOP:
        return ConfigError(f"{where}: a loop of symbolic links")
    if exc.errno == errno.ENAMETOOLONG:
        return ConfigError(f"{where}: the name is too long for the file system")
    return ConfigError(f"{where}: {exc.strerror or exc}")


def _check_name_lengths(path: Path, where: str) -> None:
    """Each part of ``path`` within what the file system takes, before it is looked up
    (a lookup stops at the first missing folder, before a long name after it)."""
    folder = path.parent
    while not os.path.isdir(folder) and folder != folder.parent:
        folder = folder.parent
    try:
        name_max = os.pathconf(folder, "PC_NAME_MAX")
    except (OSError, ValueError, AttributeError):  # (not POSIX, or not said)
        name_max = 255
    for part in path.parts:
        size = len(os.fsencode(part))
        if size > name_max:
            raise ConfigError(
                f"{where}: a name of {size} bytes, longer than the {name_max} bytes the "
                "file system takes"
            )


def _stat(path: Path, where: str) -> os.stat_result | None:
    """``path``'s status (links followed), or None where nothing is there."""
    try:
        return os.stat(path)
    except (FileNotFoundError, NotADirectoryError):
        return None
    except OSError as exc:
        raise _said(where, exc) from None


def _writable_folder(folder: Path, where: str, make: bool) -> None:
    """``folder`` is a folder this process can write in, or (``make``) one it can make:
    its nearest existing ancestor is a folder it can write in."""
    nearest = folder
    while (st := _stat(nearest, where)) is None and nearest != nearest.parent:
        nearest = nearest.parent
    if st is None:
        raise ConfigError(f"{where}: no folder to write it in")
    if not stat.S_ISDIR(st.st_mode):
        raise ConfigError(f"{where}: {nearest} is {_what(st.st_mode)}, not a folder")
    if nearest != folder and not make:
        raise ConfigError(f"{where}: no such folder {folder}")
    try:  # (a folder's mode bits do not say what root, ACLs or a read-only mount allow)
        with tempfile.TemporaryFile(dir=nearest):
            pass
    except OSError as exc:
        raise ConfigError(f"{where}: cannot write in {nearest}: {exc.strerror or exc}") from None


def _same_file(st: os.stat_result, inputs: Iterable[Path | None]) -> Path | None:
    for path in inputs:
        if path is None:
            continue
        try:
            other = os.stat(path)
        except (OSError, ValueError):
            continue  # (an input that is not there is said by its own check)
        if (other.st_dev, other.st_ino) == (st.st_dev, st.st_ino):
            return path
    return None


def _read_regular(path: Path, where: str, size: int) -> bytes:
    """Up to ``size`` bytes of the regular file ``path``, opened non-blocking; refused
    if what is opened is no longer a regular file."""
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_NOCTTY", 0)
    try:
        fd = os.open(path, flags | getattr(os, "O_CLOEXEC", 0))
    except OSError as exc:
        raise _said(where, exc) from None
    with os.fdopen(fd, "rb") as f:
        mode = os.fstat(fd).st_mode
        if not stat.S_ISREG(mode):
            raise ConfigError(f"{where}: {_what(mode)}, not a file")
        return f.read(size)


def output_file(
    path: Path,
    option: str,
    kind: FileKind,
    inputs: Iterable[Path | None] = (),
    *,
    make_folders: bool = False,
) -> Path:
    """``path`` as the file an option writes, or one line saying why not.

    Parameters
    ----------
    path : Path
        What the user named (or the default the command made).
    option : str
        The option, for the line (``--out``).
    kind : FileKind
        What is written: an existing file of another kind is not replaced.
    inputs : iterable of Path or None
        The files the command reads: the output may be none of them.
    make_folders : bool
        The writer makes the folders missing on the way (the recorder does).

    Returns
    -------
    Path
        ``path``.
    """
    where = f"{option} {path}"
    _check_name_lengths(path, where)
    st = _stat(path, where)
    if st is None:
        target = path
        if os.path.islink(path):  # a link to nothing: the file is made where it points
            target = Path(os.path.realpath(path))
            _check_name_lengths(target, where)
        _writable_folder(target.parent, where, make_folders)
        return path
    if stat.S_ISDIR(st.st_mode):
        raise ConfigError(f"{where}: is a folder; give a file name")
    if not stat.S_ISREG(st.st_mode):
        raise ConfigError(f"{where}: {_what(st.st_mode)}, not a file it can write")
    same = _same_file(st, inputs)
    if same is not None:
        raise ConfigError(f"{where}: the same file as {same}, which this command reads")
    data = _read_regular(path, where, MAX_TEXT_FILE_BYTES + 1 if kind.whole else _HEAD)
    if data and not (len(data) <= MAX_TEXT_FILE_BYTES and kind.holds(data)):
        raise ConfigError(
            f"{where}: it holds {_described(data[:_HEAD])}, not {kind.name}, and would be "
            "replaced; remove it, or name another file"
        )
    if not os.access(path, os.W_OK):
        raise ConfigError(f"{where}: no permission to write it")
    _writable_folder(Path(os.path.realpath(path)).parent, where, make=False)
    return path


def output_folder(path: Path, option: str, inputs: Iterable[Path | None] = ()) -> Path:
    """``path`` as the folder an option writes files in (made if missing, with the
    folders on the way), or one line saying why not."""
    where = f"{option} {path}"
    _check_name_lengths(path, where)
    st = _stat(path, where)
    if st is None:
        _writable_folder(path.parent, where, make=True)
        return path
    if not stat.S_ISDIR(st.st_mode):
        said = _what(st.st_mode)
        if _same_file(st, inputs) is not None:
            said = "a file this command reads"
        raise ConfigError(f"{where}: {said}, not a folder (it writes several files)")
    _writable_folder(path, where, make=False)
    return path


def input_file(path: Path, what: str) -> Path:
    """``path`` as a file a command reads (``what``: "log file"), or one line saying
    why not: missing, a folder, a FIFO or device (whose read would wait), a loop of
    links, a name too long."""
    _check_name_lengths(path, str(path))
    st = _stat(path, str(path))
    if st is None:
        raise ConfigError(f"{path}: no such {what}")
    if not stat.S_ISREG(st.st_mode):
        raise ConfigError(f"{path}: {_what(st.st_mode)}, not a {what}")
    return path


def write_output(path: Path, data: bytes, option: str) -> None:
    """Write ``data`` as the whole of ``path`` (checked by :func:`output_file`): into a
    new file beside it, then renamed over it, so a failure midway leaves what was
    there. An existing file keeps its permissions; a link, what it points to."""
    target = Path(os.path.realpath(path))
    temporary = target.parent / f".vsqp-link-{secrets.token_hex(6)}.tmp"
    try:
        fd = os.open(temporary, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())  # on disk before it takes the old file's place
        if os.path.exists(target):
            shutil.copymode(target, temporary)
        os.replace(temporary, target)
    except OSError as exc:
        with contextlib.suppress(OSError):
            os.unlink(temporary)
        raise ConfigError(f"{option} {path}: cannot write: {exc.strerror or exc}") from None


_NOT_IN_NAMES = re.compile(r"[\x00-\x1f\x7f-\x9f/\\\u2028\u2029\u202a-\u202e\u2066-\u2069]")


def file_name_part(text: str, limit: int = 200) -> str:
    """``text`` (a sequence's name) as part of a file name: path separators, control
    characters and bidirectional overrides as ``_``, no leading dot, at most ``limit``
    bytes of UTF-8 (the rest of the name, a stamp and an extension, fits in 255)."""
    name = _NOT_IN_NAMES.sub("_", text).lstrip(".") or "_"
    while len(name.encode("utf-8")) > limit:
        name = name[:-1]
    return name
