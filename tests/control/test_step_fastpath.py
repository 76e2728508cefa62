"""The optimized online step (controller + actuator buffer) against a plain reference.

The reference below is written straight from (2.6), (2.23), (2.25) and the controller's
documented bookkeeping, with no reuse: every QP is solved by ``daqp.solve`` on the
unprocessed ``G z <= g0 + S x`` of :meth:`ParametricQP.data`, the prediction by
:meth:`LinearMPC.predict`, the estimate by :meth:`IntermittentObserver.step`, the buffer
by explicit cases. Both are driven by the same measurements on a coupled, non-normal,
open-loop unstable 4-state plant with 2 inputs and 2 outputs, with long C-A loss runs
(the terminal law is reached) and S-C losses, for all four schemes.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from lossympc.control.controllers import ControllerError, make_controller
from lossympc.control.design import Design
from lossympc.control.qp import solve_daqp_raw
from lossympc.estimation.observer import IntermittentObserver
from lossympc.models.lti import dlqr, dual_gain
from lossympc.network.buffer import ActuatorBuffer, ActuatorBufferError, ControlPacket
from lossympc.sets.polytope import Polytope

N = 4


def coupled_design(scheme: str) -> tuple[Design, SimpleNamespace]:
    rng = np.random.default_rng(4)
    n, m, p = 4, 2, 2
    A = np.eye(n) + 0.08 * rng.normal(size=(n, n)) + 0.05 * np.triu(np.ones((n, n)), 1)
    B = rng.normal(size=(n, m)) * 0.4
    C = rng.normal(size=(p, n))
    Q, R = np.eye(n), 0.1 * np.eye(m)
    K, P = dlqr(A, B, Q, R)
    L = dual_gain(A, C, np.eye(n), np.eye(p))
    box = Polytope.from_box
    # a tube that is not a box (rows on sums of coordinates too): general two-sided rows
    H = np.vstack([np.eye(n), -np.eye(n), [[1, 1, 0, 0], [-1, -1, 0, 0], [0, 1, -1, 1]]])
    tube = SimpleNamespace(set=Polytope(H, np.full(H.shape[0], 0.06)))
    d = Design(
        scheme=scheme, A=A, B=B, K=K, P=P, N=N,
        X_bar=box([-3.0] * n, [3.0] * n), U_bar=box([-2.0] * m, [2.0] * m),
        X_f=box([-1.0] * n, [1.0] * n), sets={"S": tube, "Z": tube}, L=L, C=C,
    )  # fmt: skip
    return d, SimpleNamespace(Q=Q, R=R)


class Reference:
    """The online step written plainly (see the module docstring)."""

    def __init__(self, ctrl, d):
        self.mpc, self.d = ctrl.mpc, d
        self.n, self.m = d.B.shape
        self.tube = ctrl.mpc.initial == "tube"
        self.feedback, self.on_loss = ctrl.feedback, ctrl.on_loss
        self.obs = IntermittentObserver(d.A, d.B, d.C, d.L) if ctrl.output_feedback else None
        self.PhiK = d.A + d.B @ d.K

    def reset(self, xhat0):
        self.xhat = np.array(xhat0, float)
        self.cand = None  # (ubar, xbar) of the current solution
        self.plan = None  # (ubar, xbar) of the active plan
        self.p = -1
        self.xbar = np.full(self.n, np.nan)
        self.buf_plan = self.buf_xN = self.buf_p = None
        self.buf_x = None

    def step(self, y):
        if y is not None:
            if self.obs is None:
                self.xhat = np.array(y, float)
        self.y = None if y is None else np.array(y, float)
        H, f, G, b = self.mpc.qp.data(self.xhat)
        res = solve_daqp_raw(H, f, G, b)
        if not res.feasible:
            self.cand = None
            return None
        nx0 = self.n if self.tube else 0
        ubar = res.z[nx0:].reshape(N, self.m)
        x0 = res.z[:nx0] if self.tube else self.xhat
        xbar = self.mpc.predict(x0, ubar)
        u0 = ubar[0] + (self.d.K @ (self.xhat - xbar[0]) if self.feedback else 0.0)
        self.cand = (ubar, xbar)
        return u0, ubar, xbar[N]

    def actuate(self, packet):
        """(2.25) and the zero rule; returns (u, source)."""
        if packet is not None:
            u0, self.buf_plan, self.buf_xN = packet
            self.buf_p = 0
            return u0, "new"
        if self.buf_p is None:
            return np.zeros(self.m), "none"
        self.buf_p += 1
        if self.on_loss == "zero":
            return np.zeros(self.m), "zero"
        if self.buf_p < N:
            return self.buf_plan[self.buf_p], "buffer"
        self.buf_x = self.buf_xN if self.buf_p == N else self.PhiK @ self.buf_x
        return self.d.K @ self.buf_x, "terminal"

    def applied(self, u, source):
        if source == "new":
            self.plan, self.p = self.cand, 0
            self.xbar = self.plan[1][0]
        elif source in ("buffer", "terminal"):
            self.p += 1
            if self.p <= N:
                self.xbar = self.plan[1][self.p]
            else:
                self.xbar = self.PhiK @ self.xbar
        else:
            if source == "zero":
                self.p += 1
            self.xbar = self.cand[1][0] if self.cand is not None else np.full(self.n, np.nan)
        if self.obs is not None:
            self.xhat = self.obs.step(self.xhat, u, self.y)
        else:
            self.xhat = self.d.A @ self.xhat + self.d.B @ u


def drive(scheme, seed=0, steps=60):
    d, w = coupled_design(scheme)
    ctrl = make_controller(d, w)
    ref = Reference(ctrl, d)
    buf = ctrl.make_buffer()
    rng = np.random.default_rng(seed)
    a_ok = rng.random(steps) < 0.6
    a_ok[20:28] = False  # 8 losses > N: the terminal law (2.25) runs
    a_ok[40:46] = False
    y_ok = rng.random(steps) < 0.7
    x = rng.uniform(-0.6, 0.6, 4)
    of = ctrl.output_feedback
    ctrl.reset(x if not of else x - 0.01)
    ref.reset(x if not of else x - 0.01)
    buf.reset()
    u = np.zeros(2)
    seen = set()
    for k in range(steps):
        y = d.C @ x + rng.uniform(-0.01, 0.01, 2) if of else x.copy()
        yk = y if y_ok[k] else None
        # one step from the same estimate: rounding differences (1e-12) would otherwise be
        # amplified along the trajectory (A is unstable during loss runs)
        ref.xhat = ctrl.xhat.copy()
        pkt = ctrl.step(None if yk is None else yk.copy())
        rpk = ref.step(yk)
        assert (pkt is None) == (rpk is None), k
        np.testing.assert_allclose(ctrl.xhat, ref.xhat, atol=1e-12, err_msg=f"xhat at {k}")
        if pkt is not None:
            for got, want in zip((pkt.u0, pkt.ubar, pkt.xbar_N), rpk, strict=True):
                np.testing.assert_allclose(got, want, atol=1e-9, err_msg=f"packet at {k}")
        _, src = buf.step(pkt if a_ok[k] else None, out=u)
        ru, rsrc = ref.actuate(rpk if a_ok[k] else None)
        assert src == rsrc, k
        np.testing.assert_allclose(u, ru, atol=1e-9, err_msg=f"u at {k}")
        ctrl.applied(u, src)
        ref.applied(ru, rsrc)
        seen.add(rsrc)
        np.testing.assert_allclose(ctrl.xbar, ref.xbar, atol=1e-9, err_msg=f"xbar at {k}")
        np.testing.assert_allclose(ctrl.xhat, ref.xhat, atol=1e-9, err_msg=f"xhat+ at {k}")
        x = d.A @ x + d.B @ u + rng.uniform(-0.005, 0.005, 4)
    return seen


@pytest.mark.parametrize(
    "scheme, sources",
    [
        ("dropout-output-feedback", {"new", "buffer", "terminal"}),
        ("output-feedback-tube", {"new", "zero"}),
        ("tube", {"new", "buffer", "terminal"}),
        ("nominal", {"new", "buffer", "terminal"}),
    ],
)
def test_fast_step_matches_plain_reference(scheme, sources):
    for seed in (0, 1):
        assert sources <= drive(scheme, seed)  # every branch of (2.25) was exercised


def test_packet_data_layout_is_checked():
    ubar, u0, xN = np.zeros((3, 2)), np.zeros(2), np.zeros(4)
    with pytest.raises(ActuatorBufferError, match="consecutive views"):
        ControlPacket(u0, ubar, xN, data=np.zeros(12))
    flat = np.arange(12.0)
    pk = ControlPacket(flat[6:8], flat[:6].reshape(3, 2), flat[8:], data=flat)
    plain = ControlPacket(flat[6:8].copy(), flat[:6].reshape(3, 2).copy(), flat[8:].copy())
    K, Phi = np.ones((2, 4)), 0.5 * np.eye(4)
    for p in (pk, plain):  # the one-copy path stores the same packet as the plain one
        buf = ActuatorBuffer(K, Phi, 3)
        got = [buf.step(p)[0]] + [buf.step(None)[0] for _ in range(4)]
        np.testing.assert_array_equal(got[0], [6.0, 7.0])
        np.testing.assert_array_equal(got[1], [2.0, 3.0])  # ubar[1]
        np.testing.assert_array_equal(got[2], [4.0, 5.0])  # ubar[2]
        np.testing.assert_array_equal(got[3], K @ flat[8:])  # K xbar_N
        np.testing.assert_array_equal(got[4], K @ Phi @ flat[8:])


def test_applied_rejects_unknown_source():
    d, w = coupled_design("tube")
    ctrl = make_controller(d, w)
    ctrl.reset(np.zeros(4))
    with pytest.raises(ControllerError, match="source must be one of"):
        ctrl.applied(np.zeros(2), "lost")


def test_solve_affine_is_solve_fast_on_theta_one():
    d, w = coupled_design("nominal")  # fixed mode: theta-only rows and aux rows present
    qp = make_controller(d, w).mpc.qp
    rng = np.random.default_rng(7)
    for theta in rng.uniform(-1.0, 1.0, (40, 4)):
        qp.reset()
        z1, s1, _, _ = qp.solve_fast(theta)
        v1 = qp.aux_value.copy()
        qp.reset()
        z2, s2, _, _ = qp.solve_affine(np.append(theta, 1.0))
        assert s1 == s2
        np.testing.assert_allclose(qp.aux_value, v1, atol=1e-13)
        if z1 is not None:
            np.testing.assert_allclose(z2, z1, atol=1e-10)
    with pytest.raises(ValueError, match="NaN or inf"):
        qp.solve_affine(np.array([np.nan, 0.0, 0.0, 0.0, 1.0]))


@pytest.mark.parametrize("scheme", ["dropout-output-feedback", "tube", "nominal"])
@pytest.mark.parametrize("source", ["buffer", "terminal"])
def test_buffered_ack_without_a_plan_gives_unknown_xbar(scheme, source):
    """After a reset (a restarted controller re-joining cold) the actuator may still play an
    older process' plan: the acknowledgement must leave x̄ unknown (NaN) and still advance
    the estimate with the applied input, not fail (it crashed the restarted service)."""
    d, w = coupled_design(scheme)
    ctrl = make_controller(d, w)
    ctrl.reset(np.zeros(4))
    ctrl.step(None)  # the first measurement lost: the step solves on x̂_0
    u = np.array([0.1, -0.2])
    ctrl.applied(u, source)
    assert np.isnan(ctrl.xbar).all()
    assert np.isfinite(ctrl.xhat).all()
    ctrl.applied(u, source)  # a second buffered step on the same unknown plan
    assert np.isnan(ctrl.xbar).all() and np.isfinite(ctrl.xhat).all()
