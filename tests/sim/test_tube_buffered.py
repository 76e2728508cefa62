"""The tube check counts buffered steps apart: only they test Theorem 3 (issue 9).

On a step that applies a new plan (and on Group B's zero-input steps) ``xbar`` is the
current solution's ``x̄_0`` and the OCP's constraint ``x̂ - x̄_0 ∈ S`` holds the deviation in
S, so ``dev_outside_S`` cannot fail there. Steps on a buffered plan are where S's
invariance is tested. These tests show that the buffered-step check does fail for an S that
is too small (a design whose S is not invariant), that such violations are invisible on
the other steps, that Group B has no step that tests anything, and that the counts agree
with ``u_source`` on a coupled, open-loop unstable 4-state plant.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from lossympc.control.design import design_from_scenario
from lossympc.models.lti import c2d_zoh, dlqr, dual_gain, spectral_radius
from lossympc.scenarios import load_scenario
from lossympc.scenarios.build import scenario_from_arrays
from lossympc.sim.linear import simulate
from lossympc.sim.results import summarize, tube_check


@pytest.fixture(scope="module")
def thesis():
    sc = load_scenario("thesis-ch2")
    return sc, design_from_scenario(sc)


def _buffered(ds) -> np.ndarray:
    src = ds["u_source"].values.astype(str)
    return np.isin(src, ["buffer", "terminal"]) & np.all(np.isfinite(ds["xbar"].values), -1)


def test_group_a_buffered_steps_are_counted_and_stay_in_S(thesis):
    sc, d = thesis
    ds, s = simulate(sc, 6, 0, design=d)
    want = _buffered(ds).sum(axis=1)
    np.testing.assert_array_equal(s["buffered_steps"].to_numpy(int), want)
    assert want.sum() > 0  # C-A losses happen: Theorem 3 is tested
    assert (s["dev_outside_S_buffered"] == 0).all() and (s["dev_outside_S"] == 0).all()
    t = tube_check(s)
    assert t == {"buffered steps": int(want.sum()), "outside the tube": 0,
                 "outside the tube (all steps)": 0}  # fmt: skip


def test_too_small_S_fails_on_buffered_steps_only(thesis):
    """A wrong design: S scaled by 0.3 (not invariant) in the controller and in the check.
    New plans are put inside the small S by the OCP, so the steps that start one never
    count; the deviation leaves it along buffered plans, and only the buffered check sees
    it. With the true S the same episodes count 0 (previous test)."""
    sc, d = thesis
    S = d.sets["S"]
    small = dataclasses.replace(S, set=S.set.scale(0.3))
    bad = dataclasses.replace(d, sets={**d.sets, "S": small})
    ds, s = simulate(sc, 6, 0, design=bad, check_x0=False)
    assert (s["infeasible_steps"] == 0).all()
    assert s["dev_outside_S_buffered"].sum() > 0
    # every violation is on a buffered step: the other steps hold by the OCP
    assert (s["dev_outside_S"] == s["dev_outside_S_buffered"]).all()
    # recomputed here from the recorded arrays and the small S
    dev = ds["xhat"].values - ds["xbar"].values
    out = np.any(dev @ small.set.A.T - small.set.b > 1e-6, axis=-1)
    np.testing.assert_array_equal(s["dev_outside_S_buffered"].to_numpy(int),
                                  (out & _buffered(ds)).sum(axis=1))  # fmt: skip
    assert not (out & ~_buffered(ds)).any()


def test_perturbed_plan_counts_where_it_is(thesis):
    """The same offset of xbar counts as a buffered violation on a buffered step, and only in
    dev_outside_S on a step that starts a new plan."""
    sc, d = thesis
    ds, _ = simulate(sc, 2, 0, design=d)
    buf = _buffered(ds)
    new = ds["u_source"].values.astype(str) == "new"
    kb, kn = int(np.flatnonzero(buf[0])[0]), int(np.flatnonzero(new[1])[0])
    xbar = ds["xbar"].values.copy()
    xbar[0, kb] += 5.0
    xbar[1, kn] += 5.0
    ds = ds.copy(deep=True)
    ds["xbar"] = (ds["xbar"].dims, xbar)
    s = summarize(ds)
    assert s["dev_outside_S"].tolist() == [1, 1]
    assert s["dev_outside_S_buffered"].tolist() == [1, 0]


def test_group_b_has_no_buffered_step():
    """Group B applies zero on a C-A loss: no step runs on a buffered plan, so its check
    cannot fail and tests nothing (the report and the CLI say so)."""
    sc = load_scenario("thesis-ch2-groupB")
    ds, s = simulate(sc, 4, 0)
    assert (ds["u_source"].values.astype(str) == "zero").any()  # C-A losses did happen
    assert (s["buffered_steps"] == 0).all() and (s["dev_outside_S_buffered"] == 0).all()
    assert tube_check(s)["buffered steps"] == 0


def test_nominal_has_no_tube_check(thesis):
    sc = load_scenario("thesis-ch2", ["scheme=nominal"])
    _, s = simulate(sc, 1, 0)
    assert s["buffered_steps"].isna().all() and tube_check(s) is None


def test_coupled_unstable_four_states():
    """Not the thesis' plant: coupled, open-loop unstable, two outputs; (1, 1) links."""
    dt = 0.1
    Ac = np.array([[0, 1, 0, 0], [0.5, -0.2, 0.3, 0], [0, 0, 0, 1], [0.2, 0, -1.0, -0.1]])
    Bc = np.array([[0, 0], [1, 0], [0, 0], [0.3, 1]])
    A, B = c2d_zoh(Ac, Bc, dt)
    assert spectral_radius(A) > 1
    C = np.array([[1.0, 0, 0, 0], [0, 0, 1.0, 0]])
    Q, R = np.eye(4), 0.1 * np.eye(2)
    w, v = 1e-3 * np.ones(4), 1e-3 * np.ones(2)
    link = {"model": "bounded", "tau": 1, "T": 1}
    sc = scenario_from_arrays(
        A, B, C, scheme="dropout-output-feedback", W=(-w, w), V=(-v, v),
        X=(-3 * np.ones(4), 3 * np.ones(4)), U=(-5 * np.ones(2), 5 * np.ones(2)), Q=Q, R=R,
        N=8, K=dlqr(A, B, Q, R)[0], L=dual_gain(A, C, np.eye(4), np.eye(2)),
        sensor=link, actuator=link, x0=[0.3, 0, -0.2, 0], steps=30, disturbance="worst",
    )  # fmt: skip
    ds, s = simulate(sc, 8, 1)
    np.testing.assert_array_equal(s["buffered_steps"].to_numpy(int), _buffered(ds).sum(axis=1))
    assert s["buffered_steps"].sum() > 0
    bad = ["dev_outside_S", "dev_outside_S_buffered", "infeasible_steps"]
    assert (s[bad] == 0).all().all(), s[bad]
