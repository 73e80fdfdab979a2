"""Argument choices read from a registry or table when argparse first needs them
(:class:`flowmot.config.RegistryChoices`)."""

from __future__ import annotations

import argparse
import importlib

from flowmot.config import RegistryChoices

#: Flow estimators a tracker can use (``flowmot.flow.estimators.tracking_flows``).
TRACKING_FLOWS = RegistryChoices("flowmot.flow.estimators", "ESTIMATORS", needs_truth=False)

#: Flow estimators of any two clouds, scored by ``flowmot eval-flow`` (all but ``per_pair``).
EVALUATED_FLOWS = RegistryChoices("flowmot.flow.estimators", "ESTIMATORS", per_pair=False)


class TableChoices(RegistryChoices):
    """The keys of the table ``module.attr`` (a mapping), read when argparse first needs
    them, as :class:`RegistryChoices` reads a registry's names."""

    def _names(self) -> tuple[str, ...]:
        return tuple(getattr(importlib.import_module(self.module), self.attr))


#: Scenario names (``simulate --env``, ``sweep --env``), the keys of the one scenario table
#: ``envs.scenarios.SCENARIOS``. Importing ``envs`` loads highway-env, gymnasium and Embree
#: (seconds), so the table is read only for a sub-command's own help or a given ``--env``.
SCENARIO_NAMES = TableChoices("envs.scenarios", "SCENARIOS")


def scenario_name(name: str) -> str:
    """Argparse type of ``--env``: a name of the scenario table, else the valid ones."""
    if name not in SCENARIO_NAMES:
        raise argparse.ArgumentTypeError(
            f"unknown env {name!r}; valid: {', '.join(SCENARIO_NAMES)}")
    return name


def evaluated_flow(name: str) -> str:
    """Argparse type of ``eval-flow --estimator``: a per-pair estimator is refused by name.

    The box oracle (``oracle``) is built per frame pair from labels for tracking; the
    flow truth of a simulated pair is ``truth``.
    """
    from flowmot.flow.estimators import ESTIMATORS

    if name in ESTIMATORS and ESTIMATORS.entry(name).per_pair:
        raise argparse.ArgumentTypeError(
            f"{name!r} is built per frame pair from labels (flowmot track --flow {name}); "
            "the simulator's exact flow is --estimator truth")
    return name
