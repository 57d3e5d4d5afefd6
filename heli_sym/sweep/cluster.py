"""The dask cluster of a sweep: a new LocalCluster of single-threaded worker processes, or an
existing scheduler (``--scheduler``), checked and reached within a few seconds.

This module is also the LocalCluster workers' preload (:func:`dask_setup`).
"""

from __future__ import annotations

import contextlib
import os
import signal

from ..errors import ConfigError
from .task import one_line

CONNECT_TIMEOUT_S = 8.0             # an unreachable --scheduler fails within 10 s in all
WORKER_WAIT_S = 10.0                # an existing cluster must show a worker within this time


def worker_env() -> dict[str, str]:
    """Environment of LocalCluster workers: one BLAS/OpenMP thread, the parent's cache."""
    from ..codegen import cache_dir

    return {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
            "HELI_SYM_CACHE": str(cache_dir()), "MPLBACKEND": "Agg"}


def default_workers() -> int:
    """One worker per core available to this process."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def check_scheduler_address(address: str) -> None:
    """ConfigError unless ``address`` is a dask address (tcp://host:port, host:port, tls://...)."""
    try:
        from distributed.comm.addressing import parse_address, parse_host_port
        from distributed.comm.registry import backends

        scheme, loc = parse_address(address)
        if scheme not in backends:
            raise ValueError(f"unknown protocol '{scheme}' (known: {', '.join(sorted(backends))})")
        if scheme in ("tcp", "tls"):
            parse_host_port(loc)
    except (ValueError, TypeError) as exc:
        raise ConfigError(f"--scheduler {address}: not a scheduler address such as tcp://host:8786 "
                          f"({one_line(exc)})") from None


def _probe(address: str) -> None:
    """Open and close one connection to the scheduler (with the dask handshake), so that an
    unreachable or wrong address fails within CONNECT_TIMEOUT_S with one clear line, before a
    Client exists (a Client that failed to start can hang the interpreter's exit)."""
    import asyncio

    from distributed.comm import connect as comm_connect

    async def once():
        comm = await comm_connect(address, timeout=CONNECT_TIMEOUT_S)
        await comm.close()

    try:
        asyncio.run(asyncio.wait_for(once(), CONNECT_TIMEOUT_S + 1))
    except (OSError, TimeoutError, asyncio.TimeoutError) as exc:
        raise ConfigError(f"--scheduler {address}: cannot reach the scheduler within {CONNECT_TIMEOUT_S:g} s "
                          f"({one_line(exc)})") from None
    except Exception as exc:  # something answers, but not a dask scheduler
        raise ConfigError(f"--scheduler {address}: not a dask scheduler ({one_line(exc)})") from None


QUIET_LOGGERS = ("distributed", "tornado", "asyncio")   # silenced once a sweep is interrupted
_silenced: dict[str, int] | None = None   # the levels silence_logs replaced, inside restored_log_levels


def silence_logs() -> None:
    """Raise the loggers of dask.distributed (and of tornado and asyncio under it) to CRITICAL in
    this process, so that the shutdown after an interrupt (closed comms, tasks cancelled in
    flight, workers killed) prints nothing: only heli-sym's own message shows. Inside
    :func:`restored_log_levels` the levels are put back at its end."""
    import logging

    names = [n for n in list(logging.root.manager.loggerDict)
             if any(n == q or n.startswith(q + ".") for q in QUIET_LOGGERS)]
    for name in {*QUIET_LOGGERS, *names}:
        logger = logging.getLogger(name)
        if _silenced is not None:
            _silenced.setdefault(name, logger.level)
        logger.setLevel(logging.CRITICAL)


@contextlib.contextmanager
def restored_log_levels():
    """The levels of the loggers that :func:`silence_logs` raises within, restored at the end."""
    import logging

    global _silenced
    outer, _silenced = _silenced, {}
    try:
        yield
    finally:
        saved, _silenced = _silenced, outer
        for name, level in saved.items():
            logging.getLogger(name).setLevel(level)


def _silence_workers(client, timeout: float = 3.0) -> None:
    """:func:`silence_logs` in every worker process of ``client``, waiting at most ``timeout``
    s (a worker that does not answer is left alone: it is about to be closed anyway)."""
    import threading

    def ask():
        with contextlib.suppress(Exception):
            client.run(silence_logs, on_error="ignore")

    t = threading.Thread(target=ask, name="heli-sym-silence", daemon=True)
    t.start()
    t.join(timeout)


def _close_quietly(*closables) -> None:
    """Close the client and the cluster after an interrupt: any error of theirs is noise."""
    for c in closables:
        if c is not None:
            with contextlib.suppress(Exception):
                c.close()


@contextlib.contextmanager
def _scheduler_client(scheduler: str):
    from distributed import Client

    _probe(scheduler)
    try:
        client = Client(scheduler, timeout=f"{CONNECT_TIMEOUT_S:g}s", set_as_default=False)
    except Exception as exc:
        raise ConfigError(f"--scheduler {scheduler}: cannot connect to the scheduler ({one_line(exc)})") from None
    try:
        try:
            client.wait_for_workers(1, timeout=WORKER_WAIT_S)
        except (TimeoutError, OSError):
            raise ConfigError(f"--scheduler {scheduler}: the scheduler has no workers "
                              f"(none joined within {WORKER_WAIT_S:g} s)") from None
        yield client
    except KeyboardInterrupt:   # the workers are not ours: quiet only this process
        silence_logs()
        _close_quietly(client)
        client = None
        raise
    finally:
        if client is not None:
            client.close()


@contextlib.contextmanager
def _local_client(workers: int):
    import logging

    from distributed import Client, LocalCluster

    # no dashboard; the scheduler's HTTP routes on a free local port (the default, 8787, warns
    # on stderr when another cluster holds it)
    cluster = client = None
    try:
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None,
                               scheduler_kwargs={"dashboard": False, "dashboard_address": "127.0.0.1:0"},
                               silence_logs=logging.ERROR, env=worker_env(), preload=[__name__])
        client = Client(cluster, set_as_default=False)
        yield client
    except KeyboardInterrupt:
        # the workers' logs first (a worker whose scheduler went away logs CommClosedError
        # tracebacks at ERROR), then this process's; then close without a word
        if client is not None:
            _silence_workers(client)
        silence_logs()
        _close_quietly(client, cluster)
        client = cluster = None
        raise
    finally:
        with contextlib.ExitStack() as stack:   # the cluster closed even if closing the client raises
            for c in (cluster, client):          # callbacks run last in, first out: the client first
                if c is not None:
                    stack.callback(c.close)


