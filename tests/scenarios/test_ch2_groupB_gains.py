"""``thesis-ch2-groupB`` run on its own uses Group A's design (issue 9, chapter 2).

The thesis compares Group A (thesis-ch2) and Group B under "identical simulation setups";
a user who runs the two scenarios from the CLI must get the same K and L in both results.
The gains are compared with a fresh design of thesis-ch2 (the gain search of Group A), not
with numbers copied into this test: the test fails when Group B searches its own gains
again (K = [-2.31, -2.41], L = [-0.047, -0.031] for its links) and when Group A's design
changes without Group B's TOML following it.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from lossympc.cli import main
from lossympc.control.design import design_from_scenario
from lossympc.scenarios import load_scenario
from lossympc.sim import load_results

#: the TOML writes A's gains to 5 decimals (as the report passes them)
ROUNDING = 5e-6 + 1e-12


@pytest.fixture(scope="module")
def design_a():
    return design_from_scenario(load_scenario("thesis-ch2"))


def test_cli_simulate_groupB_records_group_A_gains(tmp_path, capsys, design_a):
    out = tmp_path / "b"
    code = main(["simulate", "thesis-ch2-groupB", "--out", str(out), "--episodes", "2"])
    stdout, err = capsys.readouterr()
    assert code == 0, err
    # zero input on a C-A loss: no buffered plan, so the CLI says the tube check tests nothing
    assert "tube check (xhat - xbar in S, Theorem 3): no buffered step" in stdout
    ds, summary = load_results(out)
    assert ds.attrs["scheme"] == "output-feedback-tube" and len(summary) == 2
    K = np.asarray(json.loads(ds.attrs["K"]), float)
    L = np.asarray(json.loads(ds.attrs["L"]), float)
    assert K.shape == design_a.K.shape and L.shape == design_a.L.shape
    np.testing.assert_allclose(K, design_a.K, rtol=0, atol=ROUNDING)
    np.testing.assert_allclose(L, design_a.L, rtol=0, atol=ROUNDING)


def test_groupB_design_does_not_search(design_a):
    """The scenario states the gains (gain_search = "none"): its design searches nothing and
    is the one the report builds with A's gains passed as overrides."""
    sc = load_scenario("thesis-ch2-groupB")
    assert sc.gain_search == "none"
    d = design_from_scenario(sc)
    assert "gain_search" not in d.info
    assert d.info["x0_feasible"]
    override = load_scenario("thesis-ch2-groupB", [
        f"design.K={json.dumps(np.round(design_a.K, 5).tolist())}",
        f"design.L={json.dumps(np.round(design_a.L, 5).tolist())}",
    ])  # fmt: skip
    np.testing.assert_array_equal(override.K, sc.K)
    np.testing.assert_array_equal(override.L, sc.L)
