"""The curated public namespace ``lossympc.control``: every listed name resolves (a stale
entry fails here) and importing it pulls in neither python-control nor CasADi."""

import subprocess
import sys

import lossympc.control as control_ns


def test_every_exported_name_resolves():
    for name in control_ns.__all__:
        assert getattr(control_ns, name) is not None, name


def test_namespace_is_lazy():
    code = ("import sys, lossympc.control as c; c.design_from_scenario; "
            "print('control' in sys.modules, 'casadi' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.split()
    assert out == ["False", "False"]
