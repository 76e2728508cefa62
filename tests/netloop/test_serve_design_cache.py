"""The network commands (serve, plant, hil) take their design from the design cache, so a
restarted controller re-joins without a gain search; ``--no-cache`` designs afresh."""

import argparse

import lossympc.control.design as design_mod
from lossympc.netloop.commands import _scenario_design
from lossympc.netloop.hil import _scenario_args


def _args(no_cache: bool) -> argparse.Namespace:
    return argparse.Namespace(scenario="thesis-ch2", overrides=[], dt=None, no_cache=no_cache)


def test_second_start_reuses_the_design(monkeypatch, tmp_path):
    monkeypatch.setenv("LOSSYMPC_CACHE_DIR", str(tmp_path / "cache"))
    calls = []
    real = design_mod.design_from_scenario

    def counting(sc):
        calls.append(sc.name)
        return real(sc)

    monkeypatch.setattr(design_mod, "design_from_scenario", counting)
    _, first, _ = _scenario_design(_args(False))
    _, second, _ = _scenario_design(_args(False))  # a restarted controller
    assert len(calls) == 1
    assert (second.K == first.K).all() and (second.L == first.L).all()
    _scenario_design(_args(True))  # --no-cache: designs again
    assert len(calls) == 2


def test_hil_passes_no_cache_to_its_processes():
    assert "--no-cache" in _scenario_args(_args(True))
    assert "--no-cache" not in _scenario_args(_args(False))
