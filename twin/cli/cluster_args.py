"""``--cluster`` and ``--no-batch``: where a study's chunks run (``twin.experiments.cluster``)."""

from __future__ import annotations

import argparse
import os


def add_cluster_arguments(p: argparse.ArgumentParser, batch: bool = True) -> None:
    """``--cluster`` (and ``--no-batch`` where the study has a batched path: ``batch``)."""
    p.add_argument(
        "--cluster",
        metavar="auto|ADDRESS",
        default=None,
        help="run the study's chunks on a Ray cluster: auto (the cluster of this machine) or"
        " its address host:port / ray://host:port (default: RAY_ADDRESS if set, else local"
        " processes); needs `pip install softtwin[cluster]`; docs/cluster.md",
    )
    if not batch:
        return
    p.add_argument(
        "--no-batch",
        action="store_true",
        help="one twin per run instead of batches of twins (the same results, slower)",
    )


def cluster_from_args(args: argparse.Namespace) -> str | None:
    """The Ray address (``auto`` or host:port), or None for local processes."""
    return getattr(args, "cluster", None) or os.environ.get("RAY_ADDRESS") or None


def batched_from_args(args: argparse.Namespace) -> bool | None:
    """False with ``--no-batch``; None: batched where the chambers plugin builds."""
    return False if getattr(args, "no_batch", False) else None


def checked_cluster(args: argparse.Namespace) -> str | None:
    """``cluster_from_args``, refused in one line (ConfigError) where it cannot work: Ray
    missing, a malformed address or one nobody listens on (before any design work)."""
    from twin.experiments.cluster import check_cluster

    cluster = cluster_from_args(args)
    check_cluster(cluster)
    return cluster
