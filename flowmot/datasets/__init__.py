"""Export simulated traffic as KITTI-layout datasets (``flowmot simulate``).

:func:`simulate_dataset` is the entry point; :class:`SimulationSettings`
says what to simulate. See ``docs/simulation.md``.
"""

from flowmot.datasets.export import SimulationSettings, simulate_sequence, split_of
from flowmot.datasets.layout import simulate_dataset

__all__ = ["SimulationSettings", "simulate_dataset", "simulate_sequence", "split_of"]
