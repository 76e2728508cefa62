"""Building scenarios from arrays (no python-control needed here)."""

from __future__ import annotations

import numpy as np
import pytest

from lossympc.errors import ScenarioError
from lossympc.models.lti import dlqr, dual_gain
from lossympc.scenarios import load_scenario
from lossympc.scenarios.build import scenario_data, scenario_from_arrays
from lossympc.sets.polytope import Polytope
from lossympc.sets.zonotope import Zonotope

SQ10 = np.sqrt(10.0)


def ch2_args(**changes) -> dict:
    """The thesis-ch2 scenario written as builder arguments."""
    args = dict(
        A=np.array([[1.0, 0.02], [0.0, 1.0]]),
        B=np.array([[0.002], [0.196]]),
        C=np.array([[1.0, 0.0]]),
        scheme="dropout-output-feedback",
        W=(-0.001 * np.ones(2), 0.001 * np.ones(2)),
        V=(np.array([-0.01]), np.array([0.01])),
        X=Polytope.from_box(-SQ10 * np.ones(2), SQ10 * np.ones(2)),
        U=Zonotope.from_box([-SQ10], [SQ10]),
        sensor={"model": "bounded", "tau": 2, "T": 3},
        actuator={"model": "bounded", "tau": np.int64(2), "T": np.int64(3)},
        Q=np.eye(2),
        R=0.1,
        N=np.int64(10),
        x0=np.array([2.0, 2.0]),
        e0=np.array([[0.04], [0.1]]),
        steps=50,
        seed=0,
        dt=0.02,
    )
    args.update(changes)
    return args


def tube4_args(**changes) -> dict:
    """A coupled, open-loop unstable 4-state plant with 2 inputs (never in the thesis)."""
    A = np.array(
        [
            [1.02, 0.10, 0.00, 0.05],
            [-0.05, 0.98, 0.10, 0.00],
            [0.00, 0.03, 1.01, 0.10],
            [0.02, 0.00, -0.08, 0.97],
        ]
    )
    B = np.array([[0.0, 0.0], [0.1, 0.0], [0.0, 0.0], [0.0, 0.1]])
    args = dict(
        A=A,
        B=B,
        scheme="tube",
        W=(-1e-3 * np.ones(4), 1e-3 * np.ones(4)),
        X=(-2 * np.ones(4), 2 * np.ones(4)),
        U=(-np.ones(2), np.ones(2)),
        Q=np.eye(4),
        R=np.eye(2),
        N=10,
        x0=np.zeros(4),
    )
    args.update(changes)
    return args


def one_line_error(**args) -> ScenarioError:
    with pytest.raises(ScenarioError) as info:
        scenario_from_arrays(**args)
    msg = str(info.value)
    assert "\n" not in msg, msg
    assert msg.startswith("scenario_from_arrays: "), msg
    return info.value


def test_arrays_give_the_builtin_scenario():
    """The thesis-ch2 data written as arrays (mixed set forms, NumPy ints, a column e0) is
    the same scenario as the built-in TOML file: the builder shares the TOML parse path."""
    sc = scenario_from_arrays(**ch2_args())
    ref = load_scenario("thesis-ch2")
    for k in ("A", "B", "C", "Q", "R", "x0", "e0"):
        np.testing.assert_allclose(getattr(sc, k), getattr(ref, k), err_msg=k)
    assert (sc.N, sc.steps, sc.seed, sc.scheme) == (ref.N, ref.steps, ref.seed, ref.scheme)
    assert sc.sensor == ref.sensor and sc.actuator == ref.actuator
    assert type(sc.actuator["tau"]) is int
    rng = np.random.default_rng(0)
    for name in ("W", "V", "X", "U"):
        D = rng.standard_normal((20, ref.sets[name].dim))
        np.testing.assert_allclose(sc.sets[name].support(D), ref.sets[name].support(D), atol=1e-9)
    assert sc.dt == 0.02 and ref.dt == 0.02  # system.dt of the TOML file
    assert sc.K is None and sc.L is None


