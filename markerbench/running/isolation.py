"""Detector code runs in supervised worker processes, so a misbehaving detector fails only its row.

markerbench runs other people's detector code. A detector can hang, leak memory, raise a
``BaseException`` (a Rust extension's panic is ``pyo3_runtime.PanicException``), call
``sys.exit`` or ``os._exit``, or crash in native code. In-process, each of those stops the
whole run (or never lets it finish). Here every detector gets its own worker process,
started from a ``forkserver`` that has imported markerbench once; the supervisor (this
process) sends it calls, one at a time, each with a time budget, and watches its memory.
Whatever goes wrong becomes a :class:`WorkerFailure` with a one-line reason and the
worker's traceback, which the runner turns into that detector's failed row.

Process model
    ``forkserver``, not ``fork`` or ``spawn``: a forked copy of this process would inherit
    its threads (OpenCV and ONNX Runtime pools of detectors already built here) and their
    locks, which is unsafe; ``spawn`` starts a fresh interpreter per worker and imports
    markerbench, numpy, OpenCV and matplotlib again: 2.4-4.2 s per worker on the two-core
    development machine, against 0.01-0.02 s for a fork from the server (started once,
    ~2 s) and 0.2-0.5 s to build a detector there. The worker takes this process's
    environment, working folder and ``sys.path`` when it starts, runs in a process group
    of its own (a terminal's Ctrl-C reaches only the supervisor, which decides) and is
    killed with its children when the supervisor goes away.

Budgets
    Time: each call has a wall-clock budget (``Isolation.budget``); past it the worker is
    killed. Memory: the supervisor polls the resident set of the worker and its children
    every ``POLL_S`` and kills it past ``memory_limit`` MiB. ``RLIMIT_AS`` is not used: an
    ONNX Runtime worker with 16 threads maps 2.1 GB of address space for 0.36 GB resident,
    and at a 1 GiB address-space limit it could not start its threads, so an address-space
    cap tight enough to matter breaks honest detectors.

The detector travels as (class, resolved options) and is rebuilt in the worker, as a
registry name plus options would be; an instance handed in by the user is pickled
instead. One that can do neither runs in this process, with a warning.
"""

from __future__ import annotations

import atexit
import importlib
import importlib.util
import math
import multiprocessing as mp
import multiprocessing.util  # noqa: F401 - its exit hook (joining children) must be registered before ours
import os
import pickle
import signal
import sys
import tempfile
import time
import traceback
import warnings
import weakref
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping

from markerbench.detector import Detector
from markerbench.errors import DatasetError, DetectorError, UsageError

#: Default cap on a worker's resident memory: ten times the largest worker measured
#: (hsmt4ft-wider-tta with 16 ONNX Runtime threads: 0.36 GB), small enough that a leak is
#: stopped long before the machine swaps.
DEFAULT_MEMORY_LIMIT_MIB = 4096
#: Automatic time budget of one pass: this much for starting and building (model loading,
#: first-call compilation on a loaded machine) ...
AUTO_BASE_S = 120.0
#: ... plus this much per patch sample (50 samples/s: 15x below the slowest shipped patch
#: detector, sift on synthetic-hard at 740/s with one thread) ...
AUTO_PER_SAMPLE_S = 0.02
#: ... or per frame (whole images, many markers).
AUTO_PER_FRAME_S = 5.0
#: Automatic budget of one contract check (a few dozen small images plus a build).
CHECK_BUDGET_S = 60.0
#: How often the supervisor looks at a busy worker's memory and clock.
POLL_S = 0.05
#: ... while the worker times its detector: a round takes well under a second, and a
#: supervisor waking 20 times a second would take a core from under a multi-threaded
#: detector (and not from a single-threaded one), biasing the paired ratios.
TIMING_POLL_S = 1.0
#: How long a new worker may take to report that it is ready.
START_TIMEOUT_S = 120.0
#: After a polite close, how long a worker may take to exit before it is killed.
CLOSE_WAIT_S = 5.0


class IsolationWarning(UserWarning):
    """A detector that cannot be sent to a worker process runs in this process instead."""


