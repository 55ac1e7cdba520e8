"""Atomic outputs: write under a unique temporary name beside the target, rename it into place when complete.

A reader (or a rerun) sees either the old target or the complete new one, never a partial file.
Temporary names are ``.<target name>.partial-<pid>-<random>``; a writer killed before the rename
leaves one behind, and the next writer of the same target removes those whose process is gone.
Without ``overwrite`` the final step is a no-clobber link, so of two writers racing for one new
target exactly one succeeds. Files are not fsynced: this protects against killed and failing
processes, not against a power cut.
"""

from __future__ import annotations

import contextlib
import errno
import glob
import io
import os
import shutil
import uuid
from pathlib import Path

PARTIAL_MARK = ".partial-"
#: Marks the previous folder of a target while a folder is swapped in by two renames (no renameat2).
REPLACED_MARK = ".replaced-"
_RENAME_NOREPLACE, _RENAME_EXCHANGE = 1, 2
#: errno values that mean "the device is full" (EFBIG: the file-size limit, e.g. ``ulimit -f``).
_FULL = (errno.ENOSPC, errno.EDQUOT, errno.EFBIG)


def partial_path(target, suffix: str = "") -> Path:
    """A fresh temporary name beside ``target``, tagged with this process id (``suffix`` appended)."""
    target = Path(target)
    return target.with_name(f".{target.name}{PARTIAL_MARK}{os.getpid()}-{uuid.uuid4().hex[:8]}{suffix}")


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        with contextlib.suppress(FileNotFoundError):
            path.unlink()


def _dead(name: str, prefix: str) -> bool:
    pid = name[len(prefix):].split("-", 1)[0]
    return not pid.isdigit() or (int(pid) != os.getpid() and not _alive(int(pid)))


def remove_stale_partials(target) -> list[Path]:
    """Delete the temporary files/folders of ``target`` left by writers that no longer run; returns them.

    A previous folder set aside by a writer killed in the middle of a two-rename swap is moved
    back when the target is missing.
    """
    target = Path(target)
    removed = []
    for mark in (REPLACED_MARK, PARTIAL_MARK):
        prefix = f".{target.name}{mark}"
        for p in target.parent.glob(f"{glob.escape(prefix)}*"):
            if not _dead(p.name, prefix):
                continue
            if mark == REPLACED_MARK and not os.path.lexists(target):
                os.rename(p, target)
                continue
            _remove(p)
            removed.append(p)
    return removed


def _rename2(src: Path, dst: Path, flags: int) -> bool:
    """Linux ``renameat2`` (atomic exchange / no-replace rename); False where the system lacks it."""
    import ctypes

    try:
        fn = ctypes.CDLL(None, use_errno=True).renameat2
    except (AttributeError, OSError):
        return False
    at_fdcwd = -100
    if fn(at_fdcwd, os.fsencode(src), at_fdcwd, os.fsencode(dst), flags) == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.ENOSYS, errno.EINVAL):  # an old kernel or a file system without it
        return False
    raise OSError(err, os.strerror(err), str(dst))


def check_target(target, overwrite: bool, error: type[Exception]) -> Path:
    """``target`` as a Path after the overwrite rule: an existing target needs ``overwrite=True``."""
    target = Path(target)
    if not overwrite and os.path.lexists(target):
        raise error(f"{target}: already exists; pass overwrite=True (--overwrite) to replace it")
    return target


def publish(tmp: Path, target: Path, *, overwrite: bool, error: type[Exception]) -> None:
    """Move the complete ``tmp`` (file or folder) onto ``target`` in one rename.

    Without ``overwrite`` a file is hard-linked (fails when ``target`` exists, so one racing
    writer wins) and a folder renamed only when nothing is there yet.
    """
    if overwrite:
        if tmp.is_dir() and target.is_dir() and not target.is_symlink():
            # a non-empty folder cannot be renamed onto: exchange the two atomically, else set the old aside
            if _rename2(tmp, target, _RENAME_EXCHANGE):
                shutil.rmtree(tmp, ignore_errors=True)
                return
            old = target.with_name(f".{target.name}{REPLACED_MARK}{os.getpid()}-{uuid.uuid4().hex[:8]}")
            os.rename(target, old)  # killed right here: the next writer moves the old folder back
            os.rename(tmp, target)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, target)
        return
    if tmp.is_dir():
        try:
            done = _rename2(tmp, target, _RENAME_NOREPLACE)
        except FileExistsError:
            done = None
        if done is None or (not done and os.path.lexists(target)):
            raise error(f"{target}: appeared while writing; not replaced (pass overwrite=True to replace it)")
        if not done:
            os.rename(tmp, target)
        return
    try:
        os.link(tmp, target)
    except FileExistsError:
        raise error(f"{target}: appeared while writing; not replaced (pass overwrite=True to replace it)") from None
    except OSError as exc:
        if exc.errno not in (errno.EPERM, errno.EOPNOTSUPP, errno.EXDEV, errno.EMLINK):
            raise
        if os.path.lexists(target):  # a file system without hard links: check, then rename
            raise error(f"{target}: appeared while writing; not replaced (pass overwrite=True to replace it)") from None
        os.replace(tmp, target)
        return
    os.unlink(tmp)


