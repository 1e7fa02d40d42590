"""Atomic writes: never leave a half-written checkpoint, result or sequence file behind."""

from __future__ import annotations

import contextlib
import errno
import os
import re
import stat
import tempfile
from collections.abc import Iterator
from pathlib import Path

from siamevent.errors import SiamEventError


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it over ``path`` only on success.

    An existing device or FIFO (``--out /dev/null``, ``/dev/stdout`` into a pipe) is yielded
    itself and written in place: renaming over it would replace the device node with a file.
    """
    path = Path(path)
    if is_stream_target(path):
        with _full_disk_names(path, path):
            yield path
        return
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp" + path.suffix, dir=path.parent)
    except OSError as exc:
        # The temporary's random name means nothing to the user: name the output they asked for.
        raise OSError(exc.errno, exc.strerror, str(path)) from exc
    os.close(fd)
    tmp_path = Path(tmp)
    give_plain_permissions(tmp_path)
    try:
        with _full_disk_names(path, tmp_path):
            yield tmp_path
        os.replace(tmp_path, path)
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


def give_plain_permissions(path: Path) -> None:
    """Give a ``mkstemp`` / ``mkdtemp`` result the permissions a plain ``open()`` / ``mkdir()`` would.

    Both make owner-only entries; an output renamed into place from one would stay unreadable to
    the other users of a shared machine.
    """
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(path, (0o777 if path.is_dir() else 0o666) & ~umask)


@contextlib.contextmanager
def _full_disk_names(path: Path, written: Path) -> Iterator[None]:
    # A full disk raises ENOSPC with no file name (or the temporary's): name the output instead.
    try:
        yield
    except OSError as exc:
        if exc.errno not in (errno.ENOSPC, errno.EDQUOT, errno.EFBIG) or exc.filename not in (None, str(written)):
            raise
        raise OutputPathError(
            f"{path}: {(exc.strerror or str(exc)).lower()} while writing it; what was there is left as it was"
        ) from exc


def is_stream_target(path: str | os.PathLike) -> bool:
    """Whether ``path`` (through symlinks) is a character device or a FIFO, not a file to replace."""
    try:
        mode = os.stat(path).st_mode
    except OSError:
        return False
    return stat.S_ISCHR(mode) or stat.S_ISFIFO(mode)


#: the names :func:`atomic_path` gives its temporaries: ``.NAME.XXXXXXXX.tmp[.SUFFIX]``
_TEMPORARY_NAME = re.compile(r"^\..+\.[A-Za-z0-9_]{8}\.tmp(\.[^.]+)?$")


def remove_stale_temporaries(folder: str | os.PathLike) -> list[Path]:
    """Delete the temporaries :func:`atomic_path` left in ``folder`` when a run was killed.

    Call it only while holding the folder's lock: a live writer's temporary looks the same.
    Returns what was removed.
    """
    removed = []
    for entry in Path(folder).iterdir():
        if entry.is_file() and not entry.is_symlink() and _TEMPORARY_NAME.match(entry.name):
            entry.unlink(missing_ok=True)
            removed.append(entry)
    return removed


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(text)


class OutputPathError(SiamEventError):
    """An output path cannot be written: checked before the work, not after it."""


def check_output_file(path: str | os.PathLike, flag: str, inputs=()) -> Path:
    """Fail now, naming ``flag``, if a file cannot be written at ``path`` (its folder is created),
    or if it is one of the ``inputs`` the command reads (through links too)."""
    path = Path(path)
    if path.is_dir():
        raise OutputPathError(f"{flag} {path}: is a directory; give a file name")
    for source in inputs if path.exists() and not is_stream_target(path) else ():
        if Path(source).exists() and os.path.samefile(path, source):
            raise OutputPathError(
                f"{flag} {path}: is the input {source}, which writing would destroy; choose another path"
            )
    check_output_folder(path.parent if str(path.parent) else Path("."), flag, path)
    if path.exists() and not os.access(path, os.W_OK):
        raise OutputPathError(f"{flag} {path}: the file exists and is not writable; choose another path")
    return path


def missing_folders(path: str | os.PathLike) -> list[Path]:
    """The folders from ``path`` upwards that do not exist yet, the deepest first."""
    missing, folder = [], Path(path)
    while not folder.exists() and not folder.is_symlink():
        missing.append(folder)
        if folder.parent == folder:
            break
        folder = folder.parent
    return missing


def remove_what_was_made(paths: list[Path]) -> None:
    """Undo a set-up that failed: delete these files, then these folders where they are empty.

    ``paths`` names only what the caller created, files before folders, the deepest folder first.
    """
    for path in paths:
        try:
            if path.is_dir() and not path.is_symlink():
                if not any(path.iterdir()):
                    path.rmdir()
            else:
                path.unlink(missing_ok=True)
        except OSError:
            pass  # what cannot be removed stays: the error being raised matters more


@contextlib.contextmanager
def made_folders_removed_on_failure(folders) -> Iterator[None]:
    """Run a block that may create ``folders`` and their parents; if it fails, remove those of
    them that did not exist before it and that it left empty (nothing else: never a user's folder)."""
    made = [missing for folder in folders for missing in missing_folders(folder)]
    try:
        yield
    except BaseException:
        remove_what_was_made(made)
        raise


def check_output_folder(folder: str | os.PathLike, flag: str, shown: str | os.PathLike | None = None) -> Path:
    """Create ``folder`` if needed and check it is a writable directory, naming ``flag``."""
    folder = Path(folder)
    shown = folder if shown is None else shown
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise OutputPathError(f"{flag} {shown}: {folder} exists and is not a directory; choose another path") from None
    except OSError as exc:
        raise OutputPathError(
            f"{flag} {shown}: cannot create {folder} ({(exc.strerror or str(exc)).lower()}); choose another path"
        ) from exc
    if not os.access(folder, os.W_OK | os.X_OK):
        raise OutputPathError(f"{flag} {shown}: {folder} is not writable; choose another path")
    return folder


class LockHeldError(SiamEventError):
    """Another process holds the lock of an output folder."""


@contextlib.contextmanager
def exclusive_lock(lock_path: str | os.PathLike, what: str) -> Iterator[Path]:
    """Hold an exclusive ``flock`` on ``lock_path`` for the block, or fail at once.

    The lock dies with its process (kill -9 included), so a killed run never blocks the
    next one; a lock file it leaves behind is simply locked again. The file is removed on
    exit while still locked; a process that locked the removed file (it opened the path
    just before) sees that the path no longer names its file and tries again.
    """
    import fcntl

    lock_path = Path(lock_path)
    lock_path.parent.mkdir(parents=True, exist_ok=True)
    while True:
        handle = open(lock_path, "a+")
        try:
            fcntl.flock(handle.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            handle.seek(0)
            holder = handle.read().strip() or "another process"
            handle.close()
            raise LockHeldError(
                f"{what}: another siamevent run ({holder}) is writing there now; wait for it to finish "
                "or choose another output path"
            ) from None
        try:
            same_file = os.stat(lock_path).st_ino == os.fstat(handle.fileno()).st_ino
        except FileNotFoundError:
            same_file = False
        if same_file:
            break
        handle.close()
    try:
        handle.seek(0)
        handle.truncate()
        handle.write(f"pid {os.getpid()}\n")
        handle.flush()
        yield lock_path
    finally:
        with contextlib.suppress(OSError):
            os.unlink(lock_path)
        handle.close()
