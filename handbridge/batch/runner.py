"""Many independent items on Ray (a local instance by default, or a cluster by address).

`run_batch` plans the outputs (an item whose output exists is skipped: a rerun after a
crash or a SIGKILL does only what is missing), then starts ``workers`` long-lived Ray
actors (one CPU and ``memory_mb`` each) that warm up once, before the clock starts
(`handbridge.batch.tasks.warm_up`: imports, models, the numba kernels from the disk
cache; 5 s of the first item's 5.4 s on this machine), streams the items to them, two at
a time each (`run_item`, no retries; a worker keeps the loop parts a capture's set-up
needs, `LoopCache`, and builds only fresh stages per item), and collects the results as
they finish. The wall time ends at the last result; stopping the workers and the local
instance after it (1.7-1.9 s here) is reported apart, as the start-up is. A
failing item comes back with its error; the others go on. Without Ray installed the same
tasks run one after the other in this process, and the result says so.

A local instance is always a new one (never another user's cluster found running) and
talks over 127.0.0.1 only. Its workers import handbridge from the same place as the
driver and get its robot-model and GL settings (``MENAGERIE_ROOT``, ``MUJOCO_GL``) and
one thread per compute pool each (numba, OpenMP, BLAS, OpenCV: a worker's share is one
CPU, and more threads would only take the other workers' cores); on a cluster,
handbridge must be installed on its nodes. Ray runs its workers at nice 15: on a machine
busy with other work they get what that leaves.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import socket
import statistics
import sys
import time
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from handbridge.batch.tasks import (
    OPS,
    ItemResult,
    LoopCache,
    TaskOptions,
    limit_threads,
    output_path,
    run_item,
    warm_up,
)
from handbridge.errors import ConfigError, HandbridgeError, check_at_least

Engine = Literal["ray", "in-process"]
CONNECT_TIMEOUT = 3.0
"""Seconds to wait for a cluster address to accept a connection before giving up [s]."""
FORWARDED_ENV: tuple[str, ...] = (
    "MENAGERIE_ROOT",
    "MUJOCO_GL",
    "NUMBA_CACHE_DIR",
    "HANDBRIDGE_CACHE",
    "XDG_CACHE_HOME",
)


class BatchError(HandbridgeError):
    """A batch cannot start (bad op, duplicate outputs, Ray unreachable or missing)."""


@dataclass(frozen=True)
class BatchConfig:
    """How a batch runs."""

    workers: int = 2
    """Worker processes (Ray actors, one CPU each: the CPUs of the local instance; on a
    cluster, no more than it has)."""
    address: str | None = None
    """Ray cluster address (``HOST:PORT`` of its head, ``ray://HOST:PORT`` or ``auto``);
    None: start a local instance for this batch and stop it afterwards."""
    engine: Engine | None = None
    """Force "ray" or "in-process"; None: Ray when it is installed."""
    memory_mb: int = 2048
    """Memory each task reserves on Ray's scheduler [MiB] (no more tasks than fit)."""
    options: TaskOptions = field(default_factory=TaskOptions)
    """Settings of the tasks themselves."""

    def __post_init__(self) -> None:
        check_at_least(self.workers, 1, "workers")
        if self.engine not in (None, "ray", "in-process"):
            raise ConfigError(f"engine {self.engine!r} unknown; valid: 'ray', 'in-process'")
        check_at_least(self.memory_mb, 64, "memory_mb", "MiB")


@dataclass(frozen=True)
class BatchReport:
    """What a batch did."""

    op: str
    engine: str
    """"ray (local, N CPUs)", "ray (ADDRESS)" or "in-process (Ray not installed)"."""
    results: tuple[ItemResult, ...]
    wall: float
    """Seconds from the first task submitted to the last result [s]."""
    startup: float
    """Seconds spent starting or joining Ray and warming the workers up [s]."""
    warm_up: float = 0.0
    """Of ``startup``, the longest warm-up of a worker (`warm_up`) [s]."""
    teardown: float = 0.0
    """Seconds after the last result spent stopping the workers and the local Ray
    instance (not in ``wall``) [s]."""

    def count(self, status: str) -> int:
        """Items with this status ("done", "skipped", "failed")."""
        return sum(r.status == status for r in self.results)

    @property
    def frames(self) -> int:
        """Frames processed by the items done now."""
        return sum(r.frames for r in self.results if r.status == "done")

    @property
    def fps(self) -> float:
        """Frames per second of wall time [1/s]."""
        return self.frames / self.wall if self.wall > 0 else 0.0

    def table(self) -> str:
        """The summary table printed after a batch."""
        seconds = sorted(r.seconds for r in self.results if r.status != "skipped")
        median = statistics.median(seconds) if seconds else 0.0
        p95 = seconds[min(len(seconds) - 1, round(0.95 * (len(seconds) - 1)))] if seconds else 0.0
        workers = {r.worker for r in self.results if r.status != "skipped"}
        rss = [r.peak_rss_mb for r in self.results if r.status != "skipped"]
        lines = [
            f"batch {self.op} on {self.engine}",
            f"  {'items':>6} {'done':>5} {'skipped':>7} {'failed':>6} {'frames':>7} "
            f"{'wall s':>7} {'frames/s':>8} {'item s median':>13} {'p95':>6} {'workers':>7} "
            f"{'peak RSS MiB':>12}",
            f"  {len(self.results):>6} {self.count('done'):>5} {self.count('skipped'):>7} "
            f"{self.count('failed'):>6} {self.frames:>7} {self.wall:>7.1f} {self.fps:>8.2f} "
            f"{median:>13.2f} {p95:>6.2f} {len(workers):>7} {max(rss, default=0.0):>12.0f}",
        ]
        if self.startup > 0:
            lines.append(
                f"  start-up {self.startup:.1f} s (Ray, and the workers' warm-up: "
                f"{self.warm_up:.1f} s of it) and shut-down {self.teardown:.1f} s, not in the "
                "wall time"
            )
        for r in self.results:
            if r.status == "failed":
                lines.append(f"  failed: {r.item}: {r.error}")
        return "\n".join(lines)


def _check_reachable(address: str) -> None:
    if address == "auto":
        return
    target = address.removeprefix("ray://")
    host, sep, port = target.rpartition(":")
    if not sep or not port.isdigit() or not host:
        raise BatchError(f"Ray address {address!r} must be HOST:PORT (or ray://HOST:PORT, auto)")
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=CONNECT_TIMEOUT):
            pass
    except OSError as exc:
        raise BatchError(
            f"cannot reach a Ray cluster at {address!r} ({exc.strerror or exc}); start one "
            "with `ray start --head`, or leave out --address for a local instance"
        ) from None


