"""Per-candidate work on Ray, or in-process when Ray is absent or one worker is asked for.

Every task is a top-level function of picklable arguments whose randomness
comes only from its ``seed`` argument, so results are identical whether the
tasks run one after another here, on a local Ray over both cores, or on a
cluster (``ray_address``).
"""

from __future__ import annotations

import contextlib
import heapq
import os
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

from o2o_select.core.errors import O2OError
from o2o_select.logging import get_logger, get_verbosity, progress_enabled, set_verbosity

#: Status lines: INFO records of this module's logger (o2o_select.logging).
_log = get_logger(__name__).info


@dataclass(frozen=True)
class ScaleConfig:
    """Where per-candidate tasks run.

    ``workers``: parallel tasks (1 = in-process, no Ray); ``None`` = all local
    cores.  ``ray_address``: an existing Ray cluster (``auto`` or
    ``ray://host:port``); then ``workers`` only caps concurrency.
    ``gpus_per_task``: GPUs requested per task on a cluster.  ``device``:
    the torch device of every learner (default ``cuda:0`` when GPUs are
    requested, else ``cpu:0``); not part of a run's identity.
    """

    workers: int | None = None
    ray_address: str | None = None
    gpus_per_task: float = 0.0
    device: str | None = None

    def resolved_device(self) -> str:
        """The torch device: ``device``, else ``cuda:0`` when GPUs are requested, else ``cpu:0``."""
        if self.device is not None:
            return self.device
        return "cuda:0" if self.gpus_per_task > 0 else "cpu:0"

    def resolved_workers(self) -> int:
        """Parallel tasks: ``workers`` if set, else the number of local cores."""
        return self.workers if self.workers is not None else (os.cpu_count() or 1)

    def uses_ray(self) -> bool:
        """Whether tasks go through Ray (a cluster address, or more than one worker)."""
        return self.ray_address is not None or self.resolved_workers() > 1


def _status(label: str, done: int, total: int, t0: float) -> None:
    _log(f"[{label}] {done}/{total} done ({time.perf_counter() - t0:.0f} s)")


def map_tasks(
    fn: Callable[..., Any],
    kwargs_list: Sequence[dict[str, Any]],
    scale: ScaleConfig | None = None,
    label: str = "tasks",
    progress: bool | None = None,
    costs: Sequence[float] | None = None,
) -> list[Any]:
    """Run ``fn(**kw)`` for each ``kw``; results in input order.

    Uses Ray when :meth:`ScaleConfig.uses_ray` (one CPU per task, so a local
    Ray runs ``workers`` at a time); otherwise in-process.  A task's
    :class:`O2OError` is re-raised here with its message intact.  ``costs``
    (estimated seconds per task) sends the longest first: Ray starts tasks in
    submission order, and longest-processing-time-first keeps a slow task from
    running alone at the end.  Results do not depend on the order.
    ``progress``: a status line per finished task (default: when the
    ``o2o_select`` logger shows ``INFO``, :func:`o2o_select.logging.set_verbosity`);
    Ray workers log at this process's verbosity.
    """
    scale = scale or ScaleConfig(workers=1)
    progress = progress_enabled() if progress is None else progress
    n = len(kwargs_list)
    t0 = time.perf_counter()
    if n == 0:
        return []
    if not scale.uses_ray() or n == 1:
        out = []
        for k, kw in enumerate(kwargs_list):
            out.append(fn(**kw))
            if progress:
                _status(label, k + 1, n, t0)
        return out
    _ray_init(scale)
    import ray

    remote = ray.remote(num_cpus=1, num_gpus=scale.gpus_per_task, max_retries=0)(_call)
    if costs is not None and len(costs) != n:
        raise ValueError(f"costs has {len(costs)} entries for {n} tasks")
    order = range(n) if costs is None else sorted(range(n), key=lambda k: -costs[k])
    level = get_verbosity()
    index = {remote.remote(fn, kwargs_list[k], level): k for k in order}
    refs = list(index)
    results: list[Any] = [None] * n
    pending = list(refs)
    done = 0
    while pending:
        ready, pending = ray.wait(pending, num_returns=1)
        try:
            ok, value = ray.get(ready[0])
        except Exception:
            for r in pending:  # do not leave the other tasks running
                ray.cancel(r)
            raise
        if not ok:
            for r in pending:
                ray.cancel(r)
            raise O2OError(value)
        results[index[ready[0]]] = value
        done += 1
        if progress:
            _status(label, done, n, t0)
    return results