def test_set_forms_agree():
    """A non-box zonotope, a polytope, a box pair and the TOML dict forms describe the
    same sets after the round trip through the scenario dict."""
    G = np.array(
        [[1e-3, 5e-4, 0.0, 0.0], [0.0, 5e-4, 1e-3, 0.0], [0, 0, 0, 1e-3], [2e-4, 0, 0, 1e-3]]
    )
    Wz = Zonotope(np.zeros(4), G)
    Xp = Polytope(np.vstack([np.eye(4), -np.eye(4), [[1, 1, 0, 0]]]), np.r_[2 * np.ones(8), 3.0])
    forms = {
        "W": [Wz, {"A": Wz.to_polytope().A, "b": Wz.to_polytope().b}],
        "X": [Xp, {"A": Xp.A.tolist(), "b": list(Xp.b)}],
        "U": [(-np.ones(2), np.ones(2)), {"lower": [-1, -1], "upper": [1, 1]},
              Polytope.from_box(-np.ones(2), np.ones(2))],
    }  # fmt: skip
    rng = np.random.default_rng(1)
    for name, variants in forms.items():
        ref = variants[0]
        D = rng.standard_normal((30, ref.dim if hasattr(ref, "dim") else 2))
        want = None
        for v in variants:
            sc = scenario_from_arrays(**tube4_args(**{name: v}))
            got = sc.sets[name].support(D)
            if want is None:
                want = got
                if hasattr(ref, "support"):
                    np.testing.assert_allclose(got, ref.support(D), atol=1e-9)
            np.testing.assert_allclose(got, want, atol=1e-9, err_msg=f"{name}: {v!r}")


class _Spec:
    """Stands in for a typed channel spec: anything with ``to_table()``."""

    def to_table(self) -> dict:
        return {"model": "bounded", "tau": np.int64(1), "T": np.int64(2)}


def test_channel_objects_and_names():
    sc = scenario_from_arrays(**ch2_args(sensor=_Spec(), actuator="none"))
    assert sc.sensor == {"model": "bounded", "tau": 1, "T": 2}
    assert sc.actuator == {"model": "none"}


def test_scenario_data_is_plain_toml_data():
    data = scenario_data(
        **{k: v for k, v in ch2_args().items() if k != "dt"}, K=[[-1.0, -2.0]],
        gain_convention="python-control",
    )  # fmt: skip

    def plain(x):
        if isinstance(x, dict):
            return all(isinstance(k, str) and plain(v) for k, v in x.items())
        if isinstance(x, list):
            return all(plain(v) for v in x)
        return type(x) in (int, float, str, bool)

    assert plain(data)
    assert data["design"]["K"] == [[1.0, 2.0]]  # negated into u = K x


def test_gains_in_both_conventions():
    A, B, C = ch2_args()["A"], ch2_args()["B"], ch2_args()["C"]
    K, _ = dlqr(A, B, np.eye(2), np.array([[0.1]]))
    L = dual_gain(A, C, np.eye(2), np.eye(1))
    sc = scenario_from_arrays(**ch2_args(K=K, L=L))
    np.testing.assert_array_equal(sc.K, K)
    np.testing.assert_array_equal(sc.L, L)
    sc2 = scenario_from_arrays(**ch2_args(K=-K, L=-L, gain_convention="python-control"))
    np.testing.assert_array_equal(sc2.K, K)
    np.testing.assert_array_equal(sc2.L, L)


def test_wrong_sign_gain_gets_the_convention_hint():
    A, B, C = ch2_args()["A"], ch2_args()["B"], ch2_args()["C"]
    K, _ = dlqr(A, B, np.eye(2), np.array([[0.1]]))
    L = dual_gain(A, C, np.eye(2), np.eye(1))
    err = one_line_error(**ch2_args(K=-K))  # a python-control gain passed as lossympc's
    assert err.key == "design.K"
    assert "argument K (design.K)" in str(err)
    assert "gain_convention='python-control'" in str(err)
    err = one_line_error(**ch2_args(K=K, gain_convention="python-control"))
    assert "gain_convention='lossympc'" in str(err)
    err = one_line_error(**ch2_args(K=K, L=-L))
    assert "argument L (design.L)" in str(err) and "gain_convention='python-control'" in str(err)
    # a gain that stabilizes with neither sign: no convention hint
    err = one_line_error(**ch2_args(K=np.zeros((1, 2))))
    assert "does not stabilize" in str(err) and "did you pass" not in str(err)


