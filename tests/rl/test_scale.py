"""map_tasks: Ray and in-process give identical results; errors and the no-Ray path."""

from __future__ import annotations

import pytest

pytest.importorskip("d3rlpy")

import json
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import d3rlpy
import numpy as np

from o2o_select.core.errors import O2OError
from o2o_select.rl.envs import make_env
from o2o_select.rl.pool import META, PRETRAINED, env_action_bounds, pretrain
from o2o_select.rl.scale import GraphTask, ScaleConfig, map_tasks, run_graph


@pytest.fixture(scope="module")
def ray_scale() -> Iterator[ScaleConfig]:
    """Two local Ray workers (started by the first map_tasks), shut down afterwards."""
    pytest.importorskip("ray")
    yield ScaleConfig(workers=2)
    import ray

    if ray.is_initialized():
        ray.shutdown()


@pytest.fixture(scope="module")
def buffer_path(tmp_path_factory: pytest.TempPathFactory, pendulum_ds: Any) -> str:
    p = tmp_path_factory.mktemp("scale") / "d.d3buf"
    with p.open("w+b") as f:
        pendulum_ds.dump(f)
    return str(p)


def _tasks(
    tiny_spec: Any, buffer_path: str, out_dir: Path, steps: tuple[int, int] = (20, 20)
) -> list[dict[str, Any]]:
    bounds = env_action_bounds(make_env("Pendulum-v1"))
    specs = [tiny_spec("iql", "IQL"), tiny_spec("rebrac", "ReBRAC")]
    return [
        dict(
            spec=s,
            dataset=buffer_path,
            n_steps=n,
            out_dir=str(out_dir),
            seed=k,
            action_bounds=bounds,
        )
        for k, (s, n) in enumerate(zip(specs, steps, strict=True))
    ]


@pytest.mark.slow
def test_ray_matches_in_process(
    ray_scale: ScaleConfig, tiny_spec: Any, buffer_path: str, tmp_path: Path, pendulum_ds: Any
) -> None:
    here = map_tasks(
        pretrain,
        _tasks(tiny_spec, buffer_path, tmp_path / "a"),
        ScaleConfig(workers=1),
        progress=False,
    )
    there = map_tasks(
        pretrain, _tasks(tiny_spec, buffer_path, tmp_path / "b"), ray_scale, progress=False
    )
    assert [r.name for r in here] == [r.name for r in there] == ["iql", "rebrac"]
    assert not any(r.skipped for r in here + there)
    obs = np.stack([np.asarray(e.observations[0], np.float32) for e in pendulum_ds.episodes])
    for name in ("iql", "rebrac"):
        a = d3rlpy.load_learnable(str(tmp_path / "a" / name / PRETRAINED), device="cpu:0")
        b = d3rlpy.load_learnable(str(tmp_path / "b" / name / PRETRAINED), device="cpu:0")
        act = a.predict(obs)
        np.testing.assert_array_equal(act, b.predict(obs))
        np.testing.assert_array_equal(a.predict_value(obs, act), b.predict_value(obs, act))
        ma, mb = (json.loads((tmp_path / d / name / META).read_text()) for d in ("a", "b"))
        ma.pop("wall_s"), mb.pop("wall_s")
        assert ma == mb


@pytest.mark.slow
def test_user_error_in_task_is_reraised(
    ray_scale: ScaleConfig, tiny_spec: Any, buffer_path: str, tmp_path: Path
) -> None:
    msg = "pretraining steps must be a positive integer, got 0"
    for scale in (ScaleConfig(workers=1), ray_scale):
        with pytest.raises(O2OError, match=msg):
            map_tasks(
                pretrain,
                _tasks(tiny_spec, buffer_path, tmp_path, steps=(0, 0)),
                scale,
                progress=False,
            )


def _passes_without_ray(code: str) -> None:
    """``code`` runs in a fresh interpreter, its asserts hold, and it never imported Ray."""
    code += "import sys\nassert 'ray' not in sys.modules, 'ray was imported'\n"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr


def test_one_worker_never_imports_ray() -> None:
    code = (
        "import sys\n"
        "from o2o_select.rl.scale import ScaleConfig, map_tasks\n"
        "kw = [{'a': 1}, {'b': 2}]\n"
        "assert map_tasks(dict, kw, ScaleConfig(workers=1), progress=False) == kw\n"
        "assert map_tasks(dict, kw[:1], ScaleConfig(workers=4), progress=False) == kw[:1]\n"
        "assert map_tasks(dict, [], ScaleConfig(workers=4)) == []\n"
    )
    _passes_without_ray(code)