def _quiet_d3rlpy() -> None:
    """Import d3rlpy the quiet way before a task can.

    The legacy ``gym`` it imports prints a banner on stderr, which Ray would
    forward from every worker into the user's terminal.
    """
    if "d3rlpy" in sys.modules:
        return
    try:
        from o2o_select.rl.datasets import import_d3rlpy

        import_d3rlpy()
    except ImportError:  # the decision core alone: no d3rlpy, nothing to quieten
        pass


def _call(fn: Callable[..., Any], kw: dict[str, Any], level: int | None = None) -> tuple[bool, Any]:
    # Ray wraps task exceptions; carry user errors back as plain messages.  ``level``:
    # the submitting process's o2o_select verbosity, so a quiet run has quiet workers.
    if level is not None:
        set_verbosity(level)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:  # pragma: no cover
        pass
    _quiet_d3rlpy()
    try:
        return True, fn(**kw)
    except O2OError as e:
        return False, str(e)


def _as_a_worker(fn: Callable[..., Any], kw: dict[str, Any]) -> Any:
    """``fn(**kw)`` in this process with one torch thread, as :func:`_call` runs it."""
    try:
        import torch
    except ImportError:  # pragma: no cover
        return fn(**kw)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    _quiet_d3rlpy()
    try:
        return fn(**kw)
    finally:
        torch.set_num_threads(threads)


# -- task graphs ------------------------------------------------------------------------------
@dataclass(frozen=True)
class GraphTask:
    """One node of a task graph: ``fn(**kwargs)`` after every task in ``deps`` succeeded.

    ``stage`` groups tasks in progress lines and plans.
    """

    key: str
    stage: str
    fn: Callable[..., Any]
    kwargs: dict[str, Any]
    deps: tuple[str, ...] = ()


@dataclass
class GraphResult:
    """Results by task key; ``failed`` maps a key to its one-line error."""

    results: dict[str, Any]
    failed: dict[str, str]


def _progress_line(done: dict[str, int], total: dict[str, int], t0: float) -> str:
    parts = ", ".join(f"{s} {done.get(s, 0)}/{n}" for s, n in total.items())
    return f"[experiment] {parts} ({time.perf_counter() - t0:.0f} s)"


def run_graph(
    tasks: Sequence[GraphTask],
    scale: ScaleConfig | None = None,
    progress: bool | None = None,
    max_retries: int = 3,
    stages: Sequence[str] | None = None,
) -> GraphResult:
    """Run a task graph; independent tasks of every stage share one schedule.

    ``tasks`` must list every task after its dependencies.  With Ray, a task
    is sent out as soon as its dependencies have finished and the cluster has
    room, latest stage first (so a cluster builds many pairs at the same time,
    and a pair's bank is written as soon as its sweeps are done); a task whose
    worker or node dies is retried (``max_retries``) -- the tasks are
    idempotent and resume from what they wrote.  A graph of one task with no
    cluster address runs in this process, single-threaded as a worker runs it
    (starting a local Ray would cost more than many tasks).  A failed task (a
    user error) fails its dependents only; the others run on.  ``stages`` orders the
    stages, earliest first (default: the order they first appear in
    ``tasks``, which misleads when an early stage of the first pair is done).
    ``progress``: a status line per finished task (default: when the
    ``o2o_select`` logger shows ``INFO``); Ray workers log at this process's
    verbosity.
    """
    scale = scale or ScaleConfig(workers=1)
    progress = progress_enabled() if progress is None else progress
    level = get_verbosity()
    known: set[str] = set()
    for t in tasks:
        for d in t.deps:
            if d not in known:
                raise O2OError(f"internal: task {t.key!r} listed before its dependency {d!r}")
        known.add(t.key)
    total: dict[str, int] = {s: 0 for s in stages or ()}
    for t in tasks:
        if stages is not None and t.stage not in total:
            raise O2OError(f"internal: task {t.key!r} has stage {t.stage!r}, not in {stages}")
        total[t.stage] = total.get(t.stage, 0) + 1
    total = {s: n for s, n in total.items() if n}
    done: dict[str, int] = {}
    results: dict[str, Any] = {}
    failed: dict[str, str] = {}
    t0 = time.perf_counter()
    if not tasks:
        return GraphResult(results, failed)
    # A lone task gains nothing from a pool of local workers, and starting one costs more
    # than a tiny task (~10 s); it runs here, single-threaded as a worker would run it, so
    # what it writes is what a worker would have written.  A cluster address is kept.
    lone = scale.uses_ray() and len(tasks) == 1 and scale.ray_address is None
    if not scale.uses_ray() or lone:
        for t in tasks:
            bad = [d for d in t.deps if d in failed]
            if bad:
                failed[t.key] = f"skipped: {bad[0]} failed"
            else:
                try:
                    results[t.key] = _as_a_worker(t.fn, t.kwargs) if lone else t.fn(**t.kwargs)
                except O2OError as e:
                    failed[t.key] = str(e)
            done[t.stage] = done.get(t.stage, 0) + 1
            if progress:
                _log(_progress_line(done, total, t0))
        return GraphResult(results, failed)
    _ray_init(scale)
    import ray

    remote = ray.remote(num_cpus=1, num_gpus=scale.gpus_per_task, max_retries=max_retries)(_call)
    # Dispatched from here, not all submitted at once: Ray runs ready tasks in
    # the order they became ready, so a pair's last task (its bank) would wait
    # behind every other pair's sweeps.  Ready tasks go out latest stage first,
    # then in list order, never more than the cluster can run at once.
    stage_rank = {s: i for i, s in enumerate(stages or total)}
    order = {t.key: i for i, t in enumerate(tasks)}
    by_key = {t.key: t for t in tasks}
    waiting = {t.key: len(set(t.deps)) for t in tasks}
    children: dict[str, list[str]] = {}
    for t in tasks:
        for d in set(t.deps):
            children.setdefault(d, []).append(t.key)
    ready: list[tuple[int, int, str]] = []
    for t in tasks:
        if not t.deps:
            heapq.heappush(ready, (-stage_rank[t.stage], order[t.key], t.key))
    in_flight: dict[Any, str] = {}

    def finish(key: str, ok: bool, value: Any) -> None:
        (results if ok else failed)[key] = value
        done[by_key[key].stage] = done.get(by_key[key].stage, 0) + 1
        if progress:
            _log(_progress_line(done, total, t0))
        for c in children.get(key, []):
            if c in failed:
                continue
            if not ok:
                finish(c, False, f"skipped: {key} failed")
                continue
            waiting[c] -= 1
            if waiting[c] == 0:
                heapq.heappush(ready, (-stage_rank[by_key[c].stage], order[c], c))

    while ready or in_flight:
        cap = _ray_capacity(scale)
        while ready and len(in_flight) < cap:
            *_, key = heapq.heappop(ready)
            if key in failed:  # skipped while it waited
                continue
            t = by_key[key]
            in_flight[remote.remote(t.fn, t.kwargs, level)] = key
        if not in_flight:
            continue
        finished, _ = ray.wait(list(in_flight), num_returns=1)
        key = in_flight.pop(finished[0])
        try:
            ok, value = ray.get(finished[0])
        except Exception as e:  # a task that died max_retries + 1 times
            ok, value = False, f"{type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}"
        finish(key, ok, value)
    return GraphResult(results, failed)


