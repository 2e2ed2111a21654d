"""A writer owns its output: an exclusive lock beside it, and folders built aside.

:func:`acquire_output_lock` takes an exclusive, non-blocking ``fcntl.flock`` on a sidecar file
``OUTPUT.lock`` (the run file, or the report folder's name + ``.lock``) and holds it until
:meth:`OutputLock.release` (or the process ends: the kernel drops the lock with the descriptor).
A second writer of the same output is refused at once with :class:`OutputLockedError`, naming the
process that holds it.  The lock file is removed on release.

:class:`StagedFolder` builds a folder output (``rpc compare``, ``rpc paper``) in a sibling
temporary folder and puts it in place in :meth:`~StagedFolder.commit`: the old folder is renamed
aside, the new one renamed onto its name, the old one removed.  Until the commit the old folder
is untouched; an interrupted run removes its temporary folder and leaves the old one as it was.
The temporary folders carry their process's pid in their name (``.DIR.<pid>.<random>.tmp``, the
old one renamed aside ``.DIR.<pid>.<random>.old``): a run killed outright (SIGKILL, a crash of
the machine) cannot remove its own, so the next :class:`StagedFolder` of the same ``DIR`` removes
every one whose process is gone (:func:`stale_staging_folders`) and says so; one of a process
still running, or of an earlier version (no pid in its name), is named and left alone.
"""

from __future__ import annotations

import contextlib
import errno
import os
import re
import shutil
import tempfile
from pathlib import Path
from typing import Callable

from plant.errors import ToolkitError

from .errors import PathLike

try:  # pragma: no cover - every POSIX system has it
    import fcntl
except ImportError:  # pragma: no cover
    fcntl = None  # type: ignore[assignment]

__all__ = ["OutputLockedError", "OutputLock", "acquire_output_lock", "lock_path", "StagedFolder",
           "stale_staging_folders"]


class OutputLockedError(ToolkitError, RuntimeError):
    """Another process is writing the same output."""


def lock_path(output: PathLike) -> Path:
    """The sidecar lock file of ``output``: ``run.h5`` -> ``run.h5.lock``, ``dir/`` -> ``dir.lock``."""
    p = Path(os.path.abspath(os.fspath(output)))
    return p.with_name(p.name + ".lock")


class OutputLock:
    """An exclusive lock held on ``output`` (see the module doc)."""

    def __init__(self, output: PathLike) -> None:
        self.output = os.fspath(output)
        self.path = lock_path(output)
        self._fd: int | None = None

    def acquire(self) -> "OutputLock":
        if fcntl is None:  # pragma: no cover - no flock: best effort, no lock
            return self
        for _ in range(10):
            try:
                fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            except FileNotFoundError:
                raise FileNotFoundError(errno.ENOENT, "folder does not exist",
                                        os.fspath(self.path.parent)) from None
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as exc:
                holder = ""
                with contextlib.suppress(OSError, ValueError):
                    pid = os.pread(fd, 32, 0).decode().strip()
                    holder = f" (process {int(pid)})" if pid else ""
                os.close(fd)
                if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                    raise OutputLockedError(
                        f"{self.output}: another rpc command{holder} is writing this output; "
                        f"wait for it to finish (lock {self.path})") from None
                raise
            # the holder before us may have removed the file between our open and our lock
            try:
                same = os.path.samestat(os.fstat(fd), os.stat(self.path))
            except FileNotFoundError:
                same = False
            if same:
                os.ftruncate(fd, 0)
                os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
                self._fd = fd
                return self
            os.close(fd)
        raise OutputLockedError(f"{self.output}: cannot take the lock {self.path}")

    def release(self) -> None:
        fd, self._fd = self._fd, None
        if fd is None:
            return
        with contextlib.suppress(OSError):
            os.unlink(self.path)
        with contextlib.suppress(OSError):
            os.close(fd)

    def __enter__(self) -> "OutputLock":
        return self.acquire() if self._fd is None else self

    def __exit__(self, *exc) -> None:
        self.release()


def acquire_output_lock(output: PathLike) -> OutputLock:
    """Take the lock of ``output`` and release it when the current click command ends (or at
    process exit outside a command).  Raises :class:`OutputLockedError` when it is held."""
    lock = OutputLock(output).acquire()
    try:
        import click

        ctx = click.get_current_context(silent=True)
    except ImportError:  # pragma: no cover
        ctx = None
    if ctx is not None:
        ctx.call_on_close(lock.release)
    else:
        import atexit

        atexit.register(lock.release)
    return lock


