"""handbridge batch: the same outputs on Ray as in-process, resumable after a SIGKILL of
the driver, failures reported per item, clear refusals, and a Ray head by --address."""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from test_io_export_lerobot import make_capture

from handbridge.batch import BatchConfig, BatchError, plan, run_batch

REPO = Path(__file__).resolve().parents[1]
# the `ray` command of the Python running the tests (its venv need not be on PATH)
RAY_CLI = shutil.which(
    "ray", path=os.pathsep.join([str(Path(sys.executable).parent), os.environ.get("PATH", "")])
)
pytest.importorskip("pyarrow", reason="optional resource: pyarrow (the [datasets] extra)")
pytest.importorskip("av", reason="optional resource: PyAV (the [datasets] extra)")


def _has_ray() -> bool:
    try:
        import ray  # noqa: F401
    except ImportError:
        return False
    return True


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _tree(root: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()
    }


def _session_processes(sid: int) -> list[int]:
    """Processes of the session (process group tree) a test started, by session id."""
    pids = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                if os.getsid(int(entry.name)) == sid:
                    pids.append(int(entry.name))
            except OSError:
                continue
    return pids


def _kill_session(sid: int) -> None:
    for pid in _session_processes(sid):
        with contextlib.suppress(OSError):
            os.kill(pid, signal.SIGKILL)


@pytest.fixture(scope="module")
def captures(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    root = tmp_path_factory.mktemp("captures")
    paths = []
    for k in range(6):
        path = root / f"take{k}.mcap"
        make_capture(path, 5 + k % 3)
        paths.append(path)
    return paths


def _cli(*args: str, timeout: float = 600) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ, PYTHONPATH=str(REPO))
    return subprocess.run(
        [sys.executable, "-m", "handbridge", "batch", *args],
        capture_output=True, text=True, timeout=timeout, cwd=REPO, env=env, check=False,
    )  # fmt: skip


def test_refusals_before_any_work(tmp_path: Path, captures: list[Path]) -> None:
    with pytest.raises(BatchError, match="op 'fly' unknown"):
        plan("fly", captures, tmp_path)
    twin = tmp_path / "twin"
    twin.mkdir()
    shutil.copy(captures[0], twin / captures[0].name)
    with pytest.raises(BatchError, match="would both write"):
        plan("export", [captures[0], twin / captures[0].name], tmp_path / "out")
    with pytest.raises(BatchError, match="no items"):
        plan("export", [], tmp_path)
    port = _free_port()  # nothing listens there
    start = time.perf_counter()
    with pytest.raises(BatchError, match=r"cannot reach a Ray cluster|needs Ray"):
        run_batch("export", captures, tmp_path / "o", BatchConfig(address=f"127.0.0.1:{port}"))
    assert time.perf_counter() - start < 10, "an unreachable address fails within seconds"
    assert not (tmp_path / "o").exists()


def test_in_process_failures_and_rerun(tmp_path: Path, captures: list[Path]) -> None:
    bogus = tmp_path / "notes.mcap"
    bogus.write_text("not a capture")
    items = [*captures[:3], bogus, tmp_path / "missing.mcap"]
    out = tmp_path / "out"
    report = run_batch("export", items, out, BatchConfig(engine="in-process"))
    assert (report.count("done"), report.count("failed")) == (3, 2)
    errors = {Path(r.item).name: r.error for r in report.results if r.status == "failed"}
    assert "not a readable MCAP file" in errors["notes.mcap"]
    assert "does not exist" in errors["missing.mcap"]
    assert report.frames == sum(5 + k % 3 for k in range(3))
    assert "failed: " in report.table() and "frames/s" in report.table()
    assert sorted(p.name for p in out.iterdir()) == [f"take{k}.lerobot" for k in range(3)]
    again = run_batch("export", items, out, BatchConfig(engine="in-process"))
    assert (again.count("skipped"), again.count("done"), again.count("failed")) == (3, 0, 2)


