"""Atomic file writes: a reader never sees a half-written file, a crash never loses the old one.
Output directories are made before any work, and removed again if the command fails while they
are still empty (:func:`removing_empty_outputs`)."""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path

from .errors import ConfigError


def _umask() -> int:
    """The process umask: read from /proc where it is there (setting it to read it would leave
    other threads a moment with umask 0)."""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _tmp_for(path: Path):
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    # mkstemp creates 0600; the renamed file gets the mode an open() would give it
    os.chmod(tmp, 0o666 & ~_umask())
    return fd, Path(tmp)


_CREATED: list[Path] = []   # directories output_dir/output_file created, outermost first


def _make_dir(path: Path, label: str) -> Path:
    if path.exists() and not path.is_dir():
        raise ConfigError(f"{label}: {path} exists and is not a directory")
    new, p = [], path
    while not p.exists() and p != p.parent:
        new.append(p)
        p = p.parent
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"{label}: cannot create the directory {path} ({exc.strerror or exc})") from None
    _CREATED.extend(reversed(new))
    if not os.access(path, os.W_OK | os.X_OK):
        raise ConfigError(f"{label}: directory {path} is not writable")
    return path


def output_dir(path: Path | str, option: str = "--out") -> Path:
    """Create the output directory ``path`` (and its parents) before any work is done; a
    ConfigError (exit status 2) names the option if it is a file, lies under a file or cannot
    be created."""
    return _make_dir(Path(path), option)


@contextlib.contextmanager
def removing_empty_outputs():
    """Around a command: if it raises (an error or an interrupt), the directories that
    :func:`output_dir` and :func:`output_file` created inside and that are still empty are
    removed again (deepest first), so that a failed command leaves no empty ``--out`` behind."""
    start = len(_CREATED)
    try:
        yield
    except BaseException:
        for d in reversed(_CREATED[start:]):
            with contextlib.suppress(OSError):   # not empty (or gone): leave it
                d.rmdir()
        raise
    finally:
        del _CREATED[start:]


def output_file(path: Path | str, option: str = "--out") -> Path:
    """Check that the file ``path`` can be written (its directory is created) before any work is
    done; ConfigError (exit status 2) otherwise."""
    path = Path(path)
    if path.is_dir():
        raise ConfigError(f"{option}: {path} is a directory (give a file name)")
    _make_dir(path.parent, option)
    return path


def atomic_write_bytes(path: Path | str, data: bytes) -> Path:
    """Write ``data`` to ``path`` through a temporary file and an atomic rename."""
    path = Path(path)
    fd, tmp = _tmp_for(path)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def atomic_write_text(path: Path | str, text: str) -> Path:
    """Text version of :func:`atomic_write_bytes` (UTF-8)."""
    return atomic_write_bytes(path, text.encode())


def atomic_path(path: Path | str, writer) -> Path:
    """Call ``writer(tmp_path)`` to create a file, then rename it onto ``path`` atomically."""
    path = Path(path)
    fd, tmp = _tmp_for(path)
    os.close(fd)
    try:
        writer(tmp)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path
