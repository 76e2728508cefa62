"""Offline design (gains, certified sets, tightened constraints) and the online controllers.

Sign convention everywhere: ``u = K x`` and observer error ``A + L C`` (the thesis');
python-control's ``u = -K x`` only through ``gain_convention="python-control"``.
Names are imported lazily, so ``import lossympc.control.<module>`` stays cheap.
"""

from __future__ import annotations

from importlib import import_module
from typing import Any

_EXPORTS = {
    "Design": "lossympc.control.design",
    "DesignError": "lossympc.control.design",
    "design_from_scenario": "lossympc.control.design",
    "design_dropout_output_feedback": "lossympc.control.design",
    "design_output_feedback_tube": "lossympc.control.design",
    "design_tube": "lossympc.control.design",
    "design_nominal": "lossympc.control.design",
    "dropout_sets": "lossympc.control.design",
    "search_gains": "lossympc.control.design",
    "tighten": "lossympc.control.design",
    "ocp_feasible": "lossympc.control.design",
    "ConventionError": "lossympc.control.conventions",
    "from_convention": "lossympc.control.conventions",
    "to_convention": "lossympc.control.conventions",
    "design_gains": "lossympc.control.interop",
    "to_statespace": "lossympc.control.interop",
    "ControllerError": "lossympc.control.controllers",
    "make_controller": "lossympc.control.controllers",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'lossympc.control' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted([*globals(), *_EXPORTS])
