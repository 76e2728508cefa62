"""python-control out: designed gains in its convention and closed loops as StateSpace."""

from __future__ import annotations

import numpy as np
import pytest

control = pytest.importorskip("control")

from lossympc.control.design import design_output_feedback_tube, design_tube  # noqa: E402
from lossympc.control.interop import InteropError, design_gains, to_statespace  # noqa: E402
from lossympc.estimation.observer import IntermittentObserver  # noqa: E402
from lossympc.models.lti import dlqr, dual_gain  # noqa: E402
from lossympc.sets.polytope import Polytope  # noqa: E402

# a coupled, open-loop unstable 3-state plant with 2 inputs and 2 outputs
A = np.array([[1.05, 0.2, 0.0], [0.0, 0.95, 0.15], [0.1, 0.0, 1.02]])
B = np.array([[0.0, 0.1], [0.1, 0.0], [0.05, 0.05]])
C = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
W = Polytope.from_box(-1e-3 * np.ones(3), 1e-3 * np.ones(3))
V = Polytope.from_box(-1e-3 * np.ones(2), 1e-3 * np.ones(2))
X = Polytope.from_box(-5 * np.ones(3), 5 * np.ones(3))
U = Polytope.from_box(-5 * np.ones(2), 5 * np.ones(2))


@pytest.fixture(scope="module")
def of_design():
    K, _ = dlqr(A, B, np.eye(3), np.eye(2))
    L = dual_gain(A, C, np.eye(3), np.eye(2))
    return design_output_feedback_tube(A, B, C, W, V, X, U, np.eye(3), np.eye(2), 5, K=K, L=L)


def test_closed_loop_matches_python_control_feedback(of_design):
    """python-control closing its own loop u = -K_pc y around the plant (y = x) gives the
    closed-loop system to_statespace builds: the sign conventions agree."""
    K_pc, L_pc = design_gains(of_design)
    np.testing.assert_allclose(K_pc, -of_design.K)
    np.testing.assert_allclose(L_pc, -of_design.L)
    plant = to_statespace(of_design, "plant", dt=0.1)
    np.testing.assert_array_equal(plant.C, C)
    state_plant = control.ss(A, B, np.eye(3), 0, 0.1)
    loop = control.feedback(state_plant, control.ss([], [], [], K_pc, 0.1))  # u = -K_pc x
    cl = to_statespace(of_design, "closed_loop", dt=0.1)
    np.testing.assert_allclose(cl.A, loop.A, atol=1e-12)
    np.testing.assert_allclose(cl.C[3:], of_design.K)  # second output block: u = K x
    assert cl.dt == 0.1 and cl.ninputs == 3 and cl.noutputs == 5
    assert max(abs(control.poles(cl))) < 1


def test_observer_system_matches_the_observer(of_design):
    """The observer error system, driven by (w, v), reproduces x - xhat of lossympc's own
    observer with every measurement received."""
    sys_e = to_statespace(of_design, "observer")
    assert sys_e.dt is True
    rng = np.random.default_rng(0)
    steps = 30
    w = rng.uniform(-1e-3, 1e-3, (steps, 3))
    v = rng.uniform(-1e-3, 1e-3, (steps, 2))
    u = rng.uniform(-1, 1, (steps, 2))
    obs = IntermittentObserver(A, B, C, of_design.L)
    x, xhat = np.array([0.5, -0.2, 0.1]), np.zeros(3)
    errors = []
    for k in range(steps):
        errors.append(x - xhat)
        y = C @ x + v[k]
        xhat = obs.step(xhat, u[k], y)
        x = A @ x + B @ u[k] + w[k]
    resp = control.forced_response(sys_e, U=np.hstack([w, v]).T, X0=np.array([0.5, -0.2, 0.1]))
    np.testing.assert_allclose(resp.outputs.T, np.array(errors), atol=1e-12)
    np.testing.assert_allclose(
        np.sort_complex(control.poles(sys_e)),
        np.sort_complex(np.linalg.eigvals(A - design_gains(of_design)[1] @ C)),
    )


def test_state_feedback_design_has_no_observer_system():
    d = design_tube(A, B, W, X, U, np.eye(3), np.eye(2), 5)
    assert design_gains(d, "lossympc")[1] is None
    with pytest.raises(InteropError, match="which: 'observer' needs an output-feedback"):
        to_statespace(d, "observer")
    with pytest.raises(InteropError, match="which: unknown value 'loop'"):
        to_statespace(d, "loop")
    with pytest.raises(InteropError, match="dt: must be"):
        to_statespace(d, dt=-1.0)
    with pytest.raises(ValueError, match="convention: unknown value"):
        design_gains(d, "matlab")
