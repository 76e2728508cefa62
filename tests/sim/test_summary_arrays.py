"""The summary rows (``summary_from_arrays`` and ``summarize`` of the dataset) against a
plain per-episode, per-step reference written here: a 5-state, 3-output, 2-input system
with random facets (points on both sides of every set), dropouts on both links,
infeasible steps, unknown nominal states (NaN ``xbar``), a diverged step (1e200 in x) and
points within 1e-9 of a facet's tolerance; the block size of the membership check is
shrunk so that blocks end inside an episode and the last block is partial."""

from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest

from lossympc.sets import Polytope
from lossympc.sim import results
from lossympc.sim.results import dataset_from_arrays, summarize, summary_from_arrays

TOL = 1e-6
SOURCES = np.array(["new", "buffer", "terminal", "zero", "none"])


def _polytope(rng: np.random.Generator, n: int, facets: int, radius: float) -> Polytope:
    A = rng.normal(size=(facets, n))
    A /= np.linalg.norm(A, axis=1, keepdims=True)
    return Polytope(A, radius * rng.uniform(0.5, 1.5, size=facets))


def _problem(rng: np.random.Generator, scheme: str, n: int = 5, m: int = 2, p: int = 3):
    X = Polytope.from_box([-2.0] * n, [2.0] * n)
    U = Polytope.from_box([-1.0] * m, [1.0] * m)
    tube = "Z" if scheme == "tube" else "S"
    sets = {"E": _polytope(rng, n, 23, 0.8), tube: _polytope(rng, n, 19, 0.9)}
    design = SimpleNamespace(
        scheme=scheme, N=4, K=np.zeros((m, n)), L=None, P=np.eye(n), X=X, U=U,
        X_bar=X, U_bar=U, info={"x0_feasible": True},
        sets={k: SimpleNamespace(set=v) for k, v in sets.items()},
    )  # fmt: skip
    Q = np.diag(rng.uniform(0.5, 2.0, n))
    R = np.diag(rng.uniform(0.5, 2.0, m))
    scenario = SimpleNamespace(
        name="coupled-5", disturbance="box", noise="box", Q=Q, R=R, x0=np.zeros(n),
        e0=None, sensor={"model": "bernoulli", "p": 0.3}, actuator={"model": "bernoulli",
        "p": 0.2}, dt=0.1,
    )  # fmt: skip
    return scenario, design


def _arrays(rng: np.random.Generator, design, E: int = 13, steps: int = 11, p: int = 3):
    n, m = design.K.shape[1], design.K.shape[0]
    x = rng.normal(scale=0.9, size=(E, steps, n))
    xhat = x + rng.normal(scale=0.35, size=x.shape)
    xbar = xhat + rng.normal(scale=0.4, size=x.shape)
    xbar[rng.random((E, steps)) < 0.2] = np.nan  # no nominal state on these steps
    x[2, 4] = [1e200, 0.0, 0.0, 0.0, 0.0]  # a diverged step (its cost overflows)
    # points within 1e-9 of the tolerance of a facet of E, just inside and just outside
    Ea, Eb = np.asarray(design.sets["E"].set.A), np.asarray(design.sets["E"].set.b)
    for e, (k, sign) in enumerate([(0, -1), (3, 1), (7, -1), (10, 1)]):
        row = e % len(Eb)
        xhat[e + 5, k] = 0.0
        x[e + 5, k] = Ea[row] * (Eb[row] + TOL + sign * 1e-9)
    u = rng.normal(scale=0.7, size=(E, steps, m))
    return {
        "x": x, "xhat": xhat, "xbar": xbar, "u": u, "y": rng.normal(size=(E, steps, p)),
        "y_received": rng.random((E, steps)) < 0.7,
        "u_received": rng.random((E, steps)) < 0.8,
        "u_source": SOURCES[rng.integers(0, len(SOURCES), size=(E, steps))].astype("<U8"),
        "feasible": rng.random((E, steps)) < 0.85,
        "status": np.where(rng.random((E, steps)) < 0.85, "solved", "infeas").astype("<U7"),
        "solve_time": rng.random((E, steps)) * 1e-4, "step_time": rng.random((E, steps)) * 1e-4,
        "x_final": rng.normal(scale=1.2, size=(E, n)),
        "xhat_final": rng.normal(scale=1.2, size=(E, n)),
        "episode": np.arange(100, 100 + E, dtype=np.int64),
    }  # fmt: skip


