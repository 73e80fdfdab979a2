"""The ``--backend/--workers/--address`` flags shared by ``simulate`` and ``sweep``."""

from __future__ import annotations

import argparse

from flowmot.cli.args import worker_count


def add_backend_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the flags that choose where independent units of work run."""
    from flowmot.backends import BACKENDS

    parser.add_argument("--workers", type=worker_count, default=1,
                        help="parallel processes (1): local pool size, or the CPUs of a Ray "
                             "started by this command")
    parser.add_argument("--backend", choices=BACKENDS, default="local",
                        help="local: this process or a process pool (default); ray: Ray tasks "
                             "(a private Ray, or the cluster at --address)")
    parser.add_argument("--address", default=None, metavar="ADDR",
                        help="an existing Ray cluster: auto or HOST:PORT (the head's "
                             "HOST:6379; ray://HOST:10001 needs pip install 'ray[client]'); "
                             "the output folder must be on storage every node sees")


def backend_from_args(args: argparse.Namespace):
    """The :class:`flowmot.backends.Backend` the flags name (validated)."""
    from flowmot.backends import Backend

    backend = Backend(args.backend, args.workers, args.address)
    backend.check_reachable()
    return backend
