"""Argparse types for numeric flags (defined in :mod:`flowmot.flag_types`, below the CLI, so
that the library's typed job configs can use them too)."""

from flowmot.flag_types import (  # noqa: F401  (re-exported)
    BoundedInt,
    FiniteFloat,
    finite_float,
    fraction,
    frame_count,
    int_range,
    non_negative_float,
    non_negative_int,
    positive_float,
    positive_int,
    seed_int,
    sequence_count,
    thread_count,
    worker_count,
)