class WorkerFailure(DetectorError):
    """A call into a worker process failed: the detector raised, exited, crashed or ran out of budget.

    ``reason`` is the one line a failed row or check shows, ``traceback_text`` the
    worker's traceback (empty when the worker died without one) and ``kind`` one of
    ``raised``, ``exited``, ``timeout``, ``memory``, ``died``, ``start``.
    """

    def __init__(self, reason: str, traceback_text: str = "", kind: str = "raised") -> None:
        super().__init__(reason)
        self.reason = reason
        self.traceback_text = traceback_text
        self.kind = kind


def describe_exception(exc: BaseException) -> str:
    """The one-line reason for ``exc``: ``Type: message`` for an Exception (as in-process rows always
    had), ``called sys.exit(CODE)`` for SystemExit, ``raised Type: message`` for other BaseExceptions."""
    if isinstance(exc, WorkerFailure):
        return exc.reason
    if isinstance(exc, SystemExit):
        return f"called sys.exit({exc.code!r})"
    text = f"{type(exc).__name__}: {exc}"
    return text if isinstance(exc, Exception) else f"raised {text}"


# ----------------------------------------------------------------------------- policy


@dataclass(frozen=True)
class Isolation:
    """How detector code is run: in supervised worker processes (the default) or in this process.

    ``time_limit``: seconds one pass (or one contract check) of one detector may take;
    None = automatic, ``AUTO_BASE_S`` + ``AUTO_PER_SAMPLE_S`` per patch sample (or
    ``AUTO_PER_FRAME_S`` per frame), ``CHECK_BUDGET_S`` per check. ``memory_limit``: MiB of
    resident memory a worker (with its children) may use; None = no cap. ``enabled`` False
    (``--in-process``): no worker, no budget, for debugging with breakpoints and profilers.
    """

    enabled: bool = True
    time_limit: float | None = None
    memory_limit: int | None = DEFAULT_MEMORY_LIMIT_MIB

    def __post_init__(self) -> None:
        t = self.time_limit
        if t is not None and not (isinstance(t, (int, float)) and math.isfinite(t) and t > 0):
            raise UsageError(f"time limit must be a positive number of seconds, got {t!r}")
        m = self.memory_limit
        if m is not None and not (isinstance(m, int) and not isinstance(m, bool) and m >= 1):
            raise UsageError(f"memory limit must be a positive whole number of MiB, got {m!r}")

    def budget(self, samples: int = 0, frames: int = 0, base: float = AUTO_BASE_S) -> float:
        """Seconds allowed for a call that processes ``samples`` patches or ``frames`` frames."""
        if self.time_limit is not None:
            return float(self.time_limit)
        return base + AUTO_PER_SAMPLE_S * max(0, samples) + AUTO_PER_FRAME_S * max(0, frames)

    def describe(self) -> str:
        """One line for protocol notes."""
        if not self.enabled:
            return "in-process (no time or memory limit)"
        t = (f"{self.time_limit:g} s per pass" if self.time_limit is not None else
             f"automatic ({AUTO_BASE_S:g} s + {AUTO_PER_SAMPLE_S * 1000:g} ms per sample or "
             f"{AUTO_PER_FRAME_S:g} s per frame)")
        m = f"{self.memory_limit} MiB" if self.memory_limit else "none"
        return f"each detector in its own worker process; time limit {t}; memory limit {m}"


IN_PROCESS = Isolation(enabled=False)


def add_isolation_arguments(p: Any) -> None:
    """``--time-limit``, ``--memory-limit`` and ``--in-process`` for a command that runs detectors."""
    from markerbench.commands.argtypes import positive_int  # a leaf module: argparse value types

    p.add_argument("--time-limit", type=_seconds_arg, default=None, metavar="SECONDS",
                   help=f"most seconds one pass of one detector may take before it is stopped and its row failed "
                        f"(default: {AUTO_BASE_S:g} s + {AUTO_PER_SAMPLE_S * 1000:g} ms per sample, "
                        f"{AUTO_PER_FRAME_S:g} s per frame; {CHECK_BUDGET_S:g} s per contract check)")
    p.add_argument("--memory-limit", type=positive_int, default=DEFAULT_MEMORY_LIMIT_MIB, metavar="MIB",
                   help="most resident memory a detector's worker process may use "
                        f"(default {DEFAULT_MEMORY_LIMIT_MIB})")
    p.add_argument("--in-process", action="store_true",
                   help="run detectors in this process (for debugging): no time or memory limit, and a detector "
                        "that hangs, panics or exits stops the command")


