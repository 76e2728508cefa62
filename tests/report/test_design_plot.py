"""plot_design writes a PNG for real and fake designs, headless, in 1, 2 and 4 dimensions."""

from __future__ import annotations

import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from lossympc.report.design_plot import plot_design
from lossympc.sets.polytope import Polytope
from lossympc.sets.zonotope import Zonotope

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _check_png(path: Path) -> None:
    assert path.is_file() and path.stat().st_size > 1000
    assert path.read_bytes()[:8] == PNG_MAGIC


def _inv(P: Polytope) -> SimpleNamespace:
    return SimpleNamespace(set=P)


def _fake(n: int, keys: tuple[str, ...], x0: np.ndarray | None = None, **extra) -> SimpleNamespace:
    box = Polytope.from_box
    one = np.ones(n)
    all_sets = {
        "O": _inv(Zonotope(np.zeros(n), 0.05 * np.eye(n) + 0.02).to_polytope()),
        "E": _inv(box(-0.1 * one, 0.1 * one)),
        "S": _inv(Polytope.from_vertices(np.vstack([0.3 * np.eye(n), -0.2 * np.eye(n)]))),
        "Z": _inv(box(-0.2 * one, 0.2 * one)),
        "X_f": _inv(box(-one, one)),
    }
    X = box(-5 * one, 5 * one)
    return SimpleNamespace(
        scheme="fake", N=5, A=np.eye(n), sets={k: all_sets[k] for k in keys},
        X=extra.get("X", X), X_bar=box(-4 * one, 4 * one), X_f=all_sets["X_f"].set,
        U=box([-1.0], [1.0]), U_bar=box([-0.8], [0.8]),
        info={} if x0 is None else {"x0": x0},
    )


def test_plot_design_of_a_real_tube_design(tmp_path):
    from lossympc.control.design import design_tube

    A = np.array([[1.0, 1.0], [0.0, 1.0]])
    B = np.array([[0.5], [1.0]])
    W = Polytope.from_box([-0.1, -0.1], [0.1, 0.1])
    X = Polytope.from_box([-5.0, -5.0], [5.0, 5.0])
    U = Polytope.from_box([-1.0], [1.0])
    d = design_tube(A, B, W, X, U, np.eye(2), 0.01 * np.eye(1), 5, x0=[1.0, 1.0])
    out = plot_design(d, tmp_path / "tube.png")
    _check_png(out)
    d.info["x0"] = [1.0, 1.0]
    d.plot(str(tmp_path / "sub" / "tube_x0.png"))  # the Design method; makes the folder
    _check_png(tmp_path / "sub" / "tube_x0.png")


@pytest.mark.parametrize(
    "n, keys, x0",
    [
        (2, ("O", "E", "S", "X_f"), np.array([2.0, -1.0])),
        (2, ("Z", "X_f"), None),
        (2, (), None),  # nominal: no error sets
        (4, ("O", "E", "S", "X_f"), np.array([1.0, 2.0, 0.0, 0.0])),
        (1, ("Z", "X_f"), np.array([0.5])),
    ],
)
def test_plot_design_of_fake_designs(tmp_path, n, keys, x0):
    out = plot_design(_fake(n, keys, x0), tmp_path / f"d{n}.png")
    _check_png(out)


def test_unbounded_constraint_set_and_other_coordinates(tmp_path):
    # X bounds only the first coordinate: it is clipped to a window around the other sets
    X = Polytope(np.array([[1.0, 0, 0], [-1.0, 0, 0]]), np.array([5.0, 5.0]))
    d = _fake(3, ("E", "S", "X_f"), np.array([0.5, 0.5, 0.5]), X=X)
    _check_png(plot_design(d, tmp_path / "unbounded.png", coords=(1, 2)))
    with pytest.raises(ValueError, match="two distinct"):
        plot_design(d, tmp_path / "bad.png", coords=(1, 1))


