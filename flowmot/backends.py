"""Where independent units of work run: in this process, a local process pool, or Ray.

``simulate`` (one sequence a unit) and ``sweep`` (one simulated root and its cells a unit)
hand their units to :func:`run_tasks`, which returns the results in task order whatever
the order they finished in, so the bytes a study writes do not depend on the backend. Each
unit writes its own files atomically and skips what is already on disk, so a unit that runs
twice (Ray retries a task whose worker died) gives the same files as one that ran once.

- ``local``: ``workers == 1`` runs in this process; more use a spawn-context process pool.
- ``ray``: Ray tasks (``ray.remote``) on a local Ray started here (``num_cpus=workers``) or,
  with ``address``, on an existing cluster (``ray start --head`` ... ; ``"auto"`` finds a
  cluster started on the machine the command runs on). Files are written where the task
  runs, so ``--out`` must be a path that every node sees (a shared filesystem); see
  ``docs/distributed.md``.

An address is ``auto``, ``HOST:PORT`` or ``ray://HOST:PORT`` (Ray Client, which needs the
``ray[client]`` extra); anything else is refused before Ray sees it, and a ``HOST:PORT``
where nothing accepts a connection within ``CONNECT_TIMEOUT_S`` is refused at once (Ray
itself would retry for minutes).
"""

from __future__ import annotations

import importlib.util
import os
import re
import socket
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from flowmot.errors import InputError

BACKENDS = ("local", "ray")

#: How often Ray re-runs a task whose worker process died (a node lost, a worker killed).
RAY_MAX_RETRIES = 3

#: [s] how long a cluster address may take to accept a TCP connection.
CONNECT_TIMEOUT_S = 5.0

_ADDRESS = re.compile(r"^(?P<client>ray://)?(?P<host>[A-Za-z0-9._-]+|\[[0-9A-Fa-f:.]+\]):"
                      r"(?P<port>[0-9]{1,5})$")


@dataclass(frozen=True)
class Backend:
    """Where :func:`run_tasks` runs its units.

    Args:
        name: ``"local"`` or ``"ray"``.
        workers: parallel processes (local pool size, or the CPUs of a Ray started here).
        address: an existing Ray cluster (``"auto"``, ``"ray://host:10001"``, ``host:6379``);
            ``None`` starts a private one (``ray`` backend only).
    """

    name: str = "local"
    workers: int = 1
    address: str | None = None

    def __post_init__(self) -> None:
        if self.name not in BACKENDS:
            raise InputError(f"--backend must be one of {', '.join(BACKENDS)}, got {self.name!r}")
        if self.workers < 1:
            raise InputError(f"--workers must be >= 1, got {self.workers}")
        if self.address is not None and self.name != "ray":
            raise InputError("--address needs --backend ray")
        if self.address is not None and self.address != "auto":
            _parse_address(self.address)

    def check_reachable(self) -> None:
        """Refuse a ``HOST:PORT`` address where nothing accepts a TCP connection.

        Raises:
            InputError: ``--address ...: cannot connect (reason)``.
        """
        if self.address is None or self.address == "auto":
            return
        host, port, _ = _parse_address(self.address)
        try:
            socket.create_connection((host.strip("[]"), port), timeout=CONNECT_TIMEOUT_S).close()
        except OSError as error:
            reason = "timed out" if isinstance(error, TimeoutError) else (
                error.strerror or str(error))
            raise InputError(f"--address {self.address}: cannot connect to a Ray cluster "
                             f"there ({reason} within {CONNECT_TIMEOUT_S:g} s)") from None


def _parse_address(address: str) -> tuple[str, int, bool]:
    """``(host, port, is_client)`` of a ``[ray://]HOST:PORT`` address.

    Raises:
        InputError: not of that form, a port outside 1..65535, or a Ray Client address
            without the ``ray[client]`` extra installed.
    """
    match = _ADDRESS.match(address.strip())
    port = int(match["port"]) if match else 0
    if not match or not 1 <= port <= 65535:
        raise InputError(f"--address {address!r}: expected auto, HOST:PORT (e.g. "
                         "10.0.0.5:6379) or ray://HOST:PORT")
    client = match["client"] is not None
    if client and importlib.util.find_spec("grpc") is None:
        raise InputError(f"--address {address}: a ray:// address needs Ray Client: pip "
                         "install 'ray[client]' (or give the cluster's HOST:6379)")
    return match["host"], port, client


def run_tasks(fn: Callable[..., Any], tasks: Sequence[tuple], backend: Backend,
              on_done: Callable[[int, Any], None] | None = None) -> list[Any]:
    """``[fn(*task) for task in tasks]``, run on ``backend``; results in task order.

    ``on_done(index, result)`` is called in this process as each task finishes (feeds a
    progress bar). A task's exception is re-raised here; the other tasks' finished files
    stay on disk, so a rerun resumes.
    """
    done = on_done or (lambda index, result: None)
    if not tasks:
        return []
    if backend.name == "ray":
        return _run_ray(fn, tasks, backend, done)
    if backend.workers <= 1 or len(tasks) == 1:
        results = []
        for index, task in enumerate(tasks):
            results.append(fn(*task))
            done(index, results[-1])
        return results
    return _run_pool(fn, tasks, backend.workers, done)


def _run_pool(fn, tasks, workers, done) -> list[Any]:
    import multiprocessing as mp
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

    # spawn, not fork: forking a parent that already runs threads (torch, OpenMP, a notebook
    # kernel) can deadlock the children; the workers re-import the project (~2 s each).
    context = mp.get_context("spawn")
    results: list[Any] = [None] * len(tasks)
    with ProcessPoolExecutor(max_workers=min(workers, len(tasks)), mp_context=context,
                             initializer=die_with_parent, initargs=(os.getpid(),)) as pool:
        index_of = {pool.submit(fn, *task): i for i, task in enumerate(tasks)}
        pending = set(index_of)
        while pending:
            finished, pending = wait(pending, return_when=FIRST_COMPLETED)
            for future in finished:
                results[index_of[future]] = future.result()
                done(index_of[future], results[index_of[future]])
    return results


