"""Where a study's chunks run: in this process, on local worker processes, or on a Ray cluster.

A study cuts its work into chunks (``chunks``) that are pure functions of their inputs (each
draw seeded by (seed, index) alone), so the result of every chunk, and so of the study, is the
same wherever it ran. ``map_chunks`` runs ``fn`` over them and yields the results in order.

``cluster``: None (local: ``workers`` processes), ``"auto"`` (``ray.init(address="auto")``: the
cluster this machine belongs to, or ``RAY_ADDRESS``) or a Ray address (``ray://host:10001`` or
``host:6379``). Ray is the optional extra ``softtwin[cluster]``; without it ``--cluster`` is a
one-line error. The workers of a Ray cluster need softtwin installed (the same version).
"""

from __future__ import annotations

import contextlib
import logging
import os
import socket
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from typing import Any

from twin.physics.config import ConfigError


@contextlib.contextmanager
def process_pool(workers: int, **kwargs: Any) -> Iterator[ProcessPoolExecutor]:
    """A ``ProcessPoolExecutor`` of ``workers`` for the ``with`` block (``kwargs`` go to it).
    The executor's own ``with`` waits for every queued task when the block raises: a study
    stopped by SIGTERM ran all its draws to the end before the command could stop. Here a raise
    (Ctrl-C, SIGTERM, an error) drops the tasks that have not started; the command's exit then
    ends the running workers (``twin.cli.main``)."""
    pool = ProcessPoolExecutor(max_workers=workers, **kwargs)
    try:
        yield pool
    except BaseException:
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    pool.shutdown(wait=True)


def chunks(items: Sequence[Any], workers: int, most: int = 32) -> list[list[Any]]:
    """``items`` in consecutive chunks: about 4 per worker (a progress bar that moves), at
    most ``most`` items each (a batch of that many draws' lanes)."""
    n = len(items)
    size = max(1, min(most, -(-n // max(1, 4 * workers))))
    return [list(items[i : i + size]) for i in range(0, n, size)]


def resolve_cluster(cluster: str | None) -> str | None:
    """The Ray address to use: ``cluster`` as given, or ``RAY_ADDRESS`` when the caller passed
    ``"env"``; None runs locally."""
    if cluster == "env":
        cluster = os.environ.get("RAY_ADDRESS") or None
    return cluster or None


def check_cluster(address: str | None) -> None:
    """Fail fast, in one line, where ``--cluster`` cannot work: Ray missing, or a host:port
    nobody listens on (Ray itself would retry for minutes)."""
    if not address:
        return
    _ray()
    if address == "auto":
        return
    hostport = address.split("://", 1)[-1]
    host, _, port = hostport.rpartition(":")
    if not host or not port.isdigit():
        raise ConfigError(f"--cluster {address!r}; allowed: auto, host:port or ray://host:port")
    try:
        socket.create_connection((host, int(port)), timeout=3.0).close()
    except OSError as exc:
        raise ConfigError(
            f"--cluster {address}: nothing answers at {host}:{port} ({exc.strerror or exc});"
            " allowed: the address of a running Ray cluster (`ray start --head` prints it)"
        ) from None


def _ray():
    os.environ.setdefault("RAY_BACKEND_LOG_LEVEL", "error")  # its C++ core's warnings
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    try:
        import ray
    except ImportError as exc:
        raise ConfigError(
            "--cluster needs Ray; allowed: install the extra `pip install softtwin[cluster]`"
            f" ({exc})"
        ) from None
    return ray


def map_chunks(
    fn: Callable[[list[Any]], list[Any]],
    parts: list[list[Any]],
    workers: int = 2,
    cluster: str | None = None,
) -> Iterator[list[Any]]:
    """``fn(part)`` for every part, yielded in order as they complete in order."""
    if cluster:
        yield from _map_ray(fn, parts, cluster)
        return
    if workers <= 1 or len(parts) <= 1:
        for part in parts:
            yield fn(part)
        return
    with process_pool(workers) as pool:
        futures = [pool.submit(fn, part) for part in parts]
        for f in futures:
            yield f.result()


@contextlib.contextmanager
def ray_session(address: str | None) -> Iterator[None]:
    """One connection to the Ray cluster at ``address`` for everything inside (a study that
    calls ``map_chunks`` many times, e.g. once per objective evaluation, connects once); a
    no-op for None (local) or when Ray is connected already."""
    if not address:
        yield
        return
    ray = _ray()
    started = not ray.is_initialized()
    if started:
        _init_ray(ray, address)
    try:
        yield
    finally:
        if started:
            ray.shutdown()


def _init_ray(ray, address: str) -> None:
    try:
        ray.init(
            address=address,
            log_to_driver=False,
            include_dashboard=False,
            logging_level=logging.WARNING,
        )
    except Exception as exc:  # Ray raises many kinds for a bad address
        first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        raise ConfigError(
            f"--cluster {address}: no Ray cluster reached ({first}); allowed: auto, a Ray"
            " address host:port or ray://host:port of a running cluster"
        ) from None


def _map_ray(fn, parts, address: str) -> Iterator[list[Any]]:
    ray = _ray()
    with ray_session(address):
        remote = ray.remote(num_cpus=1)(fn)
        refs = [remote.remote(part) for part in parts]
        for ref in refs:
            yield ray.get(ref)
