"""Chapter 2's groups: Group B is designed with Group A's gains."""

from __future__ import annotations

import numpy as np

from lossympc.sim.ch2_experiments import design_groups, gain_override, with_gains


def test_group_b_gets_group_a_gains():
    g = design_groups()
    assert g.scenario_b.name == "thesis-ch2-groupB"
    assert np.allclose(g.design_b.K, np.round(g.design_a.K, 5))
    assert np.allclose(g.design_b.L, np.round(g.design_a.L, 5))


def test_with_gains_sets_both_gains_on_any_scenario():
    K, L = np.array([[-0.5, -1.25]]), np.array([[-0.3], [-0.125]])
    sc = with_gains("thesis-ch2", K, L, ["simulation.steps=7"])
    assert sc.steps == 7 and np.allclose(sc.K, K) and np.allclose(sc.L, L)
    assert gain_override("design.K", K) == "design.K=[[-0.5, -1.25]]"