def die_with_parent(parent_pid: int) -> None:
    """Make this worker process end when its parent does (a pool initializer).

    A SIGKILLed parent cannot clean up, and pool workers would go on writing into the output
    folder as orphans. On Linux the kernel sends SIGTERM on the parent's death
    (``prctl(PR_SET_PDEATHSIG)``); if the parent died before that call, exit now.
    """
    import ctypes
    import signal
    import sys

    if sys.platform.startswith("linux"):
        pr_set_pdeathsig = 1
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(pr_set_pdeathsig, signal.SIGTERM, 0, 0, 0)
    if os.getppid() != parent_pid:
        os._exit(1)


def _run_ray(fn, tasks, backend: Backend, done) -> list[Any]:
    try:
        import ray
    except ImportError:  # pragma: no cover - ray is a dependency
        raise InputError("--backend ray needs Ray: pip install 'ray>=2.9'") from None
    started_here = not ray.is_initialized()
    reaper = None
    if started_here:
        backend.check_reachable()
        _init_ray(ray, backend)
        if backend.address is None:
            reaper = _start_reaper(ray)
    try:
        remote = ray.remote(max_retries=RAY_MAX_RETRIES, num_cpus=1)(_call)
        refs = [remote.remote(fn, *task) for task in tasks]
        index_of = {ref: i for i, ref in enumerate(refs)}
        results: list[Any] = [None] * len(tasks)
        pending = list(refs)
        while pending:
            finished, pending = ray.wait(pending, num_returns=1)
            for ref in finished:
                results[index_of[ref]] = ray.get(ref)  # re-raises the task's error
                done(index_of[ref], results[index_of[ref]])
        return results
    finally:
        if started_here:
            ray.shutdown()
        if reaper is not None:
            reaper.kill()
            reaper.wait()


def _call(fn: Callable[..., Any], *args: Any) -> Any:
    """The Ray task body: any picklable callable, builtins included."""
    return fn(*args)


def _init_ray(ray, backend: Backend) -> None:
    """Start (or connect to) Ray so that its workers import this very copy of the project."""
    import flowmot

    code_root = str(Path(flowmot.__file__).resolve().parents[1])
    path = os.pathsep.join(p for p in (code_root, os.environ.get("PYTHONPATH", "")) if p)
    runtime_env = {"env_vars": {"PYTHONPATH": path, "TQDM_DISABLE": "1"}}
    options: dict[str, Any] = {"runtime_env": runtime_env, "include_dashboard": False,
                               "log_to_driver": False, "configure_logging": False}
    if backend.address is None:
        options["num_cpus"] = backend.workers
    else:
        options["address"] = backend.address
    try:
        ray.init(**options)
    except ConnectionError as error:
        raise InputError(f"--address {backend.address}: no Ray cluster there ({error})") from None


def _start_reaper(ray) -> Any:
    """Start a watcher that kills the private Ray's processes if this process is killed.

    A SIGKILLed command cannot call ``ray.shutdown()``; Ray's GCS and raylet then exit by
    themselves, but the raylet's agents (dashboard and runtime-env agents) live on for
    about a minute. The watcher (a child process, Linux only) keeps the list of the Ray
    node's processes and their descendants, each with its start time, and once its parent
    is gone it SIGKILLs those still running (the start time rules out a reused pid).
    """
    import subprocess
    import sys

    if not sys.platform.startswith("linux") or not Path("/proc/self/stat").exists():
        return None
    node = getattr(getattr(ray, "_private", None), "worker", None)
    node = getattr(node, "_global_node", None)
    if node is None:
        return None
    pids = [str(info.process.pid) for infos in node.all_processes.values() for info in infos
            if getattr(info, "process", None) is not None]
    import flowmot

    code_root = str(Path(flowmot.__file__).resolve().parents[1])
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        p for p in (code_root, os.environ.get("PYTHONPATH", "")) if p)}
    return subprocess.Popen(
        [sys.executable, "-c", "import sys; from flowmot.backends import reap_orphans; "
         "reap_orphans(int(sys.argv[1]), [int(p) for p in sys.argv[2:]])",
         str(os.getpid()), *pids], env=env, stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def _start_time(pid: int) -> int | None:
    """A process's start time (clock ticks after boot, ``/proc/PID/stat`` field 22)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return None if fields[0] == "Z" else int(fields[19])


def _process_tree(roots: Sequence[int]) -> dict[int, int]:
    """``{pid: start time}`` of ``roots`` and all their live descendants (from /proc)."""
    parent_of = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                parent_of[int(entry.name)] = int(
                    (entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
    tree, frontier = set(), set(roots)
    while frontier:
        tree |= frontier
        frontier = {pid for pid, parent in parent_of.items() if parent in frontier} - tree
    return {pid: start for pid in tree if (start := _start_time(pid)) is not None}


def reap_orphans(parent_pid: int, roots: Sequence[int], poll_s: float = 1.0) -> None:
    """The watcher of :func:`_start_reaper`: follow ``roots``' process tree while
    ``parent_pid`` lives, then SIGKILL what of it still runs."""
    import signal
    import time

    known: dict[int, int] = {}
    while True:
        known.update(_process_tree(roots))
        if os.getppid() != parent_pid:
            break
        time.sleep(poll_s)
    for pid, start in known.items():
        if _start_time(pid) == start:
            try:
                os.kill(pid, signal.SIGKILL)
            except OSError:
                pass