def _ray_capacity(scale: ScaleConfig) -> int:
    """Tasks the Ray cluster can run at once now (its CPUs, or GPUs per task), >= 1.

    Asked again after every finished task, so nodes that join or leave count.
    With a cluster address, ``workers`` (when set) caps it.
    """
    import ray

    res = ray.cluster_resources()
    cap = int(res.get("CPU", 1))
    if scale.gpus_per_task > 0:
        cap = min(cap, int(res.get("GPU", 0) / scale.gpus_per_task))
    if scale.ray_address is not None and scale.workers is not None:
        cap = min(cap, scale.workers)
    return max(1, cap)


#: Seconds to wait for a ``--ray-address``'s port to accept a connection and answer as a
#: Ray head does (Ray itself retries an unreachable or silent head for minutes); the
#: environment variable ``O2O_RAY_CONNECT_TIMEOUT_S`` overrides it.
RAY_CONNECT_TIMEOUT_S = 15.0

#: An HTTP/2 client's connection preface and an empty SETTINGS frame.  Ray's head (its
#: GCS, and the Ray Client server of ``ray://``) is a gRPC server, so it answers with a
#: SETTINGS frame of its own, as every HTTP/2 server must.
_H2_PREFACE = b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n" + b"\x00\x00\x00\x04\x00\x00\x00\x00\x00"


def _connect_timeout() -> float:
    """:data:`RAY_CONNECT_TIMEOUT_S`, or ``O2O_RAY_CONNECT_TIMEOUT_S`` where set (> 0)."""
    raw = os.environ.get("O2O_RAY_CONNECT_TIMEOUT_S")
    if raw is None:
        return RAY_CONNECT_TIMEOUT_S
    try:
        value = float(raw)
    except ValueError:
        value = float("nan")
    if not value > 0 or value == float("inf"):
        raise O2OError(f"O2O_RAY_CONNECT_TIMEOUT_S: expected seconds > 0, got {raw!r}")
    return value


