"""The design cache: reused by a second run, invalidated by any design input, sound entries
only (a damaged or foreign entry is recomputed), and a cached design equals a fresh one."""

from __future__ import annotations

import dataclasses
import hashlib
import os
import pickle

import numpy as np
import pytest

from lossympc.cli import main
from lossympc.control import design as design_mod
from lossympc.control import design_cache as dc
from lossympc.sim import load_results
from lossympc.sim.campaign import load_problem

GAINS = ["design.K=[[-5.0384, -5.1384]]", "design.L=[[-0.1134], [-0.0943]]"]
SET_GAINS = [a for g in GAINS for a in ("--set", g)]


@pytest.fixture
def counted(monkeypatch, tmp_path):
    """Count the calls of the design; the cache lives in tmp_path/cache."""
    monkeypatch.setenv(dc.CACHE_ENV, str(tmp_path / "cache"))
    calls = []
    real = design_mod.design_from_scenario

    def counting(sc):
        calls.append(sc.name)
        return real(sc)

    monkeypatch.setattr(design_mod, "design_from_scenario", counting)
    return calls


def _simulate(tmp_path, capsys, name, *extra):
    code = main(["simulate", "thesis-ch2", "--out", str(tmp_path / name), "--episodes", "2",
                 *SET_GAINS, *extra])  # fmt: skip
    out, err = capsys.readouterr()
    assert code == 0, err
    return out


def test_second_run_reuses_the_design_and_no_cache_forces_it(tmp_path, capsys, counted):
    out = _simulate(tmp_path, capsys, "a")
    assert len(counted) == 1 and "design: computed, saved to the cache" in out
    entries = list((tmp_path / "cache").glob("*.design"))
    assert len(entries) == 1
    out = _simulate(tmp_path, capsys, "b", "--seed", "0")
    assert len(counted) == 1 and "design: reused from the design cache" in out
    out = _simulate(tmp_path, capsys, "c", "--no-cache")
    assert len(counted) == 2 and "(--no-cache)" in out
    # the cached run gives the same episodes as the fresh ones
    ds = {k: load_results(tmp_path / k)[0] for k in "abc"}
    for name in ("x", "xhat", "u", "u_source"):
        np.testing.assert_array_equal(ds["a"][name].values, ds["b"][name].values)
        np.testing.assert_array_equal(ds["a"][name].values, ds["c"][name].values)
    # simulation-only settings do not invalidate it
    _simulate(tmp_path, capsys, "d", "--set", "simulation.steps=30",
              "--set", "simulation.disturbance='worst'")  # fmt: skip
    assert len(counted) == 2


@pytest.mark.parametrize(
    "override",
    [
        "sets.W={lower=[-0.0012, -0.001], upper=[0.001, 0.001]}",
        "design.N=12",
        "design.Q=[[2.0, 0.0], [0.0, 1.0]]",
        "network.sensor={model='bounded', tau=3, T=3}",
        "network.actuator={model='bounded', tau=2, T=2}",
    ],
)
def test_a_changed_design_input_designs_again(tmp_path, capsys, counted, override):
    _simulate(tmp_path, capsys, "base")
    assert len(counted) == 1
    out = _simulate(tmp_path, capsys, "changed", "--set", override)
    assert len(counted) == 2 and "design: computed" in out
    _simulate(tmp_path, capsys, "again", "--set", override)  # now cached too
    assert len(counted) == 2
    assert len(list((tmp_path / "cache").glob("*.design"))) == 2


def test_another_package_version_designs_again(tmp_path, capsys, counted, monkeypatch):
    _simulate(tmp_path, capsys, "base")
    monkeypatch.setattr(dc, "__version__", "999.0.0")
    _simulate(tmp_path, capsys, "newer")
    assert len(counted) == 2


