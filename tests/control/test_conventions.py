"""Gain sign conventions, and python-control staying optional."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from lossympc.control.conventions import (
    GAIN_CONVENTIONS,
    ConventionError,
    check_convention,
    from_convention,
    to_convention,
)
from lossympc.control.interop import require_control
from lossympc.models.lti import dlqr, dual_gain, spectral_radius

A = np.array([[1.1, 0.3, 0.0], [0.0, 0.9, 0.2], [0.1, 0.0, 1.05]])  # unstable, coupled
B = np.array([[0.0, 1.0], [1.0, 0.0], [0.5, 0.5]])
C = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])


def test_python_control_gains_are_negated():
    K, _ = dlqr(A, B, np.eye(3), np.eye(2))  # lossympc: A + B K Schur
    L = dual_gain(A, C, np.eye(3), np.eye(2))  # lossympc: A + L C Schur
    K_pc = to_convention(K, "python-control")
    L_pc = to_convention(L, "python-control")
    # python-control's meaning: A - B K_pc and A - L_pc C are the stable matrices
    assert spectral_radius(A - B @ K_pc) < 1 and spectral_radius(A - L_pc @ C) < 1
    assert spectral_radius(A + B @ K_pc) > 1
    np.testing.assert_array_equal(from_convention(K_pc, "python-control"), K)
    np.testing.assert_array_equal(from_convention(L, "lossympc"), L)
    assert from_convention(None, "python-control") is None
    out = from_convention(K, "lossympc")
    out[0, 0] = 99.0  # a copy, the input is untouched
    assert K[0, 0] != 99.0


@pytest.mark.parametrize("bad", ["matlab", "Python-Control", None, 1])
def test_unknown_convention_names_the_argument(bad):
    with pytest.raises(ConventionError) as info:
        check_convention(bad, "gain_convention")
    msg = str(info.value)
    assert msg.startswith("gain_convention: unknown value")
    assert all(repr(c) in msg for c in GAIN_CONVENTIONS)
    with pytest.raises(ConventionError):
        from_convention(np.eye(2), bad)


def test_import_lossympc_does_not_import_control():
    src = Path(__file__).resolve().parents[2] / "src"
    code = (
        "import sys; import lossympc, lossympc.scenarios, lossympc.scenarios.build, "
        "lossympc.control.interop, lossympc.control.design, lossympc.sim.linear, lossympc.cli; "
        "print('control' in sys.modules)"
    )
    out = subprocess.run(
        [sys.executable, "-c", code],
        env={"PYTHONPATH": str(src), "PATH": ""},
        capture_output=True,
        text=True,
        check=True,
    )
    assert out.stdout.strip() == "False", out.stderr


def test_missing_python_control_says_how_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "control", None)  # makes `import control` fail
    with pytest.raises(ImportError, match=r"pip install 'lossympc\[control\]'"):
        require_control()
    from lossympc.scenarios.build import scenario_from_statespace

    with pytest.raises(ImportError, match=r"lossympc\[control\]"):
        scenario_from_statespace(object(), scheme="tube")