def plan(op: str, items: Sequence[str | Path], out_dir: str | Path) -> list[tuple[str, Path]]:
    """(item, output) pairs; refuses an unknown op or two items with one output."""
    if op not in OPS:
        raise BatchError(f"batch op {op!r} unknown; valid: {', '.join(OPS)}")
    if not items:
        raise BatchError("no items given")
    seen: dict[Path, str] = {}
    pairs = []
    for item in items:
        out = output_path(op, item, out_dir)
        if out in seen:
            raise BatchError(
                f"items {seen[out]!r} and {str(item)!r} would both write {str(out)!r}; "
                "rename one or run them in separate batches"
            )
        seen[out] = str(item)
        pairs.append((str(item), out))
    return pairs


LOOPBACK_ENV = "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"
"""Set to 0 before Ray is imported, Ray keeps its own traffic on 127.0.0.1 (otherwise it
replaces a loopback address by the machine's network address)."""


def _is_loopback(address: str | None) -> bool:
    if address is None:
        return True
    host = address.removeprefix("ray://").rpartition(":")[0].strip("[]")
    return host in ("127.0.0.1", "localhost", "::1")


def _ray(loopback: bool) -> Any:
    if loopback and "ray" not in sys.modules:
        os.environ.setdefault(LOOPBACK_ENV, "0")
    try:
        import ray
    except ImportError:
        return None
    return ray