@pytest.mark.skipif(not _has_ray(), reason="optional resource: ray (the [batch] extra)")
def test_ray_outputs_equal_a_sequential_run_bit_for_bit(
    tmp_path: Path, captures: list[Path]
) -> None:
    seq = run_batch("export", captures, tmp_path / "seq", BatchConfig(engine="in-process"))
    par = run_batch("export", captures, tmp_path / "par", BatchConfig(workers=2))
    assert par.engine == "ray (local, 2 CPUs)" and par.count("done") == len(captures)
    assert len({r.worker for r in par.results}) == 2, "two workers took part"
    assert seq.frames == par.frames
    assert _tree(tmp_path / "seq") == _tree(tmp_path / "par")


def test_sigkill_of_the_driver_then_rerun_finishes_the_rest(
    tmp_path: Path, captures: list[Path]
) -> None:
    out = tmp_path / "out"
    env = dict(os.environ, PYTHONPATH=str(REPO))
    items = [str(c) for c in captures]
    driver = subprocess.Popen(
        [sys.executable, "-m", "handbridge", "batch", "export", *items, "--out", str(out),
         "--workers", "1", "--quiet"],
        cwd=REPO, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        start_new_session=True,
    )  # fmt: skip
    try:
        deadline = time.monotonic() + 240
        while time.monotonic() < deadline and driver.poll() is None:
            if len([p for p in out.glob("*.lerobot")]) >= 2:
                break
            time.sleep(0.05)
        assert driver.poll() is None, "the batch ended before it could be killed"
        os.kill(driver.pid, signal.SIGKILL)
        driver.wait(timeout=30)
    finally:
        _kill_session(driver.pid)  # the local Ray instance it started, if any
    finished = {p.name: p.stat().st_mtime_ns for p in out.glob("*.lerobot")}
    assert 2 <= len(finished) < len(captures)
    for name in finished:
        assert json.loads((out / name / "meta" / "info.json").read_text())["total_episodes"] == 1
    rerun = _cli("export", *items, "--out", str(out), "--workers", "1", "--json")
    assert rerun.returncode == 0, rerun.stderr[-2000:]
    report = json.loads(rerun.stdout)
    assert report["skipped"] == len(finished) and report["done"] == len(captures) - len(finished)
    assert {
        p.name: p.stat().st_mtime_ns for p in out.glob("*.lerobot") if p.name in finished
    } == finished
    assert sorted(p.name for p in out.iterdir()) == sorted(f"take{k}.lerobot" for k in range(6))


@pytest.mark.skipif(RAY_CLI is None or not _has_ray(), reason="optional resource: ray")
def test_address_of_a_ray_head_started_here(tmp_path: Path, captures: list[Path]) -> None:
    port = _free_port()
    env = dict(os.environ, PYTHONPATH=str(REPO), RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER="0")  # loopback
    head = subprocess.Popen(
        [str(RAY_CLI), "start", "--head", "--block", "--node-ip-address", "127.0.0.1",
         "--port", str(port), "--num-cpus", "2", "--include-dashboard", "false",
         "--disable-usage-stats"],
        env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True,
    )  # fmt: skip
    try:
        deadline = time.monotonic() + 180
        while time.monotonic() < deadline:  # the head is up when `ray status` answers
            status = subprocess.run(
                [str(RAY_CLI), "status", "--address", f"127.0.0.1:{port}"],
                capture_output=True, text=True, timeout=60, env=env, check=False,
            )  # fmt: skip
            if status.returncode == 0 and "CPU" in status.stdout:
                break
            time.sleep(1)
        done = _cli("export", *map(str, captures[:3]), "--out", str(tmp_path / "o"),
                    "--address", f"127.0.0.1:{port}", "--json")  # fmt: skip
        assert done.returncode == 0, done.stderr[-3000:]
        report = json.loads(done.stdout)
        assert report["engine"] == f"ray (127.0.0.1:{port})" and report["done"] == 3
    finally:
        head.send_signal(signal.SIGTERM)
        try:
            head.wait(timeout=30)
        except subprocess.TimeoutExpired:
            head.kill()
        _kill_session(head.pid)
    assert not _session_processes(head.pid)


class _Ref:
    def __init__(self, worker: _FakeWorker, index: int) -> None:
        self.worker, self.index = worker, index


