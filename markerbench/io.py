"""Atomic writes: a reader never sees a half-written file, nor a run folder that mixes two runs.

Files: :func:`atomic_write_bytes` writes a uniquely named temporary file beside the target
and renames it into place. Folders: :class:`RunFolder` stages a whole run folder beside
its target, swaps it in when complete, and holds a lock file so that two markerbench
processes never write to the same folder. Everything created here honours the umask
(files ``0o666 & ~umask``, folders ``0o777 & ~umask``).
"""

from __future__ import annotations

import contextvars
import ctypes
import errno
import functools
import json
import os
import re
import secrets
import shutil
from pathlib import Path
from typing import Any, BinaryIO, Callable, Iterable, TypeVar

from markerbench.errors import UsageError

#: Files that mark a folder as one markerbench wrote, so that a run may replace it.
RUN_MARKERS = ("results.json", "sweep.json")

_F = TypeVar("_F", bound=Callable[..., Any])


def temp_beside(path: str | os.PathLike[str]) -> tuple[BinaryIO, Path]:
    """A new temporary file in ``path``'s folder, open for writing, and its name.

    The name is random and created exclusively, so concurrent writers never share one; the
    mode is 0o666 before the umask (``tempfile.mkstemp`` would make it 0600 whatever the
    umask), so the renamed file gets the permissions any other new file would.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_CLOEXEC", 0) | getattr(os, "O_BINARY", 0)
    while True:
        tmp = path.with_name(f".{path.name}.{secrets.token_hex(6)}.tmp")
        try:
            fd = os.open(tmp, flags, 0o666)
        except FileExistsError:
            continue
        return os.fdopen(fd, "wb"), tmp


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> Path:
    """Write ``data`` to ``path`` through a temporary file in the same folder and rename."""
    path = Path(path)
    fh, tmp = temp_beside(path)
    try:
        with fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def atomic_write_text(path: str | os.PathLike[str], text: str) -> Path:
    """:func:`atomic_write_bytes` of ``text`` in UTF-8."""
    return atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_json(path: str | os.PathLike[str], obj: Any) -> Path:
    """:func:`atomic_write_text` of ``obj`` as indented JSON (no NaN: a non-finite float is an error)."""
    return atomic_write_text(path, json.dumps(obj, indent=2, sort_keys=False, allow_nan=False, default=_jsonable) + "\n")


def _jsonable(value: Any) -> Any:
    """Turn numpy scalars and arrays into plain JSON values."""
    import numpy as np

    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


# ----------------------------------------------------------------------------- run folders


def resolve_out(out: str | os.PathLike[str]) -> Path:
    """The real path of an output folder, refusing names a run must never replace.

    A run replaces its folder as a whole, so the current folder (``--out ""`` or ``.``),
    a folder above it and a filesystem root are refused. A symbolic link is followed, so
    the folder it points to is replaced and the link is kept.
    """
    text = os.fspath(out)
    if not str(text).strip() or str(text) == ".":
        raise UsageError(f"output folder {str(text)!r} is empty or the current folder: name a folder for the run "
                         "(it is replaced as a whole), e.g. --out reports/latest")
    real = Path(os.path.realpath(Path(text).expanduser()))
    cwd = Path(os.path.realpath(os.getcwd()))
    if real == cwd or real in cwd.parents:
        raise UsageError(f"output folder {text} is the current folder or one above it: name a folder of its own "
                         "(a run replaces its folder as a whole)")
    if real.parent == real:
        raise UsageError(f"output folder {text} is a filesystem root: name a folder of its own")
    return real


def check_replaceable(target: Path) -> None:
    """Refuse a target that exists but is not a folder markerbench wrote (so nothing else is ever replaced)."""
    if not os.path.lexists(target):
        return
    if not target.is_dir():
        raise UsageError(f"output folder {target} is not writable: it exists and is not a folder")
    if os.path.ismount(target):  # a mount point cannot be renamed, so it could never be swapped
        raise UsageError(f"output folder {target} is a mount point: a run replaces its folder as a whole, so name a "
                         f"folder inside it (e.g. {target / 'run'})")
    try:
        names = os.listdir(target)
    except OSError as exc:
        raise UsageError(f"output folder {target} is not writable: {exc.strerror or exc}") from None
    if names and not any(m in names for m in RUN_MARKERS):
        raise UsageError(f"output folder {target} holds files but no results.json, so it is not a markerbench run "
                         "folder; a run replaces its folder as a whole: choose another --out or empty it")


class FolderLock:
    """An exclusive ``fcntl`` lock on ``.NAME.lock`` beside a folder; the lock file holds the owner's pid.

    Taken without waiting: a second process (or a second writer in this process) gets a
    :class:`UsageError` naming the folder and the pid that holds it. The lock goes with the
    process, so a killed run never leaves the folder locked.
    """

    def __init__(self, target: Path) -> None:
        self.target = target
        self.path = target.parent / f".{target.name}.lock"
        self.fd: int | None = None

    def acquire(self) -> None:
        try:
            import fcntl
        except ImportError:  # no fcntl on this platform: runs are still staged and swapped, just not locked
            return
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise UsageError(f"output folder {self.target} is not writable: {exc.strerror or exc}") from None
        while True:
            try:
                fd = os.open(self.path, os.O_RDWR | os.O_CREAT | getattr(os, "O_CLOEXEC", 0), 0o666)
            except OSError as exc:
                raise UsageError(f"output folder {self.target} is not writable: {exc.strerror or exc}") from None
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                pid = _read_pid(fd)
                os.close(fd)
                raise UsageError(f"another markerbench run is writing to {self.target} (pid {pid})") from None
            except OSError:  # a filesystem without locks (some network mounts): go on unlocked
                os.close(fd)
                return
            # The holder before us unlinks the file as it lets go; a lock on that unlinked
            # file guards nothing, so only a lock on the file now at the path counts.
            try:
                current = os.path.samestat(os.fstat(fd), os.stat(self.path))
            except FileNotFoundError:
                current = False
            if current:
                break
            os.close(fd)
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        self.fd = fd

    def release(self) -> None:
        if self.fd is None:
            return
        try:
            if os.path.samestat(os.fstat(self.fd), os.stat(self.path)):
                os.unlink(self.path)  # while still holding it: see acquire
        except OSError:
            pass
        os.close(self.fd)
        self.fd = None


def _read_pid(fd: int) -> str:
    try:
        text = os.pread(fd, 32, 0).decode("ascii", "replace").strip()
    except OSError:
        text = ""
    return text if text.isdigit() else "unknown"


#: Run folders opened inside a call of a function wrapped by :func:`aborts_unfinished_folders`.
_OPEN_FOLDERS: contextvars.ContextVar[list["RunFolder"] | None] = contextvars.ContextVar(
    "markerbench_open_run_folders", default=None)


class RunFolder:
    """A run folder written as a whole: staged beside its target, swapped in by :meth:`commit`.

    ``RunFolder(out)`` takes the lock beside ``out``, removes what killed runs into ``out``
    left behind, and creates a fresh staging folder ``OUT.staging-<pid>-<random>`` (``path``)
    to write into. :meth:`commit` swaps it with ``out`` (one atomic exchange where the
    system has it) and deletes the previous folder, so a reader sees either the previous
    complete folder or the new one, and nothing of the previous one survives unless
    ``carry`` named it: ``carry(out)`` is called under the lock and returns the top-level
    entries of ``out`` to carry over into the staging folder (hard links, so caches cost
    nothing; a file is never changed in place, so the previous folder stays as it was).
    :meth:`abort` (or leaving the ``with`` block without committing) drops the staging
    folder and leaves ``out`` untouched; so does a killed process.
    """

    def __init__(self, out: str | os.PathLike[str], carry: Callable[[Path], Iterable[str]] | None = None) -> None:
        self.target = resolve_out(out)
        self.done = False
        self.path: Path | None = None
        self._lock = FolderLock(self.target)
        self._lock.acquire()
        try:
            self._recover()
            check_replaceable(self.target)
            self.path = self._make_staging()
            if carry is not None and self.target.is_dir():
                for entry in sorted(set(carry(self.target))):
                    if plain_entry(entry) and os.path.lexists(self.target / entry):
                        _link_tree(self.target / entry, self.path / entry)
        except BaseException as exc:
            if self.path is not None:
                shutil.rmtree(self.path, ignore_errors=True)
            self._lock.release()
            self.done = True
            if isinstance(exc, OSError):
                raise UsageError(f"output folder {self.target} is not writable: {exc.strerror or exc}") from None
            raise
        opened = _OPEN_FOLDERS.get()
        if opened is not None:
            opened.append(self)

    def _siblings(self) -> list[Path]:
        pattern = re.compile(re.escape(self.target.name) + r"\.(staging|old)-\d+-[0-9a-f]+")
        try:
            names = os.listdir(self.target.parent)
        except OSError:
            return []
        return [self.target.parent / n for n in names if pattern.fullmatch(n)]

    def _recover(self) -> None:
        """Under the lock no other run writes here: every staging folder of this target is a killed run's."""
        stale = [p for p in self._siblings() if p.is_dir() and not p.is_symlink()]
        old = [p for p in stale if ".old-" in p.name[len(self.target.name):]]
        if old and not os.path.lexists(self.target):
            # Killed between the two renames of a swap without atomic exchange: put the previous folder back.
            back = max(old, key=lambda p: p.stat().st_mtime)
            os.rename(back, self.target)
            stale.remove(back)
        for p in stale:
            shutil.rmtree(p, ignore_errors=True)

    def _sibling(self, kind: str) -> Path:
        while True:
            p = self.target.parent / f"{self.target.name}.{kind}-{os.getpid()}-{secrets.token_hex(4)}"
            if not os.path.lexists(p):
                return p

    def _make_staging(self) -> Path:
        while True:
            p = self._sibling("staging")
            try:
                os.mkdir(p, 0o777)  # the umask applies (tempfile.mkdtemp would make it 0700)
            except FileExistsError:
                continue
            return p

    def commit(self) -> Path:
        """Swap the staging folder into place, delete the previous folder, release the lock; returns ``out``."""
        if self.done or self.path is None:
            raise RuntimeError(f"run folder {self.target}: already committed or aborted")
        previous: Path | None = None
        try:
            if os.path.lexists(self.target):
                if _exchange(self.path, self.target):
                    previous = self.path  # the exchange left the previous folder at the staging name
                else:
                    previous = self._sibling("old")
                    os.rename(self.target, previous)
                    try:
                        os.rename(self.path, self.target)
                    except OSError:
                        os.rename(previous, self.target)  # put the previous folder back
                        previous = None
                        raise
            else:
                os.rename(self.path, self.target)
        except OSError as exc:
            # The finished run is kept where it is (only a later run into the same target removes it).
            self.done = True
            self._lock.release()
            raise UsageError(f"could not move the finished run into {self.target} ({exc.strerror or exc}); it is "
                             f"complete in {self.path}") from None
        try:
            if previous is not None:
                shutil.rmtree(previous, ignore_errors=True)
        finally:
            self.done = True
            self._lock.release()
        return self.target

    def abort(self) -> None:
        """Drop the staging folder and release the lock; ``out`` is left as it was."""
        if self.done:
            return
        self.done = True
        if self.path is not None:
            shutil.rmtree(self.path, ignore_errors=True)
        self._lock.release()

    def __enter__(self) -> "RunFolder":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.abort()  # no-op after commit

    def __repr__(self) -> str:
        state = "done" if self.done else f"staging in {self.path}"
        return f"RunFolder({str(self.target)!r}, {state})"


