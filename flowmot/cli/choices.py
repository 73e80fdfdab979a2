"""Argument choices read from a registry when argparse first needs them.

``flowmot --help`` builds every sub-command's parser; a choices list built from the flow
estimator registry would import numpy for it. :class:`RegistryChoices` imports the
registry's module only when a sub-command's own help is shown or a value is checked —
provided the argument has a ``metavar`` (argparse iterates the choices of an argument
without one as soon as it is added) and names them in its help as ``%(choices)s``.
"""

from __future__ import annotations

import importlib
from collections.abc import Iterator, Sequence
from typing import Any


class RegistryChoices(Sequence[str]):
    """The names of ``module.attr`` (a :class:`flowmot.registry.Registry`) matching ``where``."""

    def __init__(self, module: str, attr: str, **where: Any) -> None:
        self.module, self.attr, self.where = module, attr, where

    def _names(self) -> tuple[str, ...]:
        registry = getattr(importlib.import_module(self.module), self.attr)
        return registry.names(**self.where)

    def __getitem__(self, index):  # type: ignore[override]
        return self._names()[index]

    def __len__(self) -> int:
        return len(self._names())

    def __iter__(self) -> Iterator[str]:
        return iter(self._names())

    def __contains__(self, name: object) -> bool:
        return name in self._names()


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
