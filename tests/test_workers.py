"""The worker processes `hgjax run` draws the typical trials' pictures in."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from hgjax.host.workers import Workers


def _blas_threads() -> list[int]:
    import numpy as np
    from threadpoolctl import threadpool_info

    np.linalg.svd(np.ones((64, 64)))  # BLAS and LAPACK loaded
    return [pool["num_threads"] for pool in threadpool_info()]


def test_workers_run_one_blas_thread_each():
    """N workers on N cores must not each start N BLAS threads (they thrash)."""
    with Workers(["numpy"], 2) as workers:
        threads = workers.submit(_blas_threads).result()
    assert threads and set(threads) == {1}, threads


SLOW_IMPORT = "import time\ntime.sleep(60)\n"

CALLER = """
import sys, time
sys.path.insert(0, sys.argv[1])
from hgjax.host.workers import Workers
workers = Workers(["slow_import"], 1)
print("started", flush=True)
time.sleep(120)
"""


def test_a_killed_caller_leaves_no_server_importing(tmp_path):
    """The forkserver checks for its caller only after its imports: killed while it
    imports, the caller would leave it for the rest of them (here a minute)."""
    (tmp_path / "slow_import.py").write_text(SLOW_IMPORT)
    (tmp_path / "caller.py").write_text(CALLER)  # a main module, as `hgjax run` has
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parent.parent)}
    caller = subprocess.Popen(
        [sys.executable, str(tmp_path / "caller.py"), str(tmp_path)],
        stdout=subprocess.PIPE,
        text=True,
        env=env,
    )
    assert caller.stdout.readline().strip() == "started"
    deadline = time.time() + 60
    while time.time() < deadline and not _forkservers(caller.pid):
        time.sleep(0.05)
    server = _forkservers(caller.pid)
    assert server, "the forkserver was not started"
    time.sleep(1.0)  # well inside its minute of importing
    caller.kill()
    caller.wait()
    deadline = time.time() + 10
    while time.time() < deadline and _alive(server):
        time.sleep(0.05)
    left = _alive(server)
    for pid in server if left else []:  # not left behind by a failure either
        os.kill(pid, signal.SIGKILL)
    assert not left, "the forkserver outlived its caller"


def test_a_server_whose_caller_is_already_gone_exits_on_its_first_import():
    """A caller killed while its server's interpreter still starts: the server's parent
    is another process by the time `orphan_exit` is imported, which the caller's pid in
    the environment tells it; it exits at once rather than after its imports."""
    env = {**os.environ, "HGJAX_CALLER_PID": str(os.getppid() + 10**6)}  # not its parent
    env["PYTHONPATH"] = str(Path(__file__).resolve().parent.parent)
    script = "import hgjax.host.orphan_exit, time; time.sleep(60)"
    start = time.time()
    done = subprocess.run([sys.executable, "-c", script], env=env, timeout=60)
    assert done.returncode == 1 and time.time() - start < 30


def _forkservers(pid: int) -> list[int]:
    """The living forkserver processes `pid` started."""
    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
            command = (stat.parent / "cmdline").read_bytes()
        except OSError:
            continue
        if int(fields[1]) == pid and fields[0] != "Z" and b"forkserver" in command:
            found.append(int(stat.parent.name))
    return found


def _alive(pids: list[int]) -> bool:
    for pid in pids:
        try:
            state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        if state != "Z":
            return True
    return False


def test_the_report_alone_is_drawn_in_workers_on_a_many_core_machine(monkeypatch, tmp_path):
    """`hgjax run --no-pictures` hands its report workers to the run where the machine has
    `REPORT_CORES` (a GPU's host, whose trials leave the cores idle), and none below; the
    workers are closed when the run returns."""
    from hgjax import cli
    from hgjax.host import runner, workers

    handed = []

    def run_sweep(sweep, out, workers=None, **kwargs):
        handed.append(workers)
        out.mkdir(parents=True, exist_ok=True)
        return out

    closed = []
    monkeypatch.setattr(runner, "run_sweep", run_sweep)
    monkeypatch.setattr(workers.Workers, "__init__", lambda self, modules, n: None)
    monkeypatch.setattr(workers.Workers, "close", lambda self: closed.append(self))
    sweep = Path(__file__).resolve().parents[1] / "sweeps" / "quick.toml"
    for cores in (workers.REPORT_CORES - 1, workers.REPORT_CORES):
        monkeypatch.setattr(os, "cpu_count", lambda c=cores: c)
        args = ["run", str(sweep), "--out", str(tmp_path / str(cores)), "--no-pictures"]
        assert cli.main(args) == 0
    assert handed[0] is None and isinstance(handed[1], workers.Workers)
    assert closed == [handed[1]]