WORKER_THREADS = 1
"""Threads each worker's compute pools get: its CPU share (each actor holds one CPU)."""
THREAD_ENV: tuple[str, ...] = (
    "NUMBA_NUM_THREADS",
    "OMP_NUM_THREADS",
    "OPENBLAS_NUM_THREADS",
    "MKL_NUM_THREADS",
)
"""The pools sized by the environment a worker starts with (OpenCV's by `limit_threads`)."""
MALLOC_ARENAS = 2
"""glibc malloc arenas a worker starts with (``MALLOC_ARENA_MAX``, unless set already). A
worker runs its items on more than one thread, and with glibc's default (8 per core) each
thread's arena keeps its own high-water mark: on 30-frame replays one worker's peak RSS
grew 600 -> 1134 MiB over 20 items with the default and 588 -> 651 MiB with 2."""


def _worker_env() -> dict[str, str]:
    import handbridge

    root = str(Path(handbridge.__file__).resolve().parent.parent)
    path = os.pathsep.join(p for p in (root, os.environ.get("PYTHONPATH", "")) if p)
    one = str(WORKER_THREADS)
    env = {"PYTHONPATH": path, **{name: one for name in THREAD_ENV}}
    env["MALLOC_ARENA_MAX"] = os.environ.get("MALLOC_ARENA_MAX", str(MALLOC_ARENAS))
    env.update({k: os.environ[k] for k in FORWARDED_ENV if k in os.environ})
    return env


def run_batch(
    op: str,
    items: Sequence[str | Path],
    out_dir: str | Path,
    config: BatchConfig | None = None,
    progress: Callable[[ItemResult], None] | None = None,
) -> BatchReport:
    """Run ``op`` on every item whose output under ``out_dir`` is missing.

    Args:
        op: one of `OPS`.
        items: inputs (captures, pose files), one task each.
        out_dir: output folder (created).
        config: workers, Ray address, engine.
        progress: called with each result as it arrives (skipped items first).

    Raises:
        BatchError: unknown op, no items, two items with one output, an unreachable
            address (within `CONNECT_TIMEOUT` seconds), Ray asked for but missing.
    """
    config = config or BatchConfig()
    pairs = plan(op, items, out_dir)
    ray = _ray(_is_loopback(config.address)) if config.engine != "in-process" else None
    if config.engine == "ray" and ray is None:
        raise BatchError(
            "engine 'ray' asked for, but Ray is not installed: pip install 'handbridge[batch]'"
        )
    if config.address is not None:
        if ray is None:
            raise BatchError(
                f"--address {config.address!r} needs Ray, which is not installed: "
                "pip install 'handbridge[batch]'"
            )
        _check_reachable(config.address)
    Path(out_dir).mkdir(parents=True, exist_ok=True)
    results: list[ItemResult] = []
    todo = []
    for item, out in pairs:
        if out.exists():
            result = ItemResult(item, str(out), "skipped")
            results.append(result)
            if progress:
                progress(result)
        else:
            for stale in out.parent.glob(f".{out.name}.part-*"):  # left by a killed run
                if stale.is_dir():
                    shutil.rmtree(stale, ignore_errors=True)
                else:
                    stale.unlink(missing_ok=True)
            todo.append(item)
    if ray is None:
        engine = "in-process (Ray not installed)" if config.engine is None else "in-process"
        start = time.perf_counter()
        for result in _in_process(op, todo, str(out_dir), config.options):
            results.append(result)
            if progress:
                progress(result)
        return BatchReport(op, engine, tuple(results), time.perf_counter() - start, 0.0)
    t0 = time.perf_counter()
    started_here = not ray.is_initialized()
    if started_here:
        _init_ray(ray, config)
    engine = f"ray ({config.address})" if config.address else f"ray (local, {config.workers} CPUs)"
    workers: list[Any] = []
    warm = 0.0
    try:
        if todo:
            workers, warm = _start_workers(ray, op, todo[0], config, len(todo))
        startup = time.perf_counter() - t0
        start = time.perf_counter()
        for result in _on_ray(ray, workers, op, todo, str(out_dir), config):
            results.append(result)
            if progress:
                progress(result)
        end = time.perf_counter()
    finally:
        for w in workers:
            ray.kill(w)
        if started_here:
            ray.shutdown()
    teardown = time.perf_counter() - end
    return BatchReport(op, engine, tuple(results), end - start, startup, warm, teardown)


