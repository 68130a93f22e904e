"""The execution layer: keys that cover the code, checked task files, bounded scheduler handshakes,
and what a run says when its scheduler goes away or it is interrupted."""

import json
import re
import socket
import sys
import threading
import time

import pytest

from linsys import execution
from linsys.execution import (
    ResultStore,
    RunInterrupted,
    Runner,
    SchedulerLost,
    SchedulerUnreachable,
    check_scheduler,
    task_key,
)


# --------------------------------------------------------------------------- keys cover the code
def test_a_key_changes_with_the_code_that_computes_the_result(monkeypatch):
    before = task_key("rejection", {"speed": -0.3})
    assert task_key("rejection", {"speed": -0.3}) == before
    assert task_key("rejection", {"speed": -0.2}) != before
    monkeypatch.setattr(execution, "code_fingerprint", lambda: "an-edited-model")
    assert task_key("rejection", {"speed": -0.3}) != before


def test_the_fingerprint_covers_every_source_file(tmp_path, monkeypatch):
    for package in execution._PACKAGES:
        (tmp_path / package).mkdir()
        (tmp_path / package / "model.py").write_text("K = 1\n")
    (tmp_path / "fmu" / "c").mkdir()
    (tmp_path / "fmu" / "c" / "drive.c").write_text("int k = 1;\n")
    first = execution._fingerprint_of(tmp_path)
    assert execution._fingerprint_of(tmp_path) == first
    (tmp_path / "symbolic" / "model.py").write_text("K = 2\n")
    second = execution._fingerprint_of(tmp_path)
    (tmp_path / "fmu" / "c" / "drive.c").write_text("int k = 2;\n")
    third = execution._fingerprint_of(tmp_path)
    (tmp_path / "README.md").write_text("not code")
    assert len({first, second, third}) == 3 and execution._fingerprint_of(tmp_path) == third


def _fail(_):
    raise AssertionError("a finished task was computed again")


def test_a_rerun_says_how_many_results_it_reused(tmp_path, capsys):
    store = ResultStore(tmp_path)
    keys = [task_key("square", x) for x in range(4)]
    runner = Runner()
    runner.map(lambda x: x * x, range(2), store=store, keys=keys[:2], label="squares")
    assert "squares: reused 0 of 2 stored results" in capsys.readouterr().err
    again = runner.map(lambda x: x * x, range(4), store=store, keys=keys, label="squares")
    assert again == [0, 1, 4, 9] and runner.reused == 2
    assert "squares: reused 2 of 4 stored results" in capsys.readouterr().err


# --------------------------------------------------------------------------- checked task files
@pytest.mark.parametrize(
    "content", [b"[]", b"{}", b"NaN", b"null", b"\x00\xff\xfe binary", b"", b'{"value": 9', b"[" * 100000]
)
def test_a_damaged_task_file_is_computed_again_with_a_warning(tmp_path, capsys, content):
    store = ResultStore(tmp_path)
    key = task_key("square", 3)
    store.path(key).write_bytes(content)
    assert Runner().map(lambda x: {"value": x * x}, [3], store=store, keys=[key]) == [{"value": 9}]
    assert "warning:" in capsys.readouterr().err
    assert ResultStore(tmp_path).load(key) == {"value": 9}


def test_an_edited_value_fails_the_checksum(tmp_path, capsys):
    store = ResultStore(tmp_path)
    key = task_key("square", 3)
    store.save(key, {"value": 9, "ci": [8.5, 9.5]})
    record = json.loads(store.path(key).read_text())
    record["result"]["value"] = 10
    store.path(key).write_text(json.dumps(record))
    assert store.load(key) is None
    assert "fails its checksum" in capsys.readouterr().err
    assert Runner().map(lambda x: {"value": x * x, "ci": [8.5, 9.5]}, [3], store=store, keys=[key])[0]["value"] == 9