def aborts_unfinished_folders(fn: _F) -> _F:
    """Wrap ``fn`` so that any :class:`RunFolder` it opened and did not commit is aborted when it returns
    or raises (its staging folder removed, its lock released) - also on KeyboardInterrupt."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        opened: list[RunFolder] = []
        token = _OPEN_FOLDERS.set(opened)
        try:
            return fn(*args, **kwargs)
        finally:
            _OPEN_FOLDERS.reset(token)
            for folder in opened:
                folder.abort()

    return wrapper  # type: ignore[return-value]


def plain_entry(name: str) -> bool:
    """A name of an entry directly inside a folder (no separator, not '.' or '..')."""
    return bool(name) and name not in (".", "..") and "/" not in name and "\\" not in name and "\0" not in name


def _link_tree(src: Path, dst: Path) -> None:
    """Carry ``src`` over to ``dst``: folders recreated, files hard-linked (copied where links fail)."""
    if src.is_symlink():
        os.symlink(os.readlink(src), dst)
    elif src.is_dir():
        os.mkdir(dst, 0o777)
        for name in os.listdir(src):
            _link_tree(src / name, dst / name)
    else:
        try:
            os.link(src, dst)
        except OSError:
            shutil.copy2(src, dst)


_RENAME_EXCHANGE = 2
_AT_FDCWD = -100


def _exchange(a: Path, b: Path) -> bool:
    """Atomically swap two paths (Linux ``renameat2(RENAME_EXCHANGE)``); False where unsupported."""
    try:
        fn = ctypes.CDLL(None, use_errno=True).renameat2
    except (OSError, AttributeError):
        return False
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    fn.restype = ctypes.c_int
    if fn(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE) == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.ENOSYS, errno.EINVAL, errno.ENOTSUP, errno.EOPNOTSUPP, errno.EPERM):
        return False
    raise OSError(err, os.strerror(err), str(b))