def _in_process(
    op: str, items: Sequence[str], out_dir: str, options: TaskOptions
) -> Iterator[ItemResult]:
    loops = LoopCache()
    for item in items:
        yield run_item(op, item, out_dir, options, loops)


@contextlib.contextmanager
def _environment(env: dict[str, str]) -> Iterator[None]:
    """``env`` in this process's environment for the block, then as it was."""
    saved = {k: os.environ.get(k) for k in env}
    os.environ.update(env)
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _init_ray(ray: Any, config: BatchConfig) -> None:
    kwargs: dict[str, Any] = {
        "include_dashboard": False,
        "log_to_driver": False,
        "logging_level": "ERROR",
        "configure_logging": True,
    }
    env = _worker_env()
    if config.address is None:  # "local": a new instance, never a cluster found running
        # Its raylet, started now, and the workers it starts inherit the environment: a
        # runtime_env instead makes each worker wait for Ray's runtime-env agent (14 s
        # more before two workers were ready here) and not take the idle ones Ray
        # starts with the instance.
        kwargs.update(address="local", num_cpus=config.workers, object_store_memory=256 * 2**20)
    else:
        kwargs.update(address=config.address, runtime_env={"env_vars": env})
    try:
        with _environment(env if config.address is None else {}):
            ray.init(**kwargs)
    except (ConnectionError, RuntimeError, ValueError) as exc:
        raise BatchError(f"Ray did not start ({type(exc).__name__}: {exc})") from None
    deadline = time.monotonic() + 30.0
    while ray.cluster_resources().get("CPU", 0) < 1:  # a head whose node is still joining
        if time.monotonic() > deadline:
            ray.shutdown()
            raise BatchError(f"the Ray cluster at {config.address!r} has no CPU to run tasks on")
        time.sleep(0.2)


class _Worker:
    """One batch worker, a Ray actor for the whole batch: it warms up once (`warm_up`:
    modules, models, compiled kernels), then runs item after item, so no task pays for
    a process, an import, a kernel load or (`LoopCache`) a robot model load, and no item
    waits for a worker lease. Its OpenCV pool gets `WORKER_THREADS` threads, its CPU
    share."""

    def __init__(self, op: str, warm_item: str, options: TaskOptions) -> None:
        limit_threads(WORKER_THREADS)
        self._loops = LoopCache()
        self._warm = warm_up(op, warm_item, options, self._loops)

    def ready(self) -> tuple[int, float]:
        """(process id, seconds the warm-up took [s])."""
        return os.getpid(), self._warm

    def run(self, op: str, item: str, out_dir: str, options: TaskOptions) -> ItemResult:
        """`run_item` in this worker."""
        return run_item(op, item, out_dir, options, self._loops)


QUEUE_DEPTH = 2
"""Items handed to a worker at a time: the next one waits in its queue while it runs one,
so it never idles for the round trip to the driver."""
READY_TIMEOUT = 600.0
"""Seconds the workers may take to start and warm up before the batch gives up [s]."""


