"""Scene flow for FlowMOT: FlowNet3D in pure PyTorch, baselines, metrics, training.

Public names (imported lazily so that ``flowmot.flow.metrics`` does not pull in torch):
``make_estimator``, ``ESTIMATORS``, ``FlowNet3D``, ``FlowNet3DConfig``, ``flow_metrics``, the
box oracle (``BoxOracle``, ``BoxOracleFlow``, ``ego_motion``).
See docs/flow.md.
"""

from __future__ import annotations

import importlib

_LAZY = {
    "make_estimator": "flowmot.flow.estimators",
    "ESTIMATORS": "flowmot.flow.estimators",
    "Estimator": "flowmot.flow.estimators",
    "FlowNet3D": "flowmot.flow.model",
    "FlowNet3DConfig": "flowmot.flow.model",
    "flow_metrics": "flowmot.flow.metrics",
    "BoxOracle": "flowmot.flow.oracle",
    "BoxOracleFlow": "flowmot.flow.oracle",
    "ego_motion": "flowmot.flow.oracle",
    "SplitMetrics": "flowmot.flow.metrics",
}

__all__ = sorted(_LAZY)


def __getattr__(name: str):
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'flowmot.flow' has no attribute {name!r}")
