"""Files written whole or not at all.

Every result and export (RESULT.yaml, model files, URDF, DH, joint origins, compliance,
the replay's samples and report) is written through :func:`atomic_file`: into a
temporary file in the same folder, flushed and ``fsync``'d, then renamed over the
target (``os.replace``, atomic on POSIX within one file system) and the folder entry
``fsync``'d. A crash or a kill during the write leaves the previous file (or none)
under the target's name, never half of the new one; a failure removes the temporary.
A SIGKILL may leave a temporary behind (``.<name>.<random>.tmp``, beside the target):
it is never read as the target.

A failure raises :class:`OSError` with the *target's* path as ``filename``, so the CLI
names the file it could not write (exit 2).
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

__all__ = ["atomic_file", "write_atomic"]


def atomic_file(path: str | os.PathLike[str], mode: str = "w", *,
                encoding: str = "utf-8") -> contextlib.AbstractContextManager[IO[Any]]:
    """A context manager giving a file (text ``"w"`` or binary ``"wb"``) whose content
    replaces ``path`` when the block ends without an exception, and is discarded
    otherwise."""
    if mode not in ("w", "wb"):
        raise ValueError(f"atomic_file mode must be 'w' or 'wb', got {mode!r}")
    return _atomic(Path(path), mode, encoding)


@contextlib.contextmanager
def _atomic(path: Path, mode: str, encoding: str) -> Iterator[IO[Any]]:
    folder = path.parent
    try:
        fd, tmp_name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=folder)
    except OSError as exc:
        raise _naming(exc, path) from exc
    tmp = Path(tmp_name)
    try:
        stream: IO[Any] = (open(fd, "wb") if mode == "wb"
                           else open(fd, "w", encoding=encoding, newline="\n"))
        with stream:
            yield stream
            stream.flush()
            os.fsync(stream.fileno())
        _keep_mode(path, tmp)
        os.replace(tmp, path)
    except BaseException as exc:
        with contextlib.suppress(OSError):
            tmp.unlink()
        if isinstance(exc, OSError):
            raise _naming(exc, path) from exc
        raise
    fsync_folder(folder)


def write_atomic(path: str | os.PathLike[str], data: str | bytes, *,
                 encoding: str = "utf-8") -> None:
    """Replace ``path`` with ``data`` (text or bytes), whole or not at all."""
    if isinstance(data, bytes):
        with atomic_file(path, "wb") as binary:
            binary.write(data)
    else:
        with atomic_file(path, "w", encoding=encoding) as text:
            text.write(data)


def _keep_mode(path: Path, tmp: Path) -> None:
    """The new file gets the permissions a plain write would give it: the old file's,
    else the umask's (mkstemp makes it 0600)."""
    try:
        mode = path.stat().st_mode & 0o7777
    except OSError:
        umask = os.umask(0)
        os.umask(umask)
        mode = 0o666 & ~umask
    os.chmod(tmp, mode)


def fsync_folder(folder: Path) -> None:
    """Make the rename durable (best effort: some file systems cannot fsync a folder)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _naming(exc: OSError, path: Path) -> OSError:
    """``exc`` again, naming the target instead of the temporary."""
    if exc.errno is None:
        return OSError(f"{path}: {exc}")
    return OSError(exc.errno, exc.strerror or str(exc), str(path))