def storage_error(target, exc: OSError, error: type[Exception]) -> Exception:
    """The typed ``error`` for an OSError raised while writing ``target`` (full disk named as such)."""
    if exc.errno in _FULL:
        return error(f"{target}: no space left on the device ({os.strerror(exc.errno)}); nothing was written")
    return error(f"{target}: cannot write: {exc.strerror or exc}")


class PendingOutput:
    """A target being written under a temporary name (:attr:`tmp`) until :meth:`commit` renames it into place.

    Creating one applies the overwrite rule, checks the folder and removes stale temporaries of
    dead writers of the same target.

    Parameters
    ----------
    target : path-like
        Final file or folder. It must not exist unless ``overwrite``.
    overwrite : bool
        Replace an existing target (atomically).
    error : exception class
        Raised, naming the target, for an existing target.
    storage : exception class, optional
        Raised, naming the target, for storage failures (a full disk, a read-only or missing
        folder); default ``error``. The temporary is removed in every failure.
    suffix : str
        Appended to the temporary name (for libraries that insist on an extension).
    """

    def __init__(self, target, *, overwrite: bool = False, error: type[Exception] = OSError,
                 storage: type[Exception] | None = None, suffix: str = ""):
        self.target = check_target(target, overwrite, error)
        self.overwrite, self.error, self.storage = overwrite, error, storage or error
        if not self.target.parent.is_dir():
            raise self.storage(f"{self.target}: the folder {self.target.parent} does not exist")
        remove_stale_partials(self.target)
        self.tmp = partial_path(self.target, suffix)

    def failed(self, exc: BaseException) -> BaseException:
        """Remove the temporary; the exception to raise for ``exc`` (OSErrors become :attr:`error`)."""
        self.discard()
        if isinstance(exc, OSError) and exc.errno is not None:  # from the system, not one of our messages
            return storage_error(self.target, exc, self.storage)
        return exc

    def commit(self) -> None:
        """Rename the complete temporary onto the target."""
        try:
            publish(self.tmp, self.target, overwrite=self.overwrite, error=self.error)
        except BaseException as exc:
            failure = self.failed(exc)
            if failure is exc:
                raise
            raise failure from exc

    def discard(self) -> None:
        """Remove the temporary (idempotent)."""
        _remove(self.tmp)


@contextlib.contextmanager
def atomic_output(target, *, overwrite: bool = False, error: type[Exception] = OSError,
                  storage: type[Exception] | None = None, suffix: str = ""):
    """Context manager yielding a temporary path to write ``target`` at; renamed into place on success.

    Arguments as :class:`PendingOutput`.
    """
    out = PendingOutput(target, overwrite=overwrite, error=error, storage=storage, suffix=suffix)
    try:
        yield out.tmp
    except BaseException as exc:
        failure = out.failed(exc)
        if failure is exc:
            raise
        raise failure from exc
    out.commit()


class GuardedFile(io.RawIOBase):
    """An unbuffered binary file (e.g. for HDF5's ``fileobj`` driver) that records its first write failure.

    HDF5 cannot close a file after a failed write (a full disk): it retries the flush and the
    process dies (SIGSEGV/SIGBUS). Here the first OSError is kept in :attr:`failure` and later
    writes are dropped, so HDF5 closes normally and the writer can report the error and
    delete the file.
    """

    def __init__(self, path):
        super().__init__()
        self._fh = open(path, "w+b", buffering=0)
        self.failure: OSError | None = None

    def readable(self):
        return True

    def writable(self):
        return True

    def seekable(self):
        return True

    def seek(self, pos, whence=0):
        return self._fh.seek(pos, whence)

    def tell(self):
        return self._fh.tell()

    def readinto(self, buffer):
        return self._fh.readinto(buffer)

    def _guard(self, fn, *args):
        if self.failure is None:
            try:
                return fn(*args)
            except OSError as exc:
                self.failure = exc
        return None

    def write(self, data):
        self._guard(self._fh.write, data)
        return len(data)

    def truncate(self, size=None):
        self._guard(self._fh.truncate, size)
        return self._fh.tell() if size is None else size

    def flush(self):
        self._guard(self._fh.flush)

    def close(self):
        if not self.closed:
            super().close()  # flushes first
            self._fh.close()
