"""Scenarios from python-control StateSpace objects: design, simulate, gain conventions."""

from __future__ import annotations

import numpy as np
import pytest

control = pytest.importorskip("control")
signal = pytest.importorskip("scipy.signal")

from lossympc.control.design import design_from_scenario  # noqa: E402
from lossympc.errors import ScenarioError  # noqa: E402
from lossympc.scenarios.build import scenario_from_arrays, scenario_from_statespace  # noqa: E402
from lossympc.sim.linear import simulate  # noqa: E402

DT = 0.1
V_MAX = 0.8  # velocity limit: active on the way from X0 to the origin


def two_masses() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Two masses (1 kg, 0.5 kg) joined by a spring (1 N/m) and a damper (0.2 N s/m), a
    force on each; states (p1, p2, v1, v2), outputs the two positions. Continuous time."""
    k, c, m1, m2 = 1.0, 0.2, 1.0, 0.5
    Ac = np.array(
        [
            [0, 0, 1, 0],
            [0, 0, 0, 1],
            [-k / m1, k / m1, -c / m1, c / m1],
            [k / m2, -k / m2, c / m2, -c / m2],
        ]
    )
    Bc = np.array([[0, 0], [0, 0], [1 / m1, 0], [0, 1 / m2]])
    Cc = np.array([[1.0, 0, 0, 0], [0, 1.0, 0, 0]])
    return Ac, Bc, Cc


def discrete_two_masses():
    Ac, Bc, Cc = two_masses()
    Ad, Bd, Cd, _, _ = signal.cont2discrete((Ac, Bc, Cc, np.zeros((2, 2))), DT, method="zoh")
    return control.ss(Ad, Bd, Cd, 0, DT)


Q4 = np.diag([10.0, 10.0, 1.0, 1.0])
R2 = 0.1 * np.eye(2)
LIM = np.array([2.0, 2.0, V_MAX, V_MAX])
X0 = np.array([1.2, -1.0, 0.0, 0.0])


def masses_options(scheme: str, **changes) -> dict:
    opts = dict(
        scheme=scheme,
        W=(-np.array([1e-3, 1e-3, 5e-3, 5e-3]), np.array([1e-3, 1e-3, 5e-3, 5e-3])),
        X=(-LIM, LIM),
        U=(-2 * np.ones(2), 2 * np.ones(2)),
        Q=Q4,
        R=R2,
        N=20,
        x0=X0,
        steps=60,
        disturbance="worst",
        name="two-masses",
    )
    opts.update(changes)
    return opts


def check_closed_loop(sc, design, episodes: int, settle: float) -> np.ndarray:
    """Simulate; check every state in X and input in U (independently of the engine's
    summary) and that ||x|| has dropped to ``settle`` times ||x0|| by the end."""
    ds, _ = simulate(sc, episodes=episodes, design=design)
    x = np.concatenate([ds["x"].values, ds["x_final"].values[:, None, :]], axis=1)
    u = ds["u"].values
    assert ds["feasible"].values.all()
    assert sc.X.contains_points(x.reshape(-1, sc.n), tol=1e-7).all(), np.abs(x).max(axis=(0, 1))
    assert sc.U.contains_points(u.reshape(-1, sc.m), tol=1e-7).all()
    final = np.linalg.norm(ds["x_final"].values, axis=1)
    assert final.max() <= settle * np.linalg.norm(sc.x0), final
    return x


def test_two_masses_tube_from_statespace():
    """Coupled 4-state, 2-output plant given as control.ss(A, B, C, 0, dt): tube design,
    worst-case disturbances, the velocity limit is reached and never exceeded."""
    sys = discrete_two_masses()
    sc = scenario_from_statespace(sys, **masses_options("tube"))
    assert sc.dt == DT and (sc.n, sc.m, sc.p) == (4, 2, 2)
    np.testing.assert_array_equal(sc.A, sys.A)
    design = design_from_scenario(sc)
    assert design.sets["Z"].certificate.passed and design.info["x0_feasible"]
    x = check_closed_loop(sc, design, episodes=3, settle=0.05)
    # the constraint was active, so "X held" is a real check
    assert np.abs(x[..., 2:]).max() > 0.97 * V_MAX


def test_two_masses_nominal_from_statespace():
    sys = discrete_two_masses()
    sc = scenario_from_statespace(sys, **masses_options("nominal", disturbance="uniform", W=(
        -1e-4 * np.ones(4), 1e-4 * np.ones(4)), X=(-2 * np.ones(4), 2 * np.ones(4))))  # fmt: skip
    design = design_from_scenario(sc)
    assert design.info["x0_feasible"]
    check_closed_loop(sc, design, episodes=2, settle=0.02)


def test_dlqr_gain_with_python_control_convention():
    """K from control.dlqr (u = -K x) passed with gain_convention='python-control' gives the
    same design as lossympc's own LQR gain; without the option it is refused with a hint."""
    sys = discrete_two_masses()
    K_pc, _, _ = control.dlqr(sys.A, sys.B, Q4, R2)
    sc_pc = scenario_from_statespace(
        sys, **masses_options("tube", K=K_pc, gain_convention="python-control")
    )
    sc_own = scenario_from_statespace(sys, **masses_options("tube"))  # K designed by lossympc
    sc_neg = scenario_from_statespace(sys, **masses_options("tube", K=-K_pc))
    np.testing.assert_allclose(sc_pc.K, -K_pc)
    d_pc, d_own, d_neg = (design_from_scenario(s) for s in (sc_pc, sc_own, sc_neg))
    np.testing.assert_allclose(d_pc.K, d_own.K, rtol=1e-6, atol=1e-9)
    rng = np.random.default_rng(3)
    D = rng.standard_normal((40, 4))
    for name in ("X_bar", "X_f"):
        for other in (d_own, d_neg):
            np.testing.assert_allclose(
                getattr(d_pc, name).support(D), getattr(other, name).support(D), rtol=1e-5
            )
    np.testing.assert_allclose(
        d_pc.sets["Z"].set.support(D), d_own.sets["Z"].set.support(D), rtol=1e-5
    )
    check_closed_loop(sc_pc, d_pc, episodes=1, settle=0.05)
    with pytest.raises(ScenarioError) as info:
        scenario_from_statespace(sys, **masses_options("tube", K=K_pc))
    msg = str(info.value)
    assert "argument K (design.K)" in msg and "gain_convention='python-control'" in msg
    assert "\n" not in msg