def test_a_file_of_another_task_is_not_taken(tmp_path, capsys):
    store = ResultStore(tmp_path)
    store.save(task_key("square", 2), {"value": 4})
    key = task_key("square", 3)
    store.path(key).write_bytes(store.path(task_key("square", 2)).read_bytes())
    assert store.load(key) is None and "not a stored result of task" in capsys.readouterr().err


# --------------------------------------------------------------------------- bounded handshakes
class _Listener:
    """A TCP listener on 127.0.0.1 that accepts connections and then stays silent, answers
    as an HTTP server would, or closes them."""

    def __init__(self, kind):
        self.kind = kind
        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(8)
        self.address = f"tcp://127.0.0.1:{self.sock.getsockname()[1]}"
        self.open = []
        threading.Thread(target=self._serve, daemon=True).start()

    def _serve(self):
        while True:
            try:
                conn, _ = self.sock.accept()
            except OSError:
                return
            self.open.append(conn)
            if self.kind == "http":
                try:
                    conn.recv(65536)
                    conn.sendall(b"HTTP/1.1 400 Bad Request\r\nContent-Length: 11\r\n\r\nbad request")
                except OSError:
                    pass
            elif self.kind == "close":
                conn.close()

    def close(self):
        self.sock.close()
        for conn in self.open:
            conn.close()


@pytest.fixture
def listener(request):
    server = _Listener(request.param)
    yield server
    server.close()


@pytest.mark.parametrize(
    "listener, message",
    [
        ("silent", "no handshake within 1 s"),
        ("http", "does not speak the Dask protocol"),
        ("close", "no Dask scheduler answers"),
    ],
    indirect=["listener"],
)
def test_a_listener_that_is_not_a_scheduler_fails_within_the_limit(listener, message, monkeypatch):
    monkeypatch.setattr(execution, "CONNECT_TIMEOUT", 1.0)
    start = time.perf_counter()
    with pytest.raises(SchedulerUnreachable, match=message):
        Runner(scheduler=listener.address).map(abs, [1])
    assert time.perf_counter() - start < 10.0  # 1 s and margins; a loaded machine takes more


@pytest.mark.parametrize("listener", ["silent", "http"], indirect=True)
def test_the_command_line_says_so_in_one_line(listener, monkeypatch, capsys, tmp_path):
    from linsys.gsn import main

    monkeypatch.setattr(execution, "CONNECT_TIMEOUT", 1.0)
    assert main(["--speeds=-0.3", "--no-figures", "--scheduler", listener.address]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no Dask scheduler answers" in err[0] and listener.address in err[0]


def test_check_scheduler_accepts_a_real_scheduler():
    from dask.distributed import LocalCluster

    with LocalCluster(n_workers=0, processes=False, dashboard_address=":0") as cluster:
        check_scheduler(cluster.scheduler_address, timeout=5.0)


# --------------------------------------------------------------------------- lost schedulers, Ctrl-C
def test_ctrl_c_says_what_was_saved(tmp_path):
    store = ResultStore(tmp_path)
    keys = [task_key("square", x) for x in range(4)]

    def square_until_two(x):
        if x == 2:
            raise KeyboardInterrupt
        return x * x

    saved = re.escape(f"2 new and 0 reused of 4 results (tasks) are saved in {tmp_path}")
    with pytest.raises(RunInterrupted, match=saved):
        Runner().map(square_until_two, range(4), store=store, keys=keys)
    assert [store.load(k) for k in keys] == [0, 1, None, None]


def _slow(x):
    time.sleep(0.3)
    return x


def test_a_scheduler_that_goes_away_mid_run_says_what_was_saved(tmp_path):
    from dask.distributed import LocalCluster

    cluster = LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=":0")
    store = ResultStore(tmp_path)
    keys = [task_key("slow", x) for x in range(20)]
    # the cluster closes while the tasks run: the futures are cancelled
    threading.Timer(1.0, cluster.close).start()
    with pytest.raises(SchedulerLost, match="saved in"):
        Runner(scheduler=cluster.scheduler_address).map(_slow, range(20), store=store, keys=keys)
    saved = [k for k in keys if store.load(k) is not None]
    assert 0 < len(saved) < 20