def _seconds_arg(text: str) -> float:
    """A positive, finite number of seconds, or an argparse error naming the bad value."""
    import argparse

    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"expected a positive number of seconds, got {text!r}")
    return value


def isolation_from_args(args: Any) -> Isolation:
    """The Isolation the flags of :func:`add_isolation_arguments` ask for."""
    return Isolation(enabled=not getattr(args, "in_process", False), time_limit=getattr(args, "time_limit", None),
                     memory_limit=getattr(args, "memory_limit", DEFAULT_MEMORY_LIMIT_MIB))


# ----------------------------------------------------------------------------- the worker side

_IN_WORKER = False
_CONN: Any = None
_STATE: dict[str, Any] = {}


def in_worker() -> bool:
    """True in a worker process (which never starts workers of its own)."""
    return _IN_WORKER


def worker_state() -> dict[str, Any]:
    """What calls into this worker keep between them (the built detector, timing images)."""
    return _STATE


def report_progress(k: int) -> None:
    """Tell the supervisor that ``k`` more samples are done (advances its progress bar); no-op in-process."""
    if _CONN is not None:
        _CONN.send(("progress", int(k)))


def _set_parent_death_signal() -> None:
    """Linux: be killed when the parent (the forkserver, which exits with the supervisor) dies."""
    if not sys.platform.startswith("linux"):
        return
    try:
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except Exception:  # best effort: the worker also exits when its pipe closes
        pass


def _exception_info(exc: BaseException, prefix: str = "") -> dict[str, Any]:
    kind = "exited" if isinstance(exc, SystemExit) else "transport" if isinstance(exc, _Untransportable) else "raised"
    return {"reason": prefix + describe_exception(exc), "traceback": traceback.format_exc(), "kind": kind,
            "dataset_error": isinstance(exc, DatasetError), "message": str(exc)}


def _worker_main(conn: Any) -> None:
    """The worker process: serve ``(fn, args, kwargs)`` calls until told to stop or the pipe closes."""
    global _IN_WORKER, _CONN
    _IN_WORKER, _CONN = True, conn
    try:
        os.setpgrp()  # own process group: a terminal's Ctrl-C goes to the supervisor only
    except (AttributeError, OSError):
        pass
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _set_parent_death_signal()
    conn.send(("ready", os.getpid()))
    while True:
        try:
            data = conn.recv_bytes()
        except (EOFError, OSError):
            break
        try:
            msg = pickle.loads(data)
        except BaseException as exc:  # e.g. a class this process cannot import
            conn.send(("raised", {**_exception_info(exc, "could not receive the call: "), "kind": "transport"}))
            continue
        if msg is None:
            break
        fn, args, kwargs = msg
        try:
            reply: tuple[str, Any] = ("ok", fn(*args, **kwargs))
        except BaseException as exc:  # SystemExit and panics included: the supervisor decides
            reply = ("raised", _exception_info(exc))
        try:
            conn.send(reply)
        except BaseException as exc:  # e.g. a result that does not pickle
            conn.send(("raised", _exception_info(exc, "could not send the result back: ")))


def _prepare(env: Mapping[str, str]) -> None:
    """First call into a new worker: the supervisor's environment as it is now (the forkserver's is older)."""
    for key in set(os.environ) - set(env):
        del os.environ[key]
    os.environ.update(env)


def _build_detector(spec: "DetectorSpec", threads: int | None) -> None:
    """Build the detector this worker serves, with the run's thread budget (OpenCV's too)."""
    det = spec.build()
    det.set_threads(threads)
    if threads is not None:
        import cv2

        cv2.setNumThreads(int(threads))
    _STATE.clear()
    _STATE["det"] = det


def worker_detector() -> Detector:
    """The detector this worker was built for (in a worker task)."""
    return _STATE["det"]


# ----------------------------------------------------------------------------- the supervisor side


def _context() -> Any:
    """forkserver (see the module docstring), with markerbench imported in the server; spawn where
    there is no forkserver (Windows)."""
    if "forkserver" not in mp.get_all_start_methods():
        return mp.get_context("spawn")
    ctx = mp.get_context("forkserver")
    from multiprocessing import forkserver

    server = getattr(forkserver, "_forkserver", None)
    if server is not None and getattr(server, "_forkserver_pid", None) is None:
        # Instead of the default ["__main__"] (no user script re-run); the guard ties the server to this process.
        ctx.set_forkserver_preload(["markerbench", "markerbench.running.forkserver_guard"])
    return ctx