class _ChannelSpec:
    """Any object with to_table() is a channel (the typed ChannelSpec's interface)."""

    def __init__(self, **table):
        self.table = table

    def to_table(self) -> dict:
        return dict(self.table)


def test_dropout_output_feedback_with_python_control_gains():
    """The dropout scheme on the thesis' 2-state plant (today's set engine does not yet
    converge for coupled 4-state dropout sets), built from control.ss with K and L from
    control.dlqr in python-control's convention, lossy (2, 3) links on both channels."""
    A = np.array([[1.0, 0.02], [0.0, 1.0]])
    B = np.array([[0.002], [0.196]])
    C = np.array([[1.0, 0.0]])
    sys = control.ss(A, B, C, 0, 0.02)
    K_pc, _, _ = control.dlqr(A, B, np.eye(2), 1e-4)
    Lt, _, _ = control.dlqr(A.T, C.T, np.eye(2), 100.0)  # dual LQR: observer A - L C
    L_pc = Lt.T
    box = np.sqrt(10.0) * np.ones(2)
    sc = scenario_from_statespace(
        sys,
        scheme="dropout-output-feedback",
        W=(-1e-3 * np.ones(2), 1e-3 * np.ones(2)),
        V=([-0.01], [0.01]),
        X=(-box, box),
        U=([-np.sqrt(10.0)], [np.sqrt(10.0)]),
        sensor=_ChannelSpec(model="bounded", tau=2, T=3),
        actuator={"model": "bounded", "tau": 2, "T": 3},
        Q=np.eye(2),
        R=0.1,
        N=10,
        x0=[2.0, 2.0],
        e0=[0.04, 0.1],
        steps=250,
        K=K_pc,
        L=L_pc,
        gain_convention="python-control",
    )
    np.testing.assert_allclose(sc.L, -L_pc)
    assert np.max(np.abs(np.linalg.eigvals(sc.A + sc.L @ sc.C))) < 1
    design = design_from_scenario(sc)
    assert "gain_search" not in design.info  # the given gains were used
    np.testing.assert_allclose(design.K, -K_pc)
    assert all(s.certificate.passed for s in design.sets.values())
    ds, _ = simulate(sc, episodes=4, design=design)
    assert not ds["y_received"].values.all() and not ds["u_received"].values.all()
    x = np.concatenate([ds["x"].values, ds["x_final"].values[:, None, :]], axis=1)
    assert sc.X.contains_points(x.reshape(-1, 2), tol=1e-7).all()
    assert sc.U.contains_points(ds["u"].values.reshape(-1, 1), tol=1e-7).all()
    assert np.linalg.norm(ds["x_final"].values, axis=1).max() < 0.05 * np.linalg.norm(sc.x0)