def _start_workers(
    ray: Any, op: str, warm_item: str, config: BatchConfig, items: int
) -> tuple[list[Any], float]:
    """``config.workers`` warmed-up workers (no more than the cluster's CPUs) and the
    longest warm-up [s]; each may be restarted once per item (an item that kills its
    worker fails, the next one goes on)."""
    cpus = int(ray.cluster_resources().get("CPU", 1))
    count = max(1, min(config.workers, cpus, items))
    actor = ray.remote(_Worker).options(
        num_cpus=1, memory=config.memory_mb * 2**20, max_restarts=items, max_task_retries=0
    )
    workers = [actor.remote(op, warm_item, config.options) for _ in range(count)]
    ready, pending = ray.wait(
        [w.ready.remote() for w in workers], num_returns=count, timeout=READY_TIMEOUT
    )
    if pending:
        for w in workers:
            ray.kill(w)
        raise BatchError(
            f"{len(ready)} of {count} Ray workers started within {READY_TIMEOUT:.0f} s (each "
            f"needs 1 CPU and {config.memory_mb} MiB; the cluster has "
            f"{ray.available_resources()}); ask for fewer --workers"
        )
    try:
        warm = max(seconds for _, seconds in ray.get(ready))
    except Exception as exc:  # a worker whose warm-up crashed
        for w in workers:
            ray.kill(w)
        first = str(exc).strip().splitlines()[-1] if str(exc).strip() else ""
        raise BatchError(
            f"the Ray workers did not start ({type(exc).__name__}: {first}); is handbridge "
            "importable on the workers?"
        ) from None
    return workers, warm


def _on_ray(
    ray: Any, workers: list[Any], op: str, items: Sequence[str], out_dir: str, config: BatchConfig
) -> Iterator[ItemResult]:
    """Stream the items to the workers, `QUEUE_DEPTH` at a time each, and yield each
    result as it arrives. A worker that dies fails the item it was running; the items
    queued behind it go to the restarted worker (once)."""
    queue = deque(items)
    owner: dict[Any, tuple[int, str]] = {}  # result ref -> (worker, item)
    queued: list[deque[Any]] = [deque() for _ in workers]  # per worker, in order
    requeued: set[str] = set()

    def feed(w: int) -> None:
        while queue and len(queued[w]) < QUEUE_DEPTH:
            item = queue.popleft()
            ref = workers[w].run.remote(op, item, out_dir, config.options)
            owner[ref] = (w, item)
            queued[w].append(ref)

    def died(item: str, exc: Exception) -> ItemResult:
        message = f"the worker running it died ({type(exc).__name__}: {exc})"
        out = output_path(op, item, out_dir)
        return ItemResult(item, str(out), "failed", error=message.splitlines()[0])

    for w in range(len(workers)):
        feed(w)
    while owner:
        done, _ = ray.wait(list(owner), num_returns=1)
        w = owner[done[0]][0]
        try:
            result = ray.get(done[0])
        except Exception:  # the worker died (killed, out of memory)
            # Its calls end in order: what finished before it died, what it died on,
            # then the ones still queued (they never ran).
            culprit = True
            for ref in list(queued[w]):
                w_item = owner.pop(ref)[1]
                try:
                    yield ray.get(ref)
                except Exception as err:
                    if culprit or w_item in requeued:
                        yield died(w_item, err)
                        culprit = False
                    else:
                        requeued.add(w_item)
                        queue.appendleft(w_item)
            queued[w].clear()
        else:
            owner.pop(done[0])
            queued[w].remove(done[0])
            yield result
        feed(w)


def progress_printer(total: int, quiet: bool = False) -> Callable[[ItemResult], None]:
    """A progress callback: a tqdm bar on stderr (or nothing when ``quiet``)."""
    if quiet:
        return lambda result: None
    from tqdm import tqdm

    bar = tqdm(total=total, unit="item", file=sys.stderr)

    def update(result: ItemResult) -> None:
        bar.update(1)
        bar.set_postfix_str(f"{result.status} {Path(result.item).name}")
        if bar.n >= total:
            bar.close()

    return update


__all__ = [
    "CONNECT_TIMEOUT",
    "BatchConfig",
    "BatchError",
    "BatchReport",
    "Engine",
    "plan",
    "progress_printer",
    "run_batch",
]