def test_plot_design_is_headless(tmp_path):
    plot_design(_fake(2, ("E",)), tmp_path / "h.png")
    import matplotlib

    assert matplotlib.get_backend().lower() == "agg" or "matplotlib.pyplot" in sys.modules
    if "matplotlib.pyplot" in sys.modules:  # no figure was left registered with pyplot
        import matplotlib.pyplot as plt

        before = plt.get_fignums()
        plot_design(_fake(2, ("E",)), tmp_path / "h2.png")
        assert plt.get_fignums() == before


# ---------------------------------------------------------------- what a reader sees


def _legend_texts(ax) -> list[str]:
    return [t.get_text() for t in ax.get_legend().get_texts()]


def test_output_feedback_design_labels_the_estimate_and_the_real_initial_state():
    from lossympc.report.design_plot import design_figure

    d = _fake(2, ("O", "E", "S", "X_f"), np.array([1.96, 1.9]))
    d.L = np.ones((2, 1))
    d.info["x0_state"] = [2.0, 2.0]
    texts = _legend_texts(design_figure(d).axes[1])
    assert any(t.startswith("x̂₀ = (1.96, 1.9)") for t in texts), texts
    assert any(t.startswith("x₀ = (2, 2)") for t in texts), texts
    # a state-feedback design's info x0 is the real state: no hat
    s = _fake(2, ("Z", "X_f"), np.array([1.0, -1.0]))
    texts = _legend_texts(design_figure(s).axes[1])
    assert any(t.startswith("x₀ = (1, -1)") for t in texts) and not any("x̂" in t for t in texts)


def test_real_design_records_the_real_x0_beside_the_estimate():
    from lossympc.control.design import design_from_scenario
    from lossympc.scenarios import load_scenario

    sc = load_scenario("thesis-ch2")  # e0 = (0.04, 0.1): x̂0 = (1.96, 1.9) != x0
    d = design_from_scenario(sc)
    assert d.info["x0_state"] == [2.0, 2.0]
    assert np.allclose(d.info["x0"], np.asarray(sc.x0) - np.asarray(sc.e0))


def test_E_and_O_differ_in_outline_and_pattern_even_where_they_coincide():
    from matplotlib.patches import Polygon as MplPolygon

    from lossympc.report.design_plot import design_figure

    d = _fake(2, ("O", "E", "X_f"))
    d.sets["E"] = d.sets["O"]  # the same set twice: only the styles tell them apart
    ax = design_figure(d).axes[0]
    patches = {p.get_label(): p for p in ax.patches if isinstance(p, MplPolygon)}
    e = next(p for k, p in patches.items() if k.startswith("E"))
    o = next(p for k, p in patches.items() if k.startswith("O"))
    assert (e.get_linestyle(), e.get_hatch()) != (o.get_linestyle(), o.get_hatch())
    assert e.get_hatch() and e.get_facecolor()[3] == 0  # E on top, unfilled: O shows through
    assert ax.patches.index(e) > ax.patches.index(o)


@pytest.mark.parametrize("scale, inset", [(1e-3, True), (1.0, False)])
def test_a_small_S_gets_a_marker_and_an_inset(scale, inset):
    from lossympc.report.design_plot import design_figure

    d = _fake(2, ("O", "E", "S", "X_f"))
    d.sets["S"] = _inv(Polytope.from_box([-scale, -scale], [scale, scale]))
    ax = design_figure(d).axes[1]
    assert (len(ax.child_axes) == 1) is inset
    assert any("S (small" in t for t in _legend_texts(ax)) is inset
    if inset:  # the inset frames S itself
        lo, hi = ax.child_axes[0].get_xlim()
        assert -2 * scale < lo < -scale and scale < hi < 2 * scale


def test_legends_sit_outside_the_sets(tmp_path):
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    from lossympc.report.design_plot import design_figure

    fig = design_figure(_fake(2, ("O", "E", "S", "X_f"), np.array([2.0, -1.0])))
    FigureCanvasAgg(fig).draw()
    r = fig.canvas.get_renderer()
    for ax in fig.axes[:2]:
        leg, box = ax.get_legend().get_window_extent(r), ax.get_window_extent(r)
        assert not leg.overlaps(box), (leg, box)