def test_continuous_time_refused_or_discretized():
    Ac, Bc, Cc = two_masses()
    sys_c = control.ss(Ac, Bc, Cc, 0)
    with pytest.raises(ScenarioError, match="continuous-time.*discretize"):
        scenario_from_statespace(sys_c, **masses_options("tube"))
    sc = scenario_from_statespace(sys_c, dt=0.05, **masses_options("nominal"))
    Ad, Bd, *_ = signal.cont2discrete((Ac, Bc, Cc, np.zeros((2, 2))), 0.05, method="zoh")
    np.testing.assert_allclose(sc.A, Ad, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(sc.B, Bd, rtol=1e-10, atol=1e-12)
    np.testing.assert_array_equal(sc.C, Cc)
    assert sc.dt == 0.05
    assert not np.allclose(sc.A, Ac)


def test_time_base_rules():
    sys = discrete_two_masses()
    assert scenario_from_statespace(sys, dt=DT, **masses_options("tube")).dt == DT
    with pytest.raises(ScenarioError, match=r"argument dt: is 0.2 s but sys is discrete"):
        scenario_from_statespace(sys, dt=0.2, **masses_options("tube"))
    unspecified = control.ss(sys.A, sys.B, sys.C, 0, True)
    assert scenario_from_statespace(unspecified, **masses_options("tube")).dt is None
    assert scenario_from_statespace(unspecified, dt=0.3, **masses_options("tube")).dt == 0.3
    no_base = control.ss(sys.A, sys.B, sys.C, 0, None)
    with pytest.raises(ScenarioError, match="unspecified time base"):
        scenario_from_statespace(no_base, **masses_options("tube"))


@pytest.mark.parametrize(
    "make, options, names",
    [
        (lambda s: control.ss(s.A, s.B, s.C, np.ones((2, 2)), DT), {}, "nonzero D"),
        (lambda s: control.tf([1], [1, 1], DT), {}, "expected a control.StateSpace"),
        (lambda s: s.A, {}, "argument sys"),
        (lambda s: s, {"B": np.eye(4)}, "argument B (system.B): is taken from sys"),
        (lambda s: s, {"gain_convention": "textbook"}, "argument gain_convention"),
        (lambda s: s, {"X": (-np.ones(2), np.ones(2))}, "argument X (sets.X)"),
        (lambda s: s, {"bogus": 1}, "unexpected keyword argument 'bogus'"),
    ],
)
def test_bad_statespace_inputs(make, options, names):
    sys = discrete_two_masses()
    with pytest.raises(ScenarioError) as info:
        scenario_from_statespace(make(sys), **masses_options("tube", **options))
    msg = str(info.value)
    assert names in msg and "\n" not in msg, msg
    assert msg.startswith("scenario_from_statespace: ")


def test_arrays_builder_points_to_statespace_builder():
    with pytest.raises(ScenarioError, match="scenario_from_statespace"):
        scenario_from_arrays(discrete_two_masses(), np.eye(4), **masses_options("tube"))