@contextlib.contextmanager
def connect(scheduler: str | None, workers: int):
    """A dask Client: to ``scheduler`` if given (ConfigError within ~8 s if unreachable),
    else to a new LocalCluster of ``workers`` single-threaded processes. Loggers silenced after
    an interrupt get their levels back once the client and the cluster are closed."""
    import dask
    import distributed  # noqa: F401  (its defaults must be in dask's config before the set below,
    # which on exit restores the config as it found it: without them a second cluster fails)

    # no dashboard is served, so the workers' statistical profiler would only cost CPU
    with dask.config.set({"distributed.worker.daemon": True, "distributed.admin.tick.limit": "30s",
                          "distributed.worker.profile.enabled": False}):
        with restored_log_levels(), (_scheduler_client(scheduler) if scheduler else _local_client(workers)) as client:
            yield client


def dask_setup(worker) -> None:
    """Preload of the LocalCluster's worker processes (dask calls it at worker start, in the
    process's main thread): Ctrl-C at a terminal reaches the whole process group, and the
    ``heli-sym sweep`` process shuts the workers down itself, so they ignore SIGINT instead of
    each printing a KeyboardInterrupt traceback."""
    with contextlib.suppress(ValueError):   # not the main thread: leave it
        signal.signal(signal.SIGINT, signal.SIG_IGN)


def n_workers(client) -> int:
    """The number of workers the scheduler has now."""
    try:
        return len(client.scheduler_info(n_workers=-1)["workers"])
    except TypeError:
        return len(client.scheduler_info()["workers"])
