"""Chapter 2's comparison as library calls: Group A and Group B with the same gains.

Section 2.5 compares the proposed dropout output-feedback MPC (Group A, ``thesis-ch2``) with
Mayne et al. 2006 (Group B, ``thesis-ch2-groupB``) under "identical simulation setups".
:func:`design_groups` designs A (searching K and L when its scenario gives none) and then B
with A's K and L fixed, so the two differ only in the scheme; :func:`with_gains` loads a
scenario with given gains.  :mod:`lossympc.report.ch2` reads these designs.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from lossympc.control.design import Design, design_from_scenario
from lossympc.scenarios import load_scenario

__all__ = ["GroupDesigns", "design_groups", "gain_override", "with_gains"]


def gain_override(key: str, M: np.ndarray) -> str:
    """``key=M`` as a ``--set`` override, ``M`` as JSON rounded to 5 decimals (what a
    scenario with fixed gains runs with)."""
    return f"{key}={json.dumps(np.round(np.asarray(M, float), 5).tolist())}"


def with_gains(name: str, K: np.ndarray, L: np.ndarray, extra: Sequence[str] = ()) -> Any:
    """Scenario ``name`` (with ``extra`` overrides) whose ``design.K`` and ``design.L`` are
    ``K`` (m×n, u = K x) and ``L`` (n×p, observer A + L C)."""
    return load_scenario(name, [*extra, gain_override("design.K", K),
                                gain_override("design.L", L)])  # fmt: skip


@dataclass(frozen=True)
class GroupDesigns:
    """The two scenarios of section 2.5 and their designs (Group B with Group A's K, L)."""

    scenario_a: Any
    design_a: Design
    scenario_b: Any
    design_b: Design


def design_groups(a: str = "thesis-ch2", b: str = "thesis-ch2-groupB",
                  extra: Sequence[str] = ()) -> GroupDesigns:  # fmt: skip
    """Design scenario ``a``, then scenario ``b`` with ``a``'s gains (both with the
    ``extra`` overrides).  Raises :class:`~lossympc.control.design.DesignError` when either
    design has no solution."""
    sc_a = load_scenario(a, list(extra))
    design_a = design_from_scenario(sc_a)
    sc_b = with_gains(b, design_a.K, design_a.L, extra)
    return GroupDesigns(sc_a, design_a, sc_b, design_from_scenario(sc_b))