class _FakeStateSpace:
    A = B = C = D = np.eye(2)
    dt = 0.1


@pytest.mark.parametrize(
    "change, names",
    [
        (dict(B=np.ones((3, 2))), "argument B (system.B)"),
        (dict(B=np.ones(4)), "argument B (system.B)"),
        (dict(A=np.ones((4, 3))), "argument A (system.A)"),
        (dict(A=_FakeStateSpace()), "scenario_from_statespace"),
        (dict(C=np.ones((2, 4)), D=np.ones((2, 2))), "argument D"),
        (dict(gain_convention="matlab"), "gain_convention"),
        (dict(gain_convention="python_control"), "did you mean 'python-control'"),
        (dict(W=(-np.ones(3), np.ones(3))), "argument W (sets.W)"),
        (dict(W=0.1), "argument W (sets.W)"),
        (dict(X=(np.ones(4), -np.ones(4))), "argument X (sets.X)"),
        (dict(U=(-np.ones(2), np.ones(2), 0)), "argument U (sets.U)"),
        (dict(Q=np.triu(np.ones((4, 4)))), "argument Q (design.Q)"),
        (dict(R=np.zeros((2, 2))), "argument R (design.R)"),
        (dict(Q=np.full((4, 4), np.nan)), "argument Q (design.Q[0][0])"),
        (dict(N=0), "argument N (design.N)"),
        (dict(x0=np.zeros(3)), "argument x0 (simulation.x0)"),
        (dict(K=np.zeros((4, 2))), "argument K (design.K)"),
        (dict(sensor=3), "argument sensor (network.sensor)"),
        (dict(sensor={"model": "bounded", "tau": 0, "T": 1}), "network.sensor.tau"),
        (dict(scheme="mpc"), "argument scheme"),
        (dict(scheme="output-feedback-tube", C=np.eye(4)), "argument V (sets.V)"),
        (dict(dt=-0.1), "argument dt"),
        (dict(dt="fast"), "argument dt"),
    ],
)
def test_bad_input_names_the_argument(change, names):
    err = one_line_error(**tube4_args(**change))
    assert names in str(err), str(err)


def test_zero_d_accepted():
    sc = scenario_from_arrays(**tube4_args(C=np.eye(4)[:2], D=np.zeros((2, 2))))
    assert sc.p == 2


def test_typed_channel_spec_with_design_bounds():
    """The README's probabilistic link with design bounds, as a typed ChannelSpec and as a
    dict, reaches the dropout design as the bounded (2, 3) link (runs once the typed
    channel specification, lossympc.network.spec, is on the branch)."""
    spec = pytest.importorskip("lossympc.network.spec")
    from lossympc.control.design import channel_bounds, design_from_scenario

    table = {"model": "bernoulli", "p": 0.2, "tau": 2, "T": 3}
    a = ch2_args()
    K, _ = dlqr(a["A"], a["B"], np.eye(2), np.array([[1e-4]]))
    L = dual_gain(a["A"], a["C"], np.eye(2), 100.0 * np.eye(1))
    sc = scenario_from_arrays(
        **ch2_args(sensor=spec.ChannelSpec.parse(table, "sensor"), actuator=table, K=K, L=L)
    )
    assert sc.sensor == table and sc.actuator == table
    assert channel_bounds(sc.sensor, "sensor") == channel_bounds(sc.actuator, "actuator") == (2, 3)
    design = design_from_scenario(sc)
    assert design.info["sensor_bounds"] == design.info["actuator_bounds"] == [2, 3]
    assert all(s.certificate.passed for s in design.sets.values())