class _FakeWorker:
    """Runs its calls in order; a call on ``crash`` kills it, and the calls queued behind
    fail too, until a call submitted after the driver saw the death (a restarted worker)."""

    def __init__(self, crash: str) -> None:
        self.crash = crash
        self.calls: list[tuple[str, int]] = []  # (item, generation of the worker)
        self.generation = 0
        self.dead: int | None = None
        self.run = self

    def remote(self, op: str, item: str, out_dir: str, options: object) -> _Ref:
        if self.dead is not None and self.dead == self.generation:
            self.generation += 1  # restarted
        self.calls.append((item, self.generation))
        return _Ref(self, len(self.calls) - 1)

    def result(self, index: int) -> object:
        from handbridge.batch import ItemResult

        item, generation = self.calls[index]
        if self.crash in [it for it, g in self.calls[: index + 1] if g == generation]:
            self.dead = generation  # it died on the crash item, this call or an earlier one
            raise RuntimeError("The actor died unexpectedly")
        return ItemResult(item, f"{item}.out", "done", frames=1)


class _FakeRay:
    def wait(self, refs: list[_Ref], num_returns: int = 1) -> tuple[list[_Ref], list[_Ref]]:
        return refs[:1], refs[1:]

    def get(self, ref: _Ref) -> object:
        return ref.worker.result(ref.index)


def test_a_worker_that_dies_fails_its_item_and_the_queued_ones_go_on() -> None:
    from handbridge.batch.runner import QUEUE_DEPTH, _on_ray

    assert QUEUE_DEPTH == 2  # item b waits behind the crashing item a
    worker = _FakeWorker(crash="a")
    items = ["a", "b", "c", "d"]
    results = list(_on_ray(_FakeRay(), [worker], "replay", items, "/tmp/o", BatchConfig()))
    status = {Path(r.item).name: r.status for r in results}
    assert status == {"a": "failed", "b": "done", "c": "done", "d": "done"}
    failed = next(r for r in results if r.status == "failed")
    assert "the worker running it died (RuntimeError: The actor died" in failed.error
    assert [item for item, _ in worker.calls].count("b") == 2  # queued behind a, run again


def test_warm_up_writes_nothing_and_leaves_bad_items_to_their_task(
    tmp_path: Path, captures: list[Path]
) -> None:
    from handbridge.batch import TaskOptions
    from handbridge.batch.tasks import warm_up

    before = sorted(p.name for p in captures[0].parent.iterdir())
    for op in ("track", "replay", "export"):
        assert warm_up(op, str(captures[0])) >= 0.0
        assert warm_up(op, str(tmp_path / "missing.mcap")) >= 0.0  # no raise
    assert warm_up("retarget", "unused", TaskOptions(robot="allegro")) > 0.0
    assert sorted(p.name for p in captures[0].parent.iterdir()) == before
    assert not list(tmp_path.iterdir())


def test_workers_whose_warm_up_crashes_are_a_clear_error() -> None:
    from handbridge.batch.runner import _start_workers

    class FakeRay:
        killed = 0

        def cluster_resources(self) -> dict[str, float]:
            return {"CPU": 2.0}

        def remote(self, *args: object) -> FakeRay:  # ray.remote, Actor.remote, .ready.remote
            return self

        def options(self, **kw: object) -> FakeRay:
            return self

        @property
        def ready(self) -> FakeRay:
            return self

        def wait(self, refs: list[object], **kw: object) -> tuple[list[object], list[object]]:
            return refs, []

        def get(self, refs: object) -> object:
            raise RuntimeError("The actor died\nModuleNotFoundError: No module named 'x'")

        def kill(self, worker: object) -> None:
            FakeRay.killed += 1

    with pytest.raises(BatchError, match=r"workers did not start .*No module named 'x'"):
        _start_workers(FakeRay(), "replay", "a.mcap", BatchConfig(workers=2), items=3)
    assert FakeRay.killed == 2


def test_workers_start_with_few_malloc_arenas(monkeypatch: pytest.MonkeyPatch) -> None:
    from handbridge.batch.runner import MALLOC_ARENAS, _worker_env

    monkeypatch.delenv("MALLOC_ARENA_MAX", raising=False)
    assert _worker_env()["MALLOC_ARENA_MAX"] == str(MALLOC_ARENAS)
    monkeypatch.setenv("MALLOC_ARENA_MAX", "4")  # the user's own setting is kept
    assert _worker_env()["MALLOC_ARENA_MAX"] == "4"