def _start_without_main(proc: Any) -> None:
    """Start ``proc`` without multiprocessing's re-run of the caller's ``__main__`` in the child.

    multiprocessing imports the parent's main script in every child (so that objects
    defined there unpickle). For markerbench that would re-run the script of anyone who
    calls ``markerbench.run`` without an ``if __name__ == "__main__":`` guard (or fail for
    ``python -c`` and stdin), so the main entries are left out of the child's preparation
    data; detectors whose class lives in ``__main__`` run in-process instead (DetectorSpec.of).
    """
    from multiprocessing import spawn

    original = spawn.get_preparation_data

    def without_main(name: str) -> dict[str, Any]:
        data = original(name)
        data.pop("init_main_from_path", None)
        data.pop("init_main_from_name", None)
        return data

    spawn.get_preparation_data = without_main
    try:
        proc.start()
    finally:
        spawn.get_preparation_data = original


_PAGE = os.sysconf("SC_PAGE_SIZE") if hasattr(os, "sysconf") else 4096


def _children(pid: int) -> list[int]:
    out: list[int] = []
    try:
        for tid in os.listdir(f"/proc/{pid}/task"):
            with open(f"/proc/{pid}/task/{tid}/children") as fh:
                out += [int(c) for c in fh.read().split()]
    except OSError:
        pass
    return out


def tree_rss(pid: int) -> int | None:
    """Resident bytes of process ``pid`` and its descendants (None where this cannot be measured)."""
    if os.path.exists(f"/proc/{pid}/statm"):
        total, todo, seen = 0, [pid], set()
        while todo:
            p = todo.pop()
            if p in seen:
                continue
            seen.add(p)
            try:
                with open(f"/proc/{p}/statm") as fh:
                    total += int(fh.read().split()[1]) * _PAGE
            except (OSError, ValueError, IndexError):
                continue
            todo += _children(p)
        return total
    try:
        import psutil
    except ImportError:
        return None
    try:
        proc = psutil.Process(pid)
        return proc.memory_info().rss + sum(c.memory_info().rss for c in proc.children(recursive=True))
    except psutil.Error:
        return None


def _seconds(s: float) -> str:
    return f"{s:.0f} s" if s >= 10 else f"{s:.3g} s"


def _death(exitcode: int | None) -> str:
    if exitcode is None:
        return "worker died"
    if exitcode < 0:
        try:
            name = signal.Signals(-exitcode).name
        except ValueError:
            name = "unknown signal"
        hint = " (killed from outside, e.g. by the system when memory ran out)" if -exitcode == signal.SIGKILL else ""
        return f"worker died with signal {-exitcode} ({name}){hint}"
    return f"worker exited with code {exitcode} (os._exit, or a crash in native code)"


_LIVE: "weakref.WeakSet[Worker]" = weakref.WeakSet()


@atexit.register
def _kill_live_workers() -> None:  # before multiprocessing joins its children at exit
    for w in list(_LIVE):
        w.kill()