def test_the_command_line_turns_them_into_one_line(capsys):
    from linsys.cli import run

    def interrupted(argv):
        raise RunInterrupted("interrupted: 3 new and 1 reused of 9 results (rejection) are saved in out/tasks")

    def lost(argv):
        raise SchedulerLost("the Dask scheduler went away (FutureCancelledError): 2 of 9 saved")

    def bare_ctrl_c(argv):
        raise KeyboardInterrupt

    for body, text in ((interrupted, "3 new and 1 reused"), (lost, "went away"), (bare_ctrl_c, "interrupted")):
        assert run("prog", body, []) == 1
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("prog: error: ") and text in err[0]


_DRIVER = r"""
import sys, threading, time
from linsys.cli import run
from linsys.execution import ResultStore, Runner, task_key


def slow(x):
    time.sleep(0.2)
    return x


def body(argv):
    keys = [task_key("slow", x) for x in range(40)]
    if sys.argv[2] == "lost":
        from dask.distributed import LocalCluster

        cluster = LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=":0")
        threading.Timer(1.5, cluster.close).start()
        runner = Runner(scheduler=cluster.scheduler_address)
    else:
        runner = Runner()
    print("started", flush=True)
    runner.map(slow, range(40), store=ResultStore(sys.argv[1]), keys=keys, label="slow")
    return 0


sys.exit(run("prog", body, []))
"""