def _outside(z: np.ndarray, P) -> bool:
    A, b = np.asarray(P.A, float), np.asarray(P.b, float)
    return bool(np.any(A @ z - b > TOL))


def _reference(a: dict, scenario, design, seed: int) -> pd.DataFrame:
    """One episode and one step at a time, as the module docstring defines the columns."""
    tube_name = "Z" if design.scheme == "tube" else "S"
    E_set, T = design.sets["E"].set, design.sets[tube_name].set
    parts = [E_set, T]
    H = np.vstack([P.A for P in parts])
    h = sum(P.support(H) for P in parts)
    rows = []
    for e in range(a["x"].shape[0]):
        xs = np.vstack([a["x"][e], a["x_final"][e]])
        xh = np.vstack([a["xhat"][e], a["xhat_final"][e]])
        steps = a["x"].shape[1]
        state_ex = max(max(float(np.max(design.X.A @ z - design.X.b)), 0.0) for z in xs)
        input_ex = max(max(float(np.max(design.U.A @ v - design.U.b)), 0.0) for v in a["u"][e])
        base = a["x"][e] if tube_name == "Z" else a["xhat"][e]
        out = tested = out_tested = 0
        for k in range(steps):
            dev = base[k] - a["xbar"][e, k]
            if not np.all(np.isfinite(dev)):
                continue
            bad = _outside(dev, T)
            src = str(a["u_source"][e, k])
            test = src in ("buffer", "terminal") or (
                tube_name == "Z" and not a["y_received"][e, k])
            out += bad
            tested += test
            out_tested += bad and test
        with np.errstate(over="ignore"):
            cost = sum(float(a["x"][e, k] @ scenario.Q @ a["x"][e, k]
                             + a["u"][e, k] @ scenario.R @ a["u"][e, k]) for k in range(steps))
        rows.append({
            "episode": int(a["episode"][e]), "seed": seed,
            "sensor_drop_rate": 1.0 - a["y_received"][e].mean(),
            "actuator_drop_rate": 1.0 - a["u_received"][e].mean(),
            "max_state_excess": state_ex, "max_input_excess": input_ex,
            "infeasible_steps": int((~a["feasible"][e]).sum()),
            "error_outside_E": sum(_outside(xs[k] - xh[k], E_set) for k in range(steps + 1)),
            "dev_outside_S": out, "buffered_steps": tested, "dev_outside_S_buffered": out_tested,
            "cost": cost, "final_distance": float(np.linalg.norm(a["x_final"][e])),
            "converged": not bool(np.any(H @ a["x_final"][e] - h > TOL)),
        })  # fmt: skip
    return pd.DataFrame(rows)