class Worker:
    """One worker process and the pipe to it; :meth:`call` runs a function there under the budgets."""

    def __init__(self, isolation: Isolation, label: str) -> None:
        self.isolation = isolation
        self.label = label
        ctx = _context()
        self.conn, child = ctx.Pipe(duplex=True)
        self.proc = ctx.Process(target=_worker_main, args=(child,), name=f"markerbench-worker[{label}]")
        try:
            _start_without_main(self.proc)
        except Exception as exc:  # e.g. inside a daemonic process, which may not have children
            raise WorkerFailure(f"could not start a worker process: {type(exc).__name__}: {exc}",
                                kind="start") from None
        finally:
            child.close()
        _LIVE.add(self)
        try:
            self._wait_ready()
            self.call(_prepare, dict(os.environ), budget=START_TIMEOUT_S, what="start")
        except BaseException:
            self.kill()
            raise

    @property
    def pid(self) -> int | None:
        return self.proc.pid

    @property
    def alive(self) -> bool:
        return self.proc.is_alive()

    def _wait_ready(self) -> None:
        deadline = time.monotonic() + START_TIMEOUT_S
        while time.monotonic() < deadline:
            if self.conn.poll(POLL_S):
                try:
                    msg = self.conn.recv()
                except (EOFError, OSError):
                    break
                if msg[0] == "ready":
                    return
            elif not self.proc.is_alive():
                break
        self.kill()
        why = _death(self.proc.exitcode) if self.proc.exitcode is not None else f"not ready after {START_TIMEOUT_S:g} s"
        raise WorkerFailure(f"could not start a worker process: {why}", kind="start")

    def call(self, fn: Callable[..., Any], *args: Any, budget: float, what: str,
             progress: Callable[[int], Any] | None = None, poll_s: float = POLL_S, **kwargs: Any) -> Any:
        """``fn(*args, **kwargs)`` in the worker; its result, or WorkerFailure (the worker is then dead).

        ``fn`` must be a module-level function (it travels by reference). The budgets are
        checked every ``poll_s`` (a reply is taken as soon as it comes). Ctrl-C here kills
        the worker and propagates.
        """
        try:
            self.conn.send((fn, args, kwargs))  # pickled before anything is written: a failure leaves the pipe clean
        except (OSError, EOFError):
            self.kill()
            raise WorkerFailure(f"{_death(self.proc.exitcode)} before the {what}", kind="died") from None
        except Exception as exc:
            raise WorkerFailure(f"could not send the {what} to the worker: {type(exc).__name__}: {exc}",
                                kind="transport") from None
        deadline = time.monotonic() + budget
        limit = self.isolation.memory_limit
        try:
            while True:
                if self.conn.poll(poll_s):
                    try:
                        kind, value = self.conn.recv()
                    except (EOFError, OSError):
                        self.proc.join(1.0)
                        self.kill()
                        raise WorkerFailure(f"{_death(self.proc.exitcode)} during the {what}", kind="died") from None
                    if kind == "progress":
                        if progress is not None:
                            progress(value)
                        continue
                    if kind == "ok":
                        return value
                    if value["kind"] == "transport":  # nothing ran: the worker is as it was
                        raise WorkerFailure(value["reason"], value["traceback"], "transport")
                    self.kill()  # after a raise the detector's state is unknown: never reuse the worker
                    if value.get("dataset_error"):
                        raise DatasetError(value["message"])
                    raise WorkerFailure(value["reason"], value["traceback"], value["kind"])
                if not self.proc.is_alive():
                    self.kill()
                    raise WorkerFailure(f"{_death(self.proc.exitcode)} during the {what}", kind="died")
                if time.monotonic() > deadline:
                    self.kill()
                    raise WorkerFailure(f"timed out after {_seconds(budget)} during the {what} "
                                        f"(--time-limit)", kind="timeout")
                if limit:
                    rss = tree_rss(self.proc.pid)
                    if rss is not None and rss > limit * 2**20:
                        self.kill()
                        raise WorkerFailure(f"exceeded the memory limit of {limit} MiB during the {what} "
                                            f"({rss / 2**20:.0f} MiB resident; --memory-limit)", kind="memory")
        except BaseException:  # Ctrl-C, or anything else here: no worker is left running on its own
            if self.proc.is_alive():
                self.kill()
            raise

    def close(self) -> None:
        """Ask the worker to exit; kill it if it does not."""
        if self.proc.is_alive():
            try:
                self.conn.send(None)
            except (OSError, EOFError):
                pass
            self.proc.join(CLOSE_WAIT_S)
        self.kill()

    def kill(self) -> None:
        """Kill the worker and its process group now (idempotent)."""
        if self.proc.pid is not None and self.proc.is_alive():
            try:
                if os.name == "posix" and os.getpgid(self.proc.pid) == self.proc.pid:
                    os.killpg(self.proc.pid, signal.SIGKILL)
                else:
                    self.proc.kill()
            except (ProcessLookupError, PermissionError, OSError):
                pass
            self.proc.join(CLOSE_WAIT_S)
        try:
            self.conn.close()
        except OSError:
            pass
        _LIVE.discard(self)


# ----------------------------------------------------------------------------- how a detector travels


def _importable(cls: type) -> bool:
    """Whether a worker can import ``cls`` by name: not one defined in the caller's ``__main__``
    (a script or a notebook), which workers do not import (see :func:`_start_without_main`)."""
    return cls.__module__ != "__main__"