def test_a_lone_graph_task_runs_here_single_threaded_without_ray() -> None:
    """A graph of one task (a bank's assembly left to redo) starts no local Ray: it runs in
    this process with one torch thread, as a Ray worker would, and the thread count is
    restored after, also when the task fails."""
    code = (
        "import os, sys, torch\n"
        "from o2o_select.core.errors import O2OError\n"
        "from o2o_select.rl.scale import GraphTask, ScaleConfig, run_graph\n"
        "torch.set_num_threads(2)\n"
        "def seen(): return (os.getpid(), torch.get_num_threads())\n"
        "def bad(): raise O2OError('refused')\n"
        "res = run_graph([GraphTask('a', 'assemble', seen, {})], ScaleConfig(workers=4),\n"
        "                progress=False)\n"
        "assert res.results == {'a': (os.getpid(), 1)} and not res.failed, res\n"
        "res = run_graph([GraphTask('b', 'assemble', bad, {})], ScaleConfig(workers=4),\n"
        "                progress=False)\n"
        "assert res.failed == {'b': 'refused'}, res\n"
        "assert torch.get_num_threads() == 2\n"
    )
    _passes_without_ray(code)


_LISTENERS = r"""
import os, subprocess, sys
import ray
from o2o_select.rl.scale import ScaleConfig, _ray_init

def family(pid):
    out = {pid}
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                ppid = int(open(f"/proc/{d}/stat").read().rsplit(")", 1)[1].split()[1])
            except OSError:
                continue
            if ppid == pid:
                out |= family(int(d))
    return out

_ray_init(ScaleConfig(workers=1))
wpid = ray.get(ray.remote(lambda: os.getpid()).remote())
pids = family(os.getpid()) | {wpid}
ss = subprocess.run(["ss", "-ltnpH"], capture_output=True, text=True).stdout
for line in ss.splitlines():
    if any(f"pid={p}," in line for p in pids):
        print(line.split()[3])
print("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER" in os.environ)
ray.shutdown()
"""


def test_local_ray_listens_on_loopback_only(tmp_path: Path) -> None:
    """Nothing a local Ray starts listens on 0.0.0.0, * or a routable address."""
    import shutil

    pytest.importorskip("ray")
    if shutil.which("ss") is None:
        pytest.skip("needs ss (iproute2)")
    res = subprocess.run(
        [sys.executable, "-c", _LISTENERS], capture_output=True, text=True, timeout=180
    )
    assert res.returncode == 0, res.stderr[-2000:]
    *addrs, leaked = res.stdout.split()
    assert addrs, res.stdout
    loopback = ("127.", "[::ffff:127.", "[::1]")
    assert [a for a in addrs if not a.startswith(loopback)] == []
    assert leaked == "False"  # the start-up setting does not outlive ray.init