def _check_reachable(address: str, timeout: float | None = None) -> None:
    """Refuse, in one line, a ``host:port`` Ray address that is not a reachable Ray head.

    The port must accept a connection and answer an HTTP/2 preface with an
    HTTP/2 frame (the gRPC server of a Ray head does) within ``timeout``
    seconds: a closed port, an unroutable host, and a port that accepts but
    stays silent (another service, a proxy that accepts every connection) are
    all refused, where Ray itself would retry for minutes.  With
    ``RAY_USE_TLS=1`` (a TLS cluster) only the connection is checked.
    ``auto`` (and an address without a port) is left to Ray, which looks the
    cluster up locally.

    Parameters
    ----------
    address
        ``host:port`` or ``ray://host:port``.
    timeout
        Seconds for the connection and, again, for the answer; default
        :func:`_connect_timeout`.

    Raises
    ------
    O2OError
        Naming the address, what failed and the timeout.
    """
    import socket

    hostport = address.removeprefix("ray://")
    host, sep, port = hostport.rpartition(":")
    if not sep or not host or address == "auto":
        return
    if not port.isdigit() or not 0 < int(port) < 65536:
        raise O2OError(f"--ray-address {address!r}: the port must be a number in 1-65535")
    wait = _connect_timeout() if timeout is None else timeout
    try:
        conn = socket.create_connection((host.strip("[]"), int(port)), timeout=wait)
    except OSError as e:
        why = "no answer" if isinstance(e, TimeoutError) else (e.strerror or str(e))
        raise O2OError(
            f"--ray-address {address}: cannot reach {host}:{port} ({why}, waited up to "
            f"{wait:g} s); is the Ray head running and its port open?"
        ) from None
    with conn:
        if os.environ.get("RAY_USE_TLS", "0").lower() in ("1", "true"):
            return
        try:
            conn.sendall(_H2_PREFACE)
            head = b""
            while len(head) < 9:  # one frame header: length (3), type, flags, stream id
                chunk = conn.recv(9 - len(head))
                if not chunk:
                    break
                head += chunk
        except OSError as e:
            head, why = b"", "no answer" if isinstance(e, TimeoutError) else (e.strerror or str(e))
        else:
            why = "it closed the connection" if len(head) < 9 else "it does not speak HTTP/2"
        if len(head) == 9 and head[3] == 0x4:  # a SETTINGS frame: an HTTP/2 (gRPC) server
            return
        raise O2OError(
            f"--ray-address {address}: {host}:{port} accepts connections but is not a Ray "
            f"head ({why}, waited up to {wait:g} s)"
        )


def _ray_init(scale: ScaleConfig) -> None:
    """Connect to ``scale.ray_address`` or start a local Ray of ``workers`` CPUs (once)."""
    try:
        import ray
    except ImportError:
        raise O2OError(
            "parallel workers need Ray: pip install 'o2o-select[ray]' (or pass --workers 1)"
        ) from None
    if ray.is_initialized():
        return
    # log_to_driver: workers' status lines (stderr) reach this terminal.
    init_kw: dict[str, Any] = {
        "include_dashboard": False,
        "log_to_driver": True,
        "configure_logging": False,
    }
    if scale.ray_address is not None:
        _check_reachable(scale.ray_address)
        init_kw["address"] = scale.ray_address
        ray.init(**init_kw)
        return
    init_kw["num_cpus"] = scale.resolved_workers()
    # A local Ray listens on the loopback interface only: its ports take
    # unauthenticated requests to run code.  Ray resolves 127.0.0.1 to the
    # machine's address when it thinks it may form a cluster (the default on
    # Linux), so that is switched off while it starts; the processes it starts
    # inherit the setting.
    init_kw["_node_ip_address"] = "127.0.0.1"
    with _loopback_only():
        ray.init(**init_kw)


@contextlib.contextmanager
def _loopback_only() -> Iterator[None]:
    """While a local Ray starts: node address 127.0.0.1 (not resolved to a routable one)."""
    ray_constants: Any = None
    try:  # Ray's private constants: patched in this process if present
        from ray._private import ray_constants
    except ImportError:  # pragma: no cover - a Ray without them: the variable alone
        pass
    var = getattr(ray_constants, "ENABLE_RAY_CLUSTERS_ENV_VAR", "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER")
    old_env, old_const = os.environ.get(var), getattr(ray_constants, "ENABLE_RAY_CLUSTER", None)
    os.environ[var] = "0"
    if old_const is not None:
        ray_constants.ENABLE_RAY_CLUSTER = False
    try:
        yield
    finally:
        if old_const is not None:
            ray_constants.ENABLE_RAY_CLUSTER = old_const
        if old_env is None:
            os.environ.pop(var, None)
        else:
            os.environ[var] = old_env