def _pid_alive(pid: int) -> bool:
    """Whether process ``pid`` exists (a zombie counts; another user's process counts)."""
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:                  # EPERM: it exists, it is someone else's
        return True
    return True


def stale_staging_folders(final: PathLike) -> tuple[list[Path], list[tuple[Path, str]]]:
    """The staging folders of the folder output ``final`` left beside it by runs that were killed:
    ``(stale, kept)``, ``stale`` those whose process (the pid in the name) no longer runs,
    ``kept`` the others with why they are left alone (a process still running, no pid in the
    name: an earlier version's, or an aside ``.old`` copy that holds the only ``final``)."""
    final = Path(os.path.abspath(os.fspath(final)))
    name = re.escape(final.name)
    with_pid = re.compile(rf"^\.{name}\.(\d+)\.[A-Za-z0-9_]+\.(tmp|old)$")
    without_pid = re.compile(rf"^\.{name}\.[A-Za-z0-9_]+\.(tmp|old)$")
    stale: list[Path] = []
    kept: list[tuple[Path, str]] = []
    try:
        entries = sorted(final.parent.iterdir())
    except OSError:
        return stale, kept
    for p in entries:
        if p.is_symlink() or not p.is_dir():
            continue
        m = with_pid.match(p.name)
        if m is None:
            if without_pid.match(p.name):
                kept.append((p, "no process recorded in its name (an earlier version's)"))
            continue
        pid = int(m.group(1))
        if pid == os.getpid() or _pid_alive(pid):
            kept.append((p, f"its process {pid} is still running"))
        elif m.group(2) == "old" and not (final.exists() or final.is_symlink()):
            kept.append((p, f"it holds the previous {final.name} (the run was killed while putting "
                            f"the new one in place): rename it back to {final.name}"))
        else:
            stale.append(p)
    return stale, kept


class StagedFolder:
    """A folder output built in a sibling temporary folder, put in place by :meth:`commit`.

    ``progress`` (one line per event) is told of the staging folders left by killed runs of the
    same ``final`` that are removed now, and of those left alone (:func:`stale_staging_folders`).
    """

    def __init__(self, final: PathLike, progress: "Callable[[str], None] | None" = None) -> None:
        self.final = Path(os.path.abspath(os.fspath(final)))
        parent = self.final.parent
        try:
            parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise OSError(exc.errno, f"cannot create the folder {os.fspath(parent)!r}: "
                                     f"{exc.strerror or exc}") from None
        if not parent.is_dir():
            raise NotADirectoryError(errno.ENOTDIR, f"{os.fspath(parent)!r} is not a folder")
        say = progress or (lambda m: None)
        stale, kept = stale_staging_folders(self.final)
        self.removed: list[Path] = []
        for p in stale:
            shutil.rmtree(p, ignore_errors=True)
            if not p.exists():
                self.removed.append(p)
                say(f"removed {os.fspath(p)}, the staging folder of a run that was killed")
            else:
                say(f"note: cannot remove {os.fspath(p)}, the staging folder of a run that was killed")
        for p, why in kept:
            say(f"note: {os.fspath(p)} looks like a staging folder of {self.final.name}; left alone: {why}")
        self._prefix = f".{self.final.name}.{os.getpid()}."
        try:
            self.path = Path(tempfile.mkdtemp(prefix=self._prefix, suffix=".tmp", dir=parent))
        except OSError as exc:
            raise OSError(exc.errno, f"cannot write in the folder {os.fspath(parent)!r}: "
                                     f"{exc.strerror or exc}") from None
        os.chmod(self.path, 0o777 & ~_umask())
        self._done = False

    def commit(self) -> Path:
        """Put the built folder in place of ``final`` (the old one, if any, is removed)."""
        old = None
        if self.final.exists() or self.final.is_symlink():
            old = Path(tempfile.mkdtemp(prefix=self._prefix, suffix=".old", dir=self.final.parent))
            os.rmdir(old)
            os.rename(self.final, old)
        try:
            os.rename(self.path, self.final)
        except BaseException:
            if old is not None:
                os.rename(old, self.final)
            raise
        self._done = True
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
        return self.final

    def discard(self) -> None:
        if not self._done:
            shutil.rmtree(self.path, ignore_errors=True)

    def __enter__(self) -> "StagedFolder":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.discard()


def _umask() -> int:
    m = os.umask(0)
    os.umask(m)
    return m
