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
once (atomically), and a rerun with the same arguments reads it instead of
computing it again.  Dask retries a task whose worker died (``retries``).
"""
from __future__ import annotations

import hashlib
import json
import os
import sys
import time
from pathlib import Path


class SchedulerUnreachable(RuntimeError):
    """No Dask scheduler answered at the given address."""


def task_key(name: str, arguments) -> str:
    """A stable file name for one task: its name and a hash of its JSON arguments."""
    text = json.dumps(arguments, sort_keys=True, default=repr)
    return f"{name}-{hashlib.sha256(text.encode()).hexdigest()[:16]}"


class ResultStore:
    """A folder of finished task results, one JSON file per task key."""

    def __init__(self, folder):
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)

    def path(self, key: str) -> Path:
        return self.folder / f"{key}.json"

    def load(self, key: str):
        try:
            return json.loads(self.path(key).read_text())
        except (FileNotFoundError, json.JSONDecodeError):
            return None

    def save(self, key: str, result) -> None:
        partial = self.path(key).with_suffix(f".{os.getpid()}.tmp")
        partial.write_text(json.dumps(result))
        os.replace(partial, self.path(key))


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
            sys.stderr.write(f"\r{self.label} [{'#' * filled}{'.' * (width - filled)}] "
                             f"{self.done}/{self.total}  {elapsed:6.1f} s")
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
        Start a local cluster with this many worker processes.  Ignored with
        ``scheduler``.  Neither given: run in this process.
    progress : bool
        Show a progress bar on a terminal.
    retries : int
        Times Dask resubmits a task whose worker failed.
    """

    def __init__(self, scheduler: str | None = None, workers: int | None = None, progress: bool = False,
                 retries: int = 3):
        if workers is not None and (not isinstance(workers, int) or workers < 1):
            raise ValueError(f"workers must be a positive whole number, got {workers!r}")
        self.scheduler, self.workers, self.progress, self.retries = scheduler, workers, progress, retries
        self._client = None
        self._cluster = None

    @property
    def kind(self) -> str:
        if self.scheduler:
            return f"scheduler {self.scheduler}"
        return f"local cluster of {self.workers}" if self.workers else "in-process"

    def _connect(self):
        if self._client is not None or not (self.scheduler or self.workers):
            return self._client
        from dask.distributed import Client, LocalCluster

        if self.scheduler:
            try:
                self._client = Client(self.scheduler, timeout="5s")
            except (OSError, TimeoutError) as exc:
                raise SchedulerUnreachable(f"no Dask scheduler answers at {self.scheduler!r}: {exc}") from None
        else:
            self._cluster = LocalCluster(n_workers=self.workers, threads_per_worker=1, processes=True,
                                         dashboard_address=None)
            self._client = Client(self._cluster)
        return self._client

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
        results must then be JSON-serializable.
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
        bar = _Progress(len(items), label, self.progress)
        bar.advance(len(items) - len(todo))

        def finish(i, result):
            if store is not None:
                store.save(keys[i], result)
            results[i] = result
            bar.advance()

        client = self._connect() if todo else None
        if client is None:
            for i in todo:
                finish(i, fn(items[i]))
            return results
        from dask.distributed import as_completed

        futures = client.map(fn, [items[i] for i in todo], pure=False, retries=self.retries)
        index = {f.key: i for f, i in zip(futures, todo)}
        for future in as_completed(futures):
            finish(index[future.key], future.result())
        return results