#: Attributes markerbench sets on an instance after building it (tuned variants), rebuilt with it.
_VARIANT_ATTRS = ("variant", "tuned_options")


class _Untransportable(Exception):
    """The worker cannot make the detector it was sent (its class does not resolve there)."""


def _registered_class(plugin_module: str, name: str, module: str, qualname: str) -> type:
    """In a worker: the class a plugin registers as ``name`` (classes made at registration time, such
    as one per model file, exist only there), found through that plugin's hook alone rather than
    by loading every plugin; the whole registry is the fallback."""
    classes: list[Any] = []
    try:
        classes = list(importlib.import_module(plugin_module).register_detectors() or [])
    except Exception:
        pass
    if not any(getattr(c, "name", None) == name for c in classes):
        from markerbench.plugins import get_registry

        entry = get_registry().detectors.get(name)
        classes = [entry.cls] if entry is not None else []
    for c in classes:
        if getattr(c, "name", None) == name and c.__module__ == module and c.__qualname__ == qualname:
            return c
    raise _Untransportable(f"no class {module}.{qualname} is registered as {name!r} in a worker process")


@dataclass(frozen=True)
class DetectorSpec:
    """How a detector is rebuilt in a worker: its class (by name, or through the plugin that
    registers it) and resolved options, or a pickled instance."""

    cls: type | None = None
    options: Mapping[str, Any] = field(default_factory=dict)
    attrs: Mapping[str, Any] = field(default_factory=dict)
    blob: bytes | None = None
    #: (plugin module, detector name, class module, class qualname) for a class that does not
    #: pickle by name (made by a function at registration time).
    registered: tuple[str, str, str, str] | None = None

    def build(self) -> Detector:
        try:
            if self.blob is not None:
                return pickle.loads(self.blob)
            cls = self.cls if self.registered is None else _registered_class(*self.registered)
        except _Untransportable:
            raise
        except Exception as exc:  # a class or module this process cannot import
            raise _Untransportable(f"{type(exc).__name__}: {exc}") from exc
        assert cls is not None
        det = cls(**dict(self.options))
        for k, v in self.attrs.items():
            setattr(det, k, v)
        return det

    @classmethod
    def of(cls, det: Detector | type, pickled: bool = False) -> "DetectorSpec | str":
        """The spec for ``det`` (an instance, or a class built with its defaults), or why it cannot travel.

        ``pickled``: send the instance itself (one the user built and handed in, whose state
        may be more than its options); otherwise the class and ``det.config``.
        """
        klass = det if isinstance(det, type) else type(det)
        name = getattr(det, "name", "") or klass.__name__
        if not _importable(klass):
            return (f"{name}: its class {klass.__qualname__} is defined in __main__, which worker processes do not "
                    "import (define it in a module to run it isolated)")
        options = {} if isinstance(det, type) else dict(det.config)
        attrs = {} if isinstance(det, type) else {k: getattr(det, k) for k in _VARIANT_ATTRS if k in vars(det)}
        try:
            if pickled and not isinstance(det, type):
                spec = DetectorSpec(blob=pickle.dumps(det))
            else:
                spec = DetectorSpec(klass, options, attrs)
            pickle.dumps(spec)  # a class must resolve by name: a local class does not
        except Exception as exc:
            registered = _registration(klass, name)
            if registered is None:
                return f"{name} cannot be sent to a worker process ({type(exc).__name__}: {exc})"
            spec = DetectorSpec(None, options, attrs, registered=registered)
        return spec


def _registration(klass: type, name: str) -> tuple[str, str, str, str] | None:
    """How a worker finds ``klass`` through the installed plugin that registers it, or None."""
    from markerbench.plugins import get_registry

    entry = get_registry().detectors.get(name)
    if entry is None or entry.cls is not klass:
        return None
    try:
        if importlib.util.find_spec(entry.plugin.module) is None:  # e.g. a plugin object, not a module
            return None
    except (ImportError, ValueError):
        return None
    return (entry.plugin.module, name, klass.__module__, klass.__qualname__)


def _shippable(obj: Any) -> str | None:
    """None if ``obj`` pickles (datasets travel to workers with each pass), else why not."""
    try:
        pickle.dumps(obj)
    except Exception as exc:
        return f"{type(obj).__name__} cannot be sent to a worker process ({type(exc).__name__}: {exc})"
    return None