def test_key_covers_each_input_and_ignores_simulation_only_keys(monkeypatch):
    base = dc.design_key(load_problem("thesis-ch2", GAINS).scenario)

    def key(*extra):
        return dc.design_key(load_problem("thesis-ch2", [*GAINS, *extra]).scenario)

    changed = ["design.R=[[0.2]]", "simulation.x0=[1.9, 2.0]", "simulation.e0=[0.03, 0.1]",
               "design.K=[[-5.0384, -5.1385]]", "system.C=[[1.0, 0.1]]",
               "sets.V={lower=[-0.02], upper=[0.01]}", "sets.U={lower=[-3.0], upper=[3.0]}",
               "design.gain_search='none'"]  # fmt: skip
    keys = {o: key(o) for o in changed}
    assert base not in keys.values() and len(set(keys.values())) == len(changed), keys
    for same in ("simulation.steps=7", "simulation.seed=3", "simulation.disturbance='worst'"):
        assert key(same) == base, same
    # the last bit of a float counts
    assert key("design.Q=[[1.0000000000000002, 0.0], [0.0, 1.0]]") != base
    monkeypatch.setattr(dc, "_source_digest", lambda: "edited checkout")
    assert key() != base


class _Recorder:
    """A scenario proxy that records which attributes are read."""

    def __init__(self, sc):
        object.__setattr__(self, "_sc", sc)
        object.__setattr__(self, "seen", set())

    def __getattr__(self, name):
        self.seen.add(name)
        return getattr(self._sc, name)


@pytest.mark.parametrize("scheme", ["dropout-output-feedback", "tube", "nominal",
                                    "output-feedback-tube"])  # fmt: skip
def test_the_key_reads_every_attribute_the_design_reads(scheme):
    """If the design starts reading a new scenario attribute, the key must follow."""
    sc = load_problem("thesis-ch2", [*GAINS, f"scheme='{scheme}'"]).scenario
    by_design, by_key = _Recorder(sc), _Recorder(sc)
    design_mod.design_from_scenario(by_design)
    dc.design_inputs(by_key)
    assert by_design.seen <= by_key.seen, by_design.seen - by_key.seen


def _same(a, b, path="design", skip_seconds=False):
    """Field-by-field equality (arrays exactly; wall-clock 'seconds' skipped on request)."""
    if dataclasses.is_dataclass(a):
        assert type(a) is type(b), path
        for f in dataclasses.fields(a):
            if skip_seconds and f.name == "seconds":
                continue
            _same(getattr(a, f.name), getattr(b, f.name), f"{path}.{f.name}", skip_seconds)
    elif isinstance(a, dict):
        assert a.keys() == b.keys(), path
        for k in a:
            if not (skip_seconds and k == "seconds"):
                _same(a[k], b[k], f"{path}[{k!r}]", skip_seconds)
    elif isinstance(a, list | tuple):
        assert type(a) is type(b) and len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _same(x, y, f"{path}[{i}]", skip_seconds)
    elif hasattr(a, "A") and hasattr(a, "b") and not isinstance(a, np.ndarray):  # Polytope
        _same(np.asarray(a.A), np.asarray(b.A), f"{path}.A", skip_seconds)
        _same(np.asarray(a.b), np.asarray(b.b), f"{path}.b", skip_seconds)
    elif isinstance(a, np.ndarray):
        assert isinstance(b, np.ndarray) and a.dtype == b.dtype, path
        np.testing.assert_array_equal(a, b, err_msg=path)
    else:
        assert a == b or (a != a and b != b), f"{path}: {a!r} != {b!r}"


@pytest.mark.parametrize("overrides", [["scheme='tube'"], []])
def test_cached_design_equals_a_fresh_one_field_by_field(tmp_path, overrides):
    sc = load_problem("thesis-ch2", [*GAINS, *overrides]).scenario
    first = dc.cached_design(sc, folder=tmp_path)
    again = dc.cached_design(sc, folder=tmp_path)
    assert not first.hit and again.hit and first.key == again.key
    assert again.design is not first.design
    _same(first.design, again.design)  # exactly what was stored, timings included
    fresh = design_mod.design_from_scenario(sc)
    fresh.limit_hrep()  # what the cache computes before it stores a design (its runs' E + S)
    _same(fresh, again.design, skip_seconds=True)
    assert fresh.to_json_dict().keys() == again.design.to_json_dict().keys()


def _entry(tmp_path, sc):
    dc.cached_design(sc, folder=tmp_path)
    (path,) = tmp_path.glob("*.design")
    return path