@pytest.mark.parametrize("how", ["ctrl-c", "lost"])
def test_a_run_cut_short_ends_in_one_line_that_says_what_was_saved(how, tmp_path):
    import signal
    import subprocess
    import sys

    done = subprocess.Popen(
        [sys.executable, "-c", _DRIVER, str(tmp_path), how],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    assert done.stdout.readline() == "started\n"
    if how == "ctrl-c":
        time.sleep(1.0)
        done.send_signal(signal.SIGINT)
    _, err = done.communicate(timeout=60)
    lines = [ln for ln in err.splitlines() if not ln.startswith("slow: reused")]
    assert done.returncode == 1 and len(lines) == 1, err
    saved = len(list(tmp_path.glob("*.json")))
    assert 0 < saved < 40
    assert lines[0].startswith("prog: error: ") and f"{saved} new and 0 reused of 40 results (slow)" in lines[0]
    assert ("interrupted" if how == "ctrl-c" else "went away") in lines[0]


@pytest.mark.parametrize("workers", [-1, 1.5, True, "2"])
def test_a_runner_names_a_bad_worker_count(workers):
    with pytest.raises(ValueError, match=r"workers must be a whole number >= 0 \(0: in this process\), got"):
        Runner(workers=workers)


@pytest.mark.parametrize("preload", ["linsys.sweep", ("linsys.sweep", ""), (3,)])
def test_a_runner_names_a_bad_preload(preload):
    with pytest.raises(ValueError, match=r"preload must be a sequence of module names, .* got"):
        Runner(workers=1, preload=preload)


def test_zero_workers_run_in_this_process():
    with Runner(workers=0) as runner:
        assert runner.kind == "in-process"
        assert runner.map(abs, [-1, -2]) == [1, 2]
        assert runner._client is None


def _interval(x):
    begin = time.perf_counter()
    time.sleep(0.05)
    return x, begin, time.perf_counter()


def test_a_worker_with_several_threads_runs_one_task_at_a_time():
    """The models are not safe in two threads at once (execution.OneAtATime): on a worker of four
    threads the tasks still come back in order, and no two of them ran at the same time."""
    from dask.distributed import LocalCluster

    with LocalCluster(n_workers=1, threads_per_worker=4, processes=False, dashboard_address=":0") as cluster:
        with Runner(scheduler=cluster.scheduler_address) as runner:
            results = runner.map(_interval, range(8))
    assert [r[0] for r in results] == list(range(8))
    spans = sorted(r[1:] for r in results)
    assert all(later[0] >= earlier[1] for earlier, later in zip(spans, spans[1:]))


# --------------------------------------------------------------------------- workers that start loaded
#: what a Dask nanny sets for the workers it spawns (distributed.nanny.pre-spawn-environ, and the hash seed)
_NANNY_ENVIRONMENT = (
    "OPENBLAS_NUM_THREADS",
    "OMP_NUM_THREADS",
    "MKL_NUM_THREADS",
    "MALLOC_TRIM_THRESHOLD_",
    "PYTHONHASHSEED",
)


def _environment(name):
    """Whether a worker has ``name`` loaded, and the environment its parent process (the server
    it was forked from) started with: what glibc and OpenBLAS read as the server loaded."""
    import os
    import sys
    from pathlib import Path

    started = dict(
        entry.split("=", 1) for entry in Path(f"/proc/{os.getppid()}/environ").read_text().split("\0") if "=" in entry
    )
    return [name in sys.modules] + [started.get(k) for k in _NANNY_ENVIRONMENT]


@pytest.mark.skipif(sys.platform != "linux", reason="reads the server's environment in /proc")
def test_a_clusters_workers_have_the_preload_loaded_before_their_first_task():
    """This test module does not import linsys.calibrated_gsn, so only the preload can have."""
    with Runner(workers=1, preload=("linsys.calibrated_gsn",)) as runner:
        loaded, other = runner.map(_environment, ["linsys.calibrated_gsn", "linsys.controller_study"])
    assert loaded[0] and not other[0]
    assert loaded[1:4] == ["1", "1", "1"]  # single-threaded BLAS


@pytest.mark.skipif(sys.platform != "linux", reason="reads the server's environment in /proc")
def test_workers_forked_from_a_server_started_early_have_a_spawned_workers_environment():
    """A server started before any cluster (as python -m linsys.gsn --workers N starts it) gives
    its workers what a nanny gives the workers it spawns: single-threaded BLAS, glibc's trim
    threshold, one hash seed. Run in a process of its own, started without them."""
    import os
    import subprocess
    from pathlib import Path

    code = (
        "from linsys.execution import Runner, start_worker_server\n"
        "start_worker_server(('linsys.calibrated_gsn',))\n"
        "from tests.linsys.test_execution import _environment\n"
        "with Runner(workers=1) as runner:\n"
        "    print(runner.map(_environment, ['linsys.calibrated_gsn'])[0])\n"
    )
    env = {k: v for k, v in os.environ.items() if k not in _NANNY_ENVIRONMENT}
    done = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        env=env,
        cwd=Path(__file__).parents[2],
        timeout=300,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.strip().splitlines()[-1] == str([True, "1", "1", "1", "65536", "6640"])


def test_a_cluster_whose_workers_cannot_start_says_so_at_its_first_map():
    with Runner(workers=1, preload=("no_such_module_of_swingleg",)) as runner:
        with pytest.raises(Exception, match="no_such_module_of_swingleg|failed to start"):
            runner.map(abs, [-1])


@pytest.mark.parametrize(
    "argv, started",
    [
        (["--model", "realistic", "--workers", "2", "--speeds=-0.3:0.1:0.1"], True),
        (["--workers=1"], True),
        (["--workers", "0"], False),
        (["--workers", "two"], False),
        (["--workers"], False),
        (["--workers", "2", "--scheduler", "tcp://10.0.0.5:8786"], False),
        (["--model", "simple"], False),
    ],
)
def test_a_command_starts_its_workers_server_only_where_it_asks_for_a_local_cluster(argv, started, monkeypatch):
    """cli.prepare_workers reads --workers before the command's modules load (the command's own
    parser refuses what it cannot read)."""
    from linsys import cli

    calls = []
    monkeypatch.setattr(execution, "start_worker_server", calls.append)
    cli.prepare_workers(argv, ("linsys.sweep",))
    assert calls == ([("linsys.sweep",)] if started else [])