class WorkerPool:
    """The workers of one run: one per detector, started on first use, kept for its later passes.

    ``pickled``: detector instances the user handed in (sent pickled rather than rebuilt
    from their options). With ``isolation.enabled`` False, or inside a worker, every
    detector runs in this process.
    """

    def __init__(self, isolation: Isolation | None = None, pickled: Iterable[Any] = ()) -> None:
        self.isolation = isolation if isolation is not None else Isolation()
        self._pickled = {id(d) for d in pickled}
        self._workers: dict[int, tuple[Detector, Worker]] = {}
        self._local: dict[int, tuple[Detector, str]] = {}
        self._scratch: tempfile.TemporaryDirectory[str] | None = None
        self._samples: Any = None  # SampleFiles, made on first use

    @property
    def enabled(self) -> bool:
        return self.isolation.enabled and not in_worker()

    def worker(self, det: Detector, threads: int | None, *payload: Any) -> Worker | None:
        """The live worker serving ``det`` (started and built on first use), or None: run it here.

        ``payload``: what the calls will send along (a dataset): if it cannot be pickled the
        detector runs here. Building in the worker can raise WorkerFailure (a failed row).
        """
        if not self.enabled:
            return None
        if id(det) in self._local:
            return None
        held = self._workers.get(id(det))
        if held is not None and held[1].alive:
            return held[1]
        spec = DetectorSpec.of(det, pickled=id(det) in self._pickled)
        why = spec if isinstance(spec, str) else next((w for w in map(_shippable, payload) if w), None)
        if why is not None:
            return self._run_here(det, why)
        try:
            w = Worker(self.isolation, det.name)
        except WorkerFailure as exc:
            return self._run_here(det, f"{det.name}: {exc.reason}")
        self._workers[id(det)] = (det, w)
        try:
            w.call(_build_detector, spec, threads, budget=self.isolation.budget(), what="detector build")
        except WorkerFailure as exc:
            if exc.kind != "transport":
                raise  # the detector's own constructor failed there: its row fails
            self.release(det)  # its class does not import in a worker (e.g. a module only this process has)
            return self._run_here(det, f"{det.name} cannot be rebuilt in a worker process ({exc.reason})")
        return w

    def _run_here(self, det: Detector, why: str) -> None:
        self._local[id(det)] = (det, why)
        warnings.warn(f"{why}; it runs in this process, without the time and memory limits", IsolationWarning,
                      stacklevel=3)
        return None

    def where(self, det: Detector) -> str:
        """Where ``det``'s passes ran, for the row's ``accuracy_where``."""
        if id(det) in self._workers:
            return "in a worker process"
        if id(det) in self._local:
            return "in-process (could not be sent to a worker process)"
        return "in-process"

    def release(self, det: Detector) -> None:
        """Close ``det``'s worker (its work is done, or it failed and must not be reused)."""
        held = self._workers.pop(id(det), None)
        if held is not None:
            held[1].close()

    def scratch_file(self, det: Detector, name: str) -> Path:
        """A path for a cache ``name`` of ``det`` that no run folder keeps (the folder goes on close)."""
        return self._scratch_dir() / f"{id(det):x}-{name}"

    def samples_file(self, dataset: Any, split: str, n: int, chunk_size: int | None) -> Path | None:
        """The split generated once for every worker of this run (sample_files.py), or None."""
        if self._samples is None:
            from markerbench.running.sample_files import SampleFiles

            self._samples = SampleFiles(self._scratch_dir())
        return self._samples.get(dataset, split, n, chunk_size)

    def _scratch_dir(self) -> Path:
        if self._scratch is None:
            self._scratch = tempfile.TemporaryDirectory(prefix="markerbench-workers-")
        return Path(self._scratch.name)

    def close(self) -> None:
        for det, w in list(self._workers.values()):
            w.close()
        self._workers.clear()
        if self._scratch is not None:
            self._scratch.cleanup()
            self._scratch = None
        self._samples = None

    def __enter__(self) -> "WorkerPool":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


def remove_temporaries(path: Path) -> None:
    """Delete the temporary files a killed worker left beside the cache ``path`` (``.NAME.*.tmp``)."""
    for tmp in Path(path).parent.glob(f".{Path(path).name}.*tmp"):
        tmp.unlink(missing_ok=True)
