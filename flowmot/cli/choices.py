"""Argument choices read from a registry when argparse first needs them
(:class:`flowmot.config.RegistryChoices`)."""

from __future__ import annotations

from flowmot.config import RegistryChoices

#: Flow estimators a tracker can use (``flowmot.flow.estimators.tracking_flows``).
TRACKING_FLOWS = RegistryChoices("flowmot.flow.estimators", "ESTIMATORS", needs_truth=False)

#: Flow estimators of any two clouds, scored by ``flowmot eval-flow`` (all but ``per_pair``).
EVALUATED_FLOWS = RegistryChoices("flowmot.flow.estimators", "ESTIMATORS", per_pair=False)


def evaluated_flow(name: str) -> str:
    """Argparse type of ``eval-flow --estimator``: a per-pair estimator is refused by name.

    The box oracle (``oracle``) is built per frame pair from labels for tracking; the
    flow truth of a simulated pair is ``truth``.
    """
    import argparse

    from flowmot.flow.estimators import ESTIMATORS

    if name in ESTIMATORS and ESTIMATORS.entry(name).per_pair:
        raise argparse.ArgumentTypeError(
            f"{name!r} is built per frame pair from labels (flowmot track --flow {name}); "
            "the simulator's exact flow is --estimator truth")
    return name