def test_a_task_imports_d3rlpy_quietly() -> None:
    """A worker's task imports d3rlpy with the legacy-gym banner kept out of the terminal
    (Ray forwards each worker's stderr)."""
    banner = "Gym has been unmaintained"
    r = subprocess.run(
        [sys.executable, "-c", "import d3rlpy"], capture_output=True, text=True, timeout=120
    )
    assert banner in r.stderr  # the banner this guards against
    code = (
        "import sys\nfrom o2o_select.rl.scale import _call\n"
        "assert _call(dict, {'a': 1}) == (True, {'a': 1})\n"
        "assert 'd3rlpy' in sys.modules\nimport d3rlpy\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and banner not in r.stderr, r.stderr[-500:]


@pytest.mark.slow
def test_longest_first_keeps_results_in_input_order(ray_scale: ScaleConfig) -> None:
    kw = [{"k": k} for k in range(5)]
    assert map_tasks(dict, kw, ray_scale, progress=False, costs=[1.0, 5.0, 2.0, 5.0, 0.5]) == kw
    with pytest.raises(ValueError, match="costs has 2 entries for 5 tasks"):
        map_tasks(dict, kw, ray_scale, progress=False, costs=[1.0, 2.0])


def _graph(log: Path) -> list[GraphTask]:
    """a1 -> a2 (a later stage) beside four long independent tasks, and c1 (fails) -> c2.

    d0, a later-stage task with nothing to wait for, comes first, as when the
    first pair's early stages are done: list order alone would rank its stage
    earliest.
    """

    def step(key: str, seconds: float, fail: bool = False) -> str:
        import time

        with log.open("a") as f:
            f.write(f"{key}\n")
        time.sleep(seconds)
        if fail:
            raise O2OError(f"{key} refused")
        return key

    long = 1.5
    return [
        GraphTask("d0", "assemble", step, {"key": "d0", "seconds": 0.05}),
        GraphTask("a1", "sweep", step, {"key": "a1", "seconds": 0.05}),
        *[GraphTask(f"b{i}", "sweep", step, {"key": f"b{i}", "seconds": long}) for i in range(4)],
        GraphTask("c1", "sweep", step, {"key": "c1", "seconds": 0.0, "fail": True}),
        GraphTask("a2", "assemble", step, {"key": "a2", "seconds": 0.05}, deps=("a1",)),
        GraphTask("c2", "assemble", step, {"key": "c2", "seconds": 0.0}, deps=("c1",)),
    ]


@pytest.mark.slow
def test_graph_on_ray_runs_a_ready_later_stage_first(
    ray_scale: ScaleConfig, tmp_path: Path
) -> None:
    # a2 becomes ready while b1..b3 still wait for a free worker: it must go first
    # (the bank of a pair is written as soon as its sweeps are done, not after
    # every other pair's).  Ray alone would run the ready tasks in the order
    # they became ready.
    log = tmp_path / "starts.txt"
    stages = ("sweep", "assemble")
    res = run_graph(_graph(log), ray_scale, progress=False, stages=stages)
    starts = log.read_text().split()
    assert sorted(starts) == ["a1", "a2", "b0", "b1", "b2", "b3", "c1", "d0"]  # c2 never ran
    assert starts.index("a2") < starts.index("b1") < starts.index("b2") < starts.index("b3")
    assert res.failed == {"c1": "c1 refused", "c2": "skipped: c1 failed"}
    assert res.results == {k: k for k in ("a1", "a2", "b0", "b1", "b2", "b3", "d0")}
    # In-process: list order, the same results and failures.
    log2 = tmp_path / "starts2.txt"
    res2 = run_graph(_graph(log2), ScaleConfig(workers=1), progress=False, stages=stages)
    assert log2.read_text().split() == ["d0", "a1", "b0", "b1", "b2", "b3", "c1", "a2"]
    assert (res2.results, res2.failed) == (res.results, res.failed)
    with pytest.raises(O2OError, match="stage 'sweep', not in"):
        run_graph(_graph(log2), ray_scale, progress=False, stages=("assemble",))


def test_an_unreachable_ray_address_is_one_line_not_endless_retries() -> None:
    """Issue 22.12: an unreachable --ray-address retried forever (killed at 155 s)."""
    import socket
    import time

    from o2o_select.rl.scale import _check_reachable

    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.listen()
    _check_reachable("auto")  # left to Ray
    s.close()  # now nothing listens there: refused at once
    for addr, needle in (
        (f"127.0.0.1:{port}", "cannot reach 127.0.0.1"),
        (f"ray://127.0.0.1:{port}", "cannot reach 127.0.0.1"),
        ("host:99999", "port must be a number"),
    ):
        t0 = time.monotonic()
        with pytest.raises(O2OError, match=needle) as e:
            _check_reachable(addr, timeout=0.5)
        assert time.monotonic() - t0 < 10 and "\n" not in str(e.value)
    # wired into the Ray start: a fresh process gives up in one line, well within a minute
    code = (
        "from o2o_select.core.errors import O2OError\n"
        "from o2o_select.rl.scale import ScaleConfig, _ray_init\n"
        f"try:\n    _ray_init(ScaleConfig(ray_address='127.0.0.1:{port}'))\n"
        "except O2OError as e:\n    print('refused:', e)\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.stdout.startswith("refused: --ray-address 127.0.0.1:"), (r.stdout, r.stderr[-2000:])


def test_a_ray_address_that_accepts_but_is_not_ray_is_one_line_within_the_timeout(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Issue 22.12: a port that accepts connections but says nothing left Ray retrying."""
    import socket
    import threading
    import time
    from concurrent import futures

    import grpc

    from o2o_select.rl.scale import _check_reachable

    silent = socket.socket()
    silent.bind(("127.0.0.1", 0))
    silent.listen()
    port = silent.getsockname()[1]
    held: list[socket.socket] = []
    stop = threading.Event()

    def accept_and_say_nothing() -> None:
        silent.settimeout(0.2)
        while not stop.is_set():
            try:
                held.append(silent.accept()[0])
            except OSError:
                continue

    th = threading.Thread(target=accept_and_say_nothing, daemon=True)
    th.start()
    try:
        for addr in (f"127.0.0.1:{port}", f"ray://127.0.0.1:{port}"):
            t0 = time.monotonic()
            with pytest.raises(O2OError, match="accepts connections but is not a Ray head") as e:
                _check_reachable(addr, timeout=0.5)
            assert time.monotonic() - t0 < 5 and "\n" not in str(e.value)
        # the default timeout comes from the environment where set
        monkeypatch.setenv("O2O_RAY_CONNECT_TIMEOUT_S", "0.3")
        t0 = time.monotonic()
        with pytest.raises(O2OError, match="waited up to 0.3 s"):
            _check_reachable(f"127.0.0.1:{port}")
        assert time.monotonic() - t0 < 5
        monkeypatch.setenv("O2O_RAY_CONNECT_TIMEOUT_S", "soon")
        with pytest.raises(O2OError, match="O2O_RAY_CONNECT_TIMEOUT_S"):
            _check_reachable(f"127.0.0.1:{port}")
        monkeypatch.delenv("O2O_RAY_CONNECT_TIMEOUT_S")
    finally:
        stop.set()
        th.join()
        for c in held:
            c.close()
        silent.close()

    # a gRPC server (what a Ray head is) answers the probe and passes
    server = grpc.server(futures.ThreadPoolExecutor(max_workers=1))
    gport = server.add_insecure_port("127.0.0.1:0")
    server.start()
    try:
        _check_reachable(f"127.0.0.1:{gport}", timeout=5)
        _check_reachable(f"ray://127.0.0.1:{gport}", timeout=5)
    finally:
        server.stop(None)
