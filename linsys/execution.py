"""Where sweeps and Monte Carlo run: in-process, on a local Dask cluster, or on any scheduler.

Every sweep of the project maps a module-level function over a list of task
arguments through :class:`Runner`, which hides where the work happens:

* ``Runner()`` runs the tasks in this process, one after another (no Dask);
* ``Runner(workers=N)`` starts a ``dask.distributed.LocalCluster`` of ``N``
  single-threaded worker processes on this machine;
* ``Runner(scheduler="tcp://host:8786")`` connects to an existing Dask cluster.

Results do not depend on the choice: each task is a pure function of its
arguments (random numbers come from seeds inside the arguments), so a sweep gives
the same numbers, bit for bit, serially or on any number of workers.

With a ``store`` folder, each finished task's JSON result is written there at
once (atomically), and a rerun with the same arguments and the same code reads it
instead of computing it again: a task's key covers its arguments and a fingerprint
of the code that computes it (:func:`code_fingerprint`), and each file holds its
key and a checksum, so that a file from other code, a damaged or an edited one is
recomputed (with a warning) rather than trusted.  Dask retries a task whose worker
died (``retries``).
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import contextlib
import functools
import hashlib
import json
import os
import sys
import threading
import time
from pathlib import Path

#: seconds to connect to a scheduler and complete the Dask handshake
CONNECT_TIMEOUT = 5.0
#: silence the Dask client's own logging in this process (the command lines tell failures in one line)
QUIET_DASK = False
#: the packages whose sources compute every task (the compiled models are generated from them)
_PACKAGES = ("symbolic", "linsys", "hardware", "fmu")
_SOURCE_SUFFIXES = (".py", ".c", ".h")


class SchedulerUnreachable(RuntimeError):
    """No Dask scheduler answered at the given address."""


class SchedulerLost(RuntimeError):
    """The scheduler or its workers went away during a run; the message says what was saved."""


class RunInterrupted(KeyboardInterrupt):
    """Ctrl-C during a run; the message says what was saved."""


@functools.lru_cache(maxsize=None)
def code_fingerprint() -> str:
    """A hash of everything that computes a task's result.

    The sources of the project's packages (Python, and the C of the FMU) and the versions
    of the numerical libraries that evaluate them: the compiled step maps are generated
    from these sources by CasADi, so an edit to a model, a controller or an estimator, or
    another CasADi, gives other keys and the old results are not reused."""
    import casadi
    import numpy
    import scipy

    versions = f"casadi {casadi.__version__} numpy {numpy.__version__} scipy {scipy.__version__}"
    return _fingerprint_of(Path(__file__).resolve().parent.parent, versions)


def _fingerprint_of(root: Path, versions: str = "") -> str:
    """A hash of the source files of the packages under ``root`` (names and contents) and ``versions``."""
    digest = hashlib.sha256()
    for package in _PACKAGES:
        for path in sorted((root / package).rglob("*")):
            if path.suffix in _SOURCE_SUFFIXES and path.is_file() and "__pycache__" not in path.parts:
                digest.update(str(path.relative_to(root)).encode() + b"\0" + path.read_bytes() + b"\0")
    digest.update(versions.encode())
    return digest.hexdigest()[:16]


def task_key(name: str, arguments) -> str:
    """A stable file name for one task: its name and a hash of its JSON arguments and of the code."""
    text = json.dumps({"arguments": arguments, "code": code_fingerprint()}, sort_keys=True, default=repr)
    return f"{name}-{hashlib.sha256(text.encode()).hexdigest()[:16]}"


def _checksum(result) -> str:
    return hashlib.sha256(json.dumps(result, sort_keys=True).encode()).hexdigest()


def _warn(message: str) -> None:
    print(f"warning: {message}", file=sys.stderr)


class ResultStore:
    """A folder of finished task results, one JSON file per task key.

    A file holds ``{"key", "sha256", "result"}``; :meth:`load` returns the result only
    when the file is whole JSON of that form, names its own key and its checksum
    matches, and warns otherwise (the task is then computed again)."""

    def __init__(self, folder):
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)

    def path(self, key: str) -> Path:
        return self.folder / f"{key}.json"

    def load(self, key: str):
        path = self.path(key)
        try:
            record = json.loads(path.read_bytes().decode("utf-8"))
        except FileNotFoundError:
            return None
        except (OSError, UnicodeDecodeError, ValueError, RecursionError) as exc:
            _warn(f"{path} is not a readable result ({type(exc).__name__}); computing it again")
            return None
        if not (
            isinstance(record, dict)
            and set(record) == {"key", "sha256", "result"}
            and record["key"] == key
            and record["result"] is not None
        ):
            _warn(f"{path} is not a stored result of task {key}; computing it again")
            return None
        if record["sha256"] != _checksum(record["result"]):
            _warn(f"{path} fails its checksum (changed since it was written); computing it again")
            return None
        return record["result"]

    def save(self, key: str, result) -> None:
        partial = self.path(key).with_suffix(f".{os.getpid()}.tmp")
        partial.write_text(json.dumps({"key": key, "sha256": _checksum(result), "result": result}))
        os.replace(partial, self.path(key))


async def _handshake(address: str, timeout: float) -> None:
    from distributed.comm import connect

    # connect() gives up on the connection itself after ``timeout``; the margin lets its
    # clearer error win over the overall deadline that bounds the handshake too
    comm = await asyncio.wait_for(connect(address, timeout=timeout), timeout + 0.5)
    await comm.close()


def check_scheduler(address: str, timeout: float | None = None) -> None:
    """Connect to ``address`` and complete the Dask handshake within ``timeout`` seconds.

    Dask's own client bounds the connection but waits for the handshake's answer without
    a limit, and reads whatever a non-Dask server sends as a frame length: a listener that
    never answers would hang it, an HTTP server make it allocate exabytes.

    Raises
    ------
    SchedulerUnreachable
        Nothing listens there, it does not answer in time, or it does not speak Dask.
    """
    timeout = CONNECT_TIMEOUT if timeout is None else timeout
    # a thread of its own: asyncio.run needs a thread with no running event loop
    with concurrent.futures.ThreadPoolExecutor(1) as pool:
        future = pool.submit(asyncio.run, _handshake(address, timeout))
        try:
            future.result(timeout=timeout + 1.5)
        except (asyncio.TimeoutError, concurrent.futures.TimeoutError, TimeoutError):
            raise SchedulerUnreachable(
                f"no Dask scheduler answers at {address!r}: no handshake within {timeout:g} s"
            ) from None
        except (OSError, ValueError, TypeError) as exc:
            raise SchedulerUnreachable(f"no Dask scheduler answers at {address!r}: {exc}") from None
        except (MemoryError, Exception) as exc:  # a server that speaks another protocol
            raise SchedulerUnreachable(
                f"no Dask scheduler answers at {address!r}: it does not speak the Dask protocol ({type(exc).__name__})"
            ) from None


class _Progress:
    """A one-line progress bar on a terminal; silent otherwise or when asked."""

    def __init__(self, total: int, label: str, enabled: bool):
        self.total, self.label = total, label
        self.enabled = enabled and total > 0 and sys.stderr.isatty()
        self.start = time.perf_counter()
        self.done = 0

    def advance(self, n: int = 1):
        self.done += n
        if self.enabled:
            width = 30
            filled = int(width * self.done / self.total)
            elapsed = time.perf_counter() - self.start
            sys.stderr.write(
                f"\r{self.label} [{'#' * filled}{'.' * (width - filled)}] {self.done}/{self.total}  {elapsed:6.1f} s"
            )
            if self.done == self.total:
                sys.stderr.write("\n")
            sys.stderr.flush()


class Runner:
    """Maps a function over task arguments in-process or on Dask.

    Parameters
    ----------
    scheduler : str, optional
        Address of an existing Dask scheduler (``tcp://host:port``).
    workers : int, optional
        Start a local cluster with this many worker processes; 0 runs in this
        process, as the command lines' ``--workers 0`` does.  Ignored with
        ``scheduler``.  Neither given: run in this process.
    progress : bool
        Show a progress bar on a terminal.
    retries : int
        Times Dask resubmits a task whose worker failed.
    preload : tuple of str
        Modules a local cluster's workers have loaded as they start (the tasks' own): imported
        once, by the server process the workers are forked from (:func:`start_worker_server`).
    """

    def __init__(
        self,
        scheduler: str | None = None,
        workers: int | None = None,
        progress: bool = False,
        retries: int = 3,
        preload: tuple = (),
    ):
        if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 0):
            raise ValueError(f"workers must be a whole number >= 0 (0: in this process), got {workers!r}")
        if isinstance(preload, str) or not all(isinstance(name, str) and name for name in preload):
            raise ValueError(f"preload must be a sequence of module names, such as ('linsys.sweep',), got {preload!r}")
        self.scheduler, self.workers, self.progress, self.retries = scheduler, workers, progress, retries
        self.preload = tuple(preload)
        self._client = None
        self._cluster = None
        self.reused = 0  #: stored results read back instead of computed, over every map

    @property
    def kind(self) -> str:
        if self.scheduler:
            return f"scheduler {self.scheduler}"
        return f"local cluster of {self.workers}" if self.workers else "in-process"

    def _connect(self):
        if self._client is None and (self.scheduler or self.workers):
            self._open()
        return self._client

    def _open(self):
        from dask.distributed import Client, LocalCluster

        if QUIET_DASK:
            _silence_dask()

        if self.scheduler:
            check_scheduler(self.scheduler)
            try:
                self._client = Client(self.scheduler, timeout=f"{CONNECT_TIMEOUT:g}s")
            except (OSError, TimeoutError, ValueError) as exc:
                raise SchedulerUnreachable(f"no Dask scheduler answers at {self.scheduler!r}: {exc}") from None
        else:
            with _worker_processes(self.preload):
                self._cluster = LocalCluster(
                    n_workers=self.workers,
                    threads_per_worker=1,
                    processes=True,
                    dashboard_address=":0",  # any free port: 8787 may be taken
                    preload=list(self.preload),
                )
            self._client = Client(self._cluster)

    def connect(self) -> "Runner":
        """Connect now (a scheduler's address is checked before any work); else at the first map."""
        self._connect()
        return self

    def close(self):
        if self._client is not None:
            self._client.close()
        if self._cluster is not None:
            self._cluster.close()
        self._client = self._cluster = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def map(self, fn, items, *, store: ResultStore | None = None, keys=None, label: str = "tasks") -> list:
        """``[fn(item) for item in items]``, wherever the runner runs.

        With ``store`` (and one key per item), finished results are read back
        instead of recomputed and new ones are saved the moment they complete; the
        results must then be JSON-serializable.  How many were reused is told on
        stderr and added up in ``reused``.

        Raises
        ------
        SchedulerUnreachable
            The scheduler does not answer.
        SchedulerLost
            The scheduler or its workers went away mid-run (what was saved is told).
        RunInterrupted
            Ctrl-C (what was saved is told).
        """
        items = list(items)
        results = [None] * len(items)
        todo = list(range(len(items)))
        if store is not None:
            if keys is None or len(keys) != len(items):
                raise ValueError("a result store needs one key per task")
            todo = []
            for i, key in enumerate(keys):
                cached = store.load(key)
                if cached is None:
                    todo.append(i)
                else:
                    results[i] = cached
            self.reused += len(items) - len(todo)
            print(
                f"{label}: reused {len(items) - len(todo)} of {len(items)} stored results in {store.folder}",
                file=sys.stderr,
            )
        bar = _Progress(len(items), label, self.progress)
        bar.advance(len(items) - len(todo))
        saved = []

        def finish(i, result):
            if store is not None:
                store.save(keys[i], result)
                saved.append(i)
            results[i] = result
            bar.advance()

        def what_was_saved():
            if store is None:
                return f"{bar.done} of {len(items)} results ({label}) finished, none kept (no result folder)"
            return (
                f"{len(saved)} new and {len(items) - len(todo)} reused of {len(items)} results ({label}) are "
                f"saved in {store.folder}; a rerun with the same options continues from there"
            )

        try:
            client = self._connect() if todo else None
            if client is None:
                for i in todo:
                    finish(i, fn(items[i]))
                return results
            from dask.distributed import as_completed

            futures = client.map(OneAtATime(fn), [items[i] for i in todo], pure=False, retries=self.retries)
            index = {f.key: i for f, i in zip(futures, todo)}
            try:
                for future in as_completed(futures):
                    finish(index[future.key], future.result())
            except Exception as exc:
                if not _lost_scheduler(exc):
                    raise
                raise SchedulerLost(
                    f"the Dask cluster ({self.kind}) went away ({type(exc).__name__}): {what_was_saved()}"
                ) from None
            return results
        except KeyboardInterrupt:
            raise RunInterrupted(f"interrupted: {what_was_saved()}") from None


#: held while a task runs in this process (:class:`OneAtATime`)
_TASK_LOCK = threading.Lock()


class OneAtATime:
    """``fn``, run by one thread of a process at a time.

    The models are not safe to run in two threads at once: a compiled Function's call buffers
    and a walker's caches are shared by the process's threads, and two realistic sweeps run
    side by side in threads gave wrong numbers (a first-step energy share of -266,610 where it
    is 1.018).  A Dask worker started with several threads (``dask worker`` takes one per
    core by default) would run tasks so, so each task takes this lock first: such a worker
    gives the right numbers, one task at a time.  Workers with one thread each
    (``--nthreads 1``, as the local cluster's are) run in parallel."""

    def __init__(self, fn):
        self.fn = fn
        functools.update_wrapper(self, fn)

    def __call__(self, item):
        with _TASK_LOCK:
            return self.fn(item)

    def __reduce__(self):
        return OneAtATime, (self.fn,)


def _forkserver(preload: tuple):
    """multiprocessing's forkserver context with ``preload`` to import, or None where the
    platform has none. The server starts in the environment a Dask nanny gives the workers it
    spawns (single-threaded BLAS, glibc's trim threshold, Python's hash seed), which its forked
    workers then inherit: a nanny sets it in this process only as it starts them, after a server
    started early (:func:`start_worker_server`)."""
    import multiprocessing

    import dask

    if "forkserver" not in multiprocessing.get_all_start_methods():
        return None
    from distributed.utils import get_mp_context

    for name, value in (dask.config.get("distributed.nanny.pre-spawn-environ") or {}).items():
        if value is not None:
            os.environ.setdefault(name, str(value))
    if os.environ.get("PYTHONHASHSEED") in (None, "0"):
        os.environ["PYTHONHASHSEED"] = "6640"  # the nanny's own choice, so that every worker hashes alike
    with dask.config.set({"distributed.worker.multiprocessing-method": "forkserver"}):
        context = get_mp_context()  # Dask's own preload list, set once per process: ours replaces it
    context.set_forkserver_preload(["distributed", *preload])
    return context


@contextlib.contextmanager
def _worker_processes(preload: tuple):
    """A local cluster's worker processes forked from a server process that has imported
    ``preload`` once, instead of each spawned afresh and importing it on its own (about 2 s of
    CPU a worker, and the command's 2 s before its first map); spawned where there is no
    forkserver."""
    if _forkserver(preload) is None:
        yield
        return
    import dask

    with dask.config.set({"distributed.worker.multiprocessing-method": "forkserver"}):
        yield


def start_worker_server(preload: tuple) -> None:
    """Start the server that a local cluster's workers will be forked from now, importing
    ``preload`` while this process loads its own modules: a command line that will start a
    cluster calls it first. Nothing is started where the platform has no forkserver; a server
    that is running already is kept (with the modules it has)."""
    context = _forkserver(preload)
    if context is not None:
        from multiprocessing import forkserver

        forkserver.ensure_running()


def _silence_dask():
    import logging

    # distributed gives some of its loggers their own handlers and levels: each is set
    for name in list(logging.root.manager.loggerDict):
        if name == "distributed" or name.startswith("distributed."):
            logging.getLogger(name).setLevel(logging.CRITICAL)


def _lost_scheduler(exc) -> bool:
    """Whether ``exc`` from a future says the cluster went away (not that the task failed)."""
    from distributed import KilledWorker
    from distributed.client import FutureCancelledError
    from distributed.comm.core import CommClosedError

    return isinstance(
        exc,
        (
            FutureCancelledError,
            CommClosedError,
            KilledWorker,
            asyncio.CancelledError,
            concurrent.futures.CancelledError,
        ),
    )