@pytest.mark.parametrize("scheme", ["dropout-output-feedback", "tube"])
@pytest.mark.parametrize("block", [7 * 23 * 5, 2**17])  # 7 points a block for E; default
def test_summary_rows_match_a_plain_per_step_reference(scheme, block, monkeypatch):
    monkeypatch.setattr(results, "_BLOCK", block)
    rng = np.random.default_rng(11 if scheme == "tube" else 5)
    scenario, design = _problem(rng, scheme)
    arrays = _arrays(rng, design)
    with np.errstate(over="ignore"):
        got = summary_from_arrays(arrays, scenario, design, 3)
    ref = _reference(arrays, scenario, design, 3)
    assert list(got.columns) == list(ref.columns)
    for col in ref.columns:
        want, have = ref[col].to_numpy(), got[col].to_numpy()
        if col in ("cost", "sensor_drop_rate", "actuator_drop_rate", "final_distance"):
            np.testing.assert_allclose(have.astype(float), want.astype(float), rtol=1e-12,
                                       err_msg=col)  # fmt: skip
        else:
            np.testing.assert_array_equal(have.astype(want.dtype), want, err_msg=col)
    # the cases the reference has to tell apart are there
    assert 0 < got["error_outside_E"].sum() < 12 * 13
    assert 0 < got["dev_outside_S_buffered"].sum() < got["dev_outside_S"].sum()
    assert got["infeasible_steps"].sum() > 0 and 0 < got["converged"].sum() < 13
    assert got["max_state_excess"][2] > 1e199 and np.isinf(got["cost"]).sum() == 1
    # the dataset path gives the same frame (dtypes included)
    ds = dataset_from_arrays(arrays, scenario, design, 3)
    with np.errstate(over="ignore"):
        pd.testing.assert_frame_equal(summarize(ds), got)
    assert json.loads(ds.attrs["Q"]) == scenario.Q.tolist()


def test_a_diverged_episode_breaks_the_state_constraint():
    """A state that overflowed (inf, or NaN from inf - inf) is an excess of +inf, counted as
    a broken constraint; before, A x - b gave NaN, which compares as inside."""
    rng = np.random.default_rng(5)
    scenario, design = _problem(rng, "dropout-output-feedback")
    arrays = _arrays(rng, design)
    arrays["x"][0, 4, 1] = np.inf
    arrays["x"][1, 6, 0] = np.nan
    arrays["u"][3, 2, 0] = -np.inf
    with np.errstate(over="ignore", invalid="ignore"):
        got = summary_from_arrays(arrays, scenario, design, 3)
    assert np.isinf(got["max_state_excess"][[0, 1]]).all()
    assert np.isinf(got["max_input_excess"][3])
    finite = np.isfinite(arrays["x"]).all(axis=(1, 2))
    finite &= np.isfinite(arrays["x_final"]).all(axis=1)
    assert np.isfinite(got["max_state_excess"][finite]).all()
    counts = results.violation_counts(got)
    assert counts["state constraint broken"] >= 2 and counts["input constraint broken"] >= 1


def test_points_at_the_tolerance_are_told_apart():
    """A point 1e-9 beyond the tolerance of one of 66 facets is outside, one 1e-9 inside is
    not, in every block position (the block boundary falls on every offset)."""
    rng = np.random.default_rng(2)
    P = _polytope(rng, 3, 66, 1.0)
    A, b = np.asarray(P.A), np.asarray(P.b)
    pts = np.zeros((50, 3))
    want = np.zeros(50, dtype=bool)
    for i in range(50):
        sign = 1 if i % 3 else -1
        pts[i] = A[i % 66] * (b[i % 66] + TOL + sign * 1e-9)
        want[i] = bool(np.any(A @ pts[i] - b > TOL))
    assert 0 < want.sum() < 50
    for points in (1, 4, 7, 49, 50, 2048):  # points a block
        old, results._BLOCK = results._BLOCK, points * 66 * 3
        try:
            np.testing.assert_array_equal(results._outside(pts, (A, b), TOL), want)
            np.testing.assert_array_equal(
                results._outside(pts.reshape(5, 10, 3), (A, b), TOL), want.reshape(5, 10))
        finally:
            results._BLOCK = old
    nan_row = np.array([[np.nan, 0.0, 0.0]])  # a NaN point counts as inside
    assert not results._outside(nan_row, (A, b), TOL)[0]
    # an infinite coordinate: NaN on the row that ignores it (0 * inf), +inf on the other:
    # outside, as np.any(A z - b > tol) says (a plain max over the rows would give NaN)
    box = (np.eye(2), np.ones(2))
    with np.errstate(invalid="ignore"):
        assert results._outside(np.array([[np.inf, 0.0]]), box, TOL).tolist() == [True]