def _broken_entries(path):
    good = path.read_bytes()
    head = len(b"lossympc-design-cache 1\n") + 65
    flipped = bytearray(good)
    flipped[-10] ^= 0xFF
    yield "truncated", good[: len(good) // 2]
    yield "altered", bytes(flipped)
    yield "empty", b""
    yield "foreign", b"not a cache entry at all\n" * 10
    yield "bad header", good[:head - 1] + b"x" + good[head:]


@pytest.mark.parametrize("kind", ["truncated", "altered", "empty", "foreign", "bad header",
                                  "other key"])  # fmt: skip
def test_a_damaged_entry_is_ignored_and_replaced(tmp_path, kind):
    sc = load_problem("thesis-ch2", [*GAINS, "scheme='nominal'"]).scenario
    path = _entry(tmp_path, sc)
    blob = dict(_broken_entries(path)).get(kind)
    if kind == "other key":  # a sound entry of another scenario under this key's name
        other = load_problem("thesis-ch2", [*GAINS, "scheme='nominal'", "design.N=11"]).scenario
        other_path = _entry(tmp_path / "o", other)
        blob = other_path.read_bytes()
    path.write_bytes(blob)
    notes = []
    got = dc.cached_design(sc, folder=tmp_path, log=notes.append)
    assert not got.hit and len(notes) == 1 and "ignoring" in notes[0], notes
    assert got.design.scheme == "nominal" and got.design.N == sc.N
    again = dc.cached_design(sc, folder=tmp_path, log=notes.append)
    assert again.hit and len(notes) == 1  # the entry was rewritten soundly


class _Evil:
    def __init__(self, target):
        self.target = target

    def __reduce__(self):
        return (os.makedirs, (self.target,))


def test_an_entry_that_would_run_code_is_refused(tmp_path):
    sc = load_problem("thesis-ch2", [*GAINS, "scheme='nominal'"]).scenario
    path = _entry(tmp_path, sc)
    target = tmp_path / "pwned"
    payload = pickle.dumps({"key": path.stem, "design": _Evil(str(target))}, protocol=5)
    digest = hashlib.sha256(payload).hexdigest().encode()
    path.write_bytes(b"lossympc-design-cache 1\n" + digest + b"\n" + payload)  # checksum OK
    notes = []
    got = dc.cached_design(sc, folder=tmp_path, log=notes.append)
    assert not got.hit and not target.exists()
    assert "not allowed" in notes[0]


def test_unwritable_cache_never_stops_a_run(tmp_path):
    sc = load_problem("thesis-ch2", [*GAINS, "scheme='nominal'"]).scenario
    blocker = tmp_path / "file"
    blocker.write_text("a file where the cache folder should be")
    notes = []
    got = dc.cached_design(sc, folder=blocker / "designs", log=notes.append)
    assert not got.hit and got.design.scheme == "nominal"
    assert len(notes) == 1 and "could not store" in notes[0]


def test_cache_dir_env_and_default(monkeypatch, tmp_path):
    monkeypatch.setenv(dc.CACHE_ENV, str(tmp_path / "c"))
    assert dc.cache_dir() == tmp_path / "c"
    monkeypatch.delenv(dc.CACHE_ENV)
    default = dc.cache_dir()
    assert default.name == "designs" and "lossympc" in default.parts


def test_a_cached_design_brings_its_limit_set_along(tmp_path, monkeypatch):
    """The outer bound of E + S the results check against (LPs from 3 states up: ~1-2.5 s
    for a 4-state design) is computed when the design is stored, so a run whose design
    comes from the cache computes no support: on the coupled 4-state plant a summary then
    runs with every support call refused, and gives what a fresh design gives. Before, each
    process computed it again on its first summary."""
    import pandas as pd
    from campaign_checks import coupled_problem

    from lossympc.sets.polytope import Polytope
    from lossympc.sim.linear import EpisodeRunner
    from lossympc.sim.results import summary_from_arrays

    sc = coupled_problem().scenario
    dc.cached_design(sc, folder=tmp_path)
    again = dc.cached_design(sc, folder=tmp_path)
    assert again.hit
    fresh = design_mod.design_from_scenario(sc)
    arrays = EpisodeRunner(sc, fresh).run_many(0, range(3))
    want = summary_from_arrays(arrays, sc, fresh, 0)

    def refused(self, D):  # noqa: ARG001
        raise AssertionError("a support computed on the run's path")

    monkeypatch.setattr(Polytope, "support", refused)
    got = summary_from_arrays(arrays, sc, again.design, 0)
    pd.testing.assert_frame_equal(got, want)

