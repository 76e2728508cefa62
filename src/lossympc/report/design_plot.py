"""Figure of an offline design: the error sets and the (tightened) state constraints.

Left panel: the error sets (``O`` and ``E`` for output feedback with dropouts, or the
tube ``Z``). Right panel: ``X``, ``X̄``, the terminal set ``X_f``, the tube ``S`` (it
bounds ``x̂ - x̄``, so it is drawn about the origin) and ``x0`` when the design's info
holds one. States of dimension > 2 are projected onto two coordinates.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..sets.plot import plot_set, project_points
from ..sets.polytope import Polytope

#: (key, label, colour) of the sets drawn in each panel, back to front (E, hatched and
#: unfilled, goes over O: where they coincide both stay visible)
ERROR_SETS = (
    ("O", "O (GRPI, Algorithm 1)", "tab:purple"),
    ("E", "E (estimation-error bound; O ⊆ E)", "tab:red"),
    ("Z", "Z (mRPI tube)", "tab:cyan"),
)
STATE_SETS = (
    ("X", "X (state constraints)", "0.6"),
    ("X_bar", "X̄ (tightened)", "tab:blue"),
    ("X_f", "X_f (terminal set)", "tab:green"),
    ("S", "S (tube of x̂ - x̄, about 0)", "tab:orange"),
)
#: outline and pattern of each set, so sets that coincide (E and O often do) or overlap
#: stay distinguishable in grey-scale: E dashed and hatched, O solid, S cross-hatched ...
STYLE = {
    "E": {"linestyle": "--", "hatch": "//", "fill": False, "linewidth": 2.0},
    "O": {"linestyle": "-", "alpha": 0.45, "linewidth": 1.2},
    "Z": {"linestyle": ":", "hatch": "..", "alpha": 0.3, "linewidth": 1.6},
    "X": {"linestyle": "-", "alpha": 0.12, "linewidth": 1.0},
    "X_bar": {"linestyle": "-.", "alpha": 0.2, "linewidth": 1.4},
    "X_f": {"linestyle": "-", "alpha": 0.35, "linewidth": 1.2},
    "S": {"linestyle": "-", "hatch": "xx", "alpha": 0.5, "linewidth": 1.5},
}
#: a set narrower than this fraction of its panel also gets a marker and an enlarged inset
SMALL = 0.04


def _projection_box(S: Any, coords: Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
    """Bounds of the projection of ``S`` onto ``coords`` (``±inf`` where it is unbounded)."""
    n = S.dim
    D = np.zeros((2 * len(coords), n))
    for i, c in enumerate(coords):
        D[2 * i, c] = 1.0
        D[2 * i + 1, c] = -1.0
    h = np.asarray(S.support(D), dtype=float)
    return -h[1::2], h[0::2]


def _clip(S: Polytope, coords: Sequence[int], lo: np.ndarray, hi: np.ndarray) -> Polytope:
    """``S`` intersected with the slab ``lo <= x[coords] <= hi``."""
    n = S.dim
    E = np.eye(n)[list(coords)]
    return S & Polytope(np.vstack([E, -E]), np.concatenate([hi, -lo]))


def _draw(ax: Any, S: Any, coords: Sequence[int], view: tuple[np.ndarray, np.ndarray] | None,
          **kw: Any) -> bool:
    """Draw the projection of ``S`` (clipped to ``view`` if unbounded); False if impossible."""
    try:
        if view is not None and isinstance(S, Polytope):
            lo, hi = _projection_box(S, coords)
            if not np.all(np.isfinite(np.concatenate([lo, hi]))):
                S = _clip(S, coords, *view)
                if kw.get("label"):
                    kw = {**kw, "label": kw["label"] + " (clipped to the view)"}
        plot_set(_projection_points(S, coords), ax, **kw)
        return True
    except (ValueError, RuntimeError):  # empty, unbounded or numerically hopeless
        return False


def _projection_points(S: Any, coords: Sequence[int]) -> np.ndarray:
    """Points spanning the projection: exact when cheap, else a support outline, else a box."""
    try:
        return project_points(S, coords)
    except (ValueError, RuntimeError):
        lo, hi = _projection_box(S, coords)
        if not np.all(np.isfinite(np.concatenate([lo, hi]))):
            raise ValueError("the projection is empty or unbounded") from None
        corners = np.array(np.meshgrid(*zip(lo, hi, strict=True), indexing="ij"))
        return corners.reshape(len(lo), -1).T


def _view(sets: list[Any], coords: Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
    """A window around every bounded projection (used to clip unbounded constraint sets)."""
    los, his = [], []
    for S in sets:
        try:
            lo, hi = _projection_box(S, coords)
        except (ValueError, RuntimeError):
            continue
        ok = np.isfinite(lo) & np.isfinite(hi)
        if np.all(ok):
            los.append(lo)
            his.append(hi)
    if not los:
        return -np.ones(len(coords)), np.ones(len(coords))
    lo, hi = np.min(los, axis=0), np.max(his, axis=0)
    pad = 0.25 * np.maximum(hi - lo, 1e-6)
    return lo - pad, hi + pad


def _fmt_point(v: np.ndarray) -> str:
    return "(" + ", ".join(f"{x:.3g}" for x in v) + ")"


def _initial_states(design: Any, coords: Sequence[int], n: int) -> list[tuple[Any, str, str]]:
    """``(xy, marker, label)`` of the initial states the design knows.

    ``info["x0"]`` is the OCP's initial state: for an output-feedback design that is the
    estimate ``x̂0 = x0 - e0``, and ``info["x0_state"]`` (when present) the real ``x0``."""
    info = getattr(design, "info", None) or {}
    output_feedback = getattr(design, "L", None) is not None or "E" in getattr(design, "sets",
                                                                               {})
    out = []

    def xy(v: Any) -> tuple[np.ndarray, np.ndarray]:
        v = np.asarray(v, dtype=float).reshape(-1)
        return v, (v[list(coords)] if n > 1 else np.array([v[0], 0.0]))

    if info.get("x0_state") is not None:
        v, p = xy(info["x0_state"])
        out.append((p, "*", f"x₀ = {_fmt_point(v)} (real initial state)"))
    if info.get("x0") is not None:
        v, p = xy(info["x0"])
        if output_feedback:
            out.append((p, "P", f"x̂₀ = {_fmt_point(v)} (estimate the OCP starts from)"))
        else:
            out.append((p, "*", f"x₀ = {_fmt_point(v)}"))
    return out


def _mark_if_small(ax: Any, S: Any, coords: Sequence[int], label: str, color: Any,
                   style: dict[str, Any], avoid: Sequence[np.ndarray] = ()) -> None:
    """When ``S`` is narrower than :data:`SMALL` of the panel, add a marker at its centre
    (so it is seen at all) and an inset that shows it at its own scale, in the corner of
    the panel farthest from ``S`` and the points ``avoid`` (data coordinates)."""
    try:
        lo, hi = _projection_box(S, coords)
    except (ValueError, RuntimeError):
        return
    if len(lo) < 2 or not np.all(np.isfinite(np.concatenate([lo, hi]))):
        return
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    span = np.array([x1 - x0, y1 - y0])
    if np.any(span <= 0) or np.max((hi - lo) / span) >= SMALL:
        return
    centre = 0.5 * (lo + hi)
    ax.plot(*centre, marker="s", markersize=7, markerfacecolor="none", color=color,
            markeredgewidth=1.5, linestyle="none", label=f"{label.split(' ')[0]} (small: inset)")
    pts = [centre, *[np.asarray(a, float)[:2] for a in avoid]]
    frac = [((p[0] - x0) / span[0], (p[1] - y0) / span[1]) for p in pts]
    corners = [(0.70, 0.68), (0.02, 0.68), (0.70, 0.04), (0.02, 0.04)]

    def clearance(c: tuple[float, float]) -> float:
        mid = (c[0] + 0.14, c[1] + 0.14)
        return min(max(abs(mid[0] - f[0]), abs(mid[1] - f[1])) for f in frac)

    corner = max(corners, key=clearance)
    inset = ax.inset_axes([corner[0], corner[1], 0.28, 0.28])
    try:
        plot_set(_projection_points(S, coords), inset, color=color, **style)
    except (ValueError, RuntimeError):
        inset.remove()
        return
    pad = 0.15 * np.maximum(hi - lo, 1e-12)
    inset.set_xlim(lo[0] - pad[0], hi[0] + pad[0])
    inset.set_ylim(lo[1] - pad[1], hi[1] + pad[1])
    inset.set_title(label.split(" ")[0] + " enlarged", fontsize=7)
    inset.tick_params(labelsize=6)


def plot_design(design: Any, path: str | Path, *, coords: Sequence[int] = (0, 1),
                dpi: int = 120) -> Path:
    """Write a two-panel PNG of ``design`` (a :class:`~lossympc.control.design.Design`).

    ``coords`` picks the two state coordinates shown when the state has more than two.
    Headless: uses the Agg backend and never opens a window. Returns the path written.
    """
    import matplotlib

    if "matplotlib.pyplot" not in sys.modules:
        matplotlib.use("Agg")  # never needs a display; an open pyplot session is left alone
    fig = design_figure(design, coords=coords)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    return path


def design_figure(design: Any, *, coords: Sequence[int] = (0, 1)) -> Any:
    """The matplotlib ``Figure`` :func:`plot_design` writes (no pyplot, no window).

    Parameters
    ----------
    design : a :class:`~lossympc.control.design.Design` (or anything with ``A``, ``sets``
        and optionally ``X``, ``X_bar``, ``X_f``, ``L``, ``info``).
    coords : the two state coordinates shown (0-based) when the state has more than two.

    Raises
    ------
    ValueError
        ``coords`` does not name two distinct coordinates of the state.
    """
    from matplotlib.figure import Figure

    n = int(np.asarray(design.A).shape[0])
    coords = tuple(int(c) for c in coords)
    if n == 1:
        coords = (0,)
    elif len(coords) != 2 or len(set(coords)) != 2 or not all(0 <= c < n for c in coords):
        raise ValueError(f"coords must name two distinct state coordinates of 0..{n - 1},"
                         f" got {coords}")
    sets: dict[str, Any] = {k: v.set for k, v in getattr(design, "sets", {}).items()}
    if "X_f" not in sets and getattr(design, "X_f", None) is not None:
        sets["X_f"] = design.X_f
    for key in ("X", "X_bar"):
        if getattr(design, key, None) is not None:
            sets[key] = getattr(design, key)

    fig = Figure(figsize=(12, 6.4), layout="constrained")
    ax_err, ax_x = fig.subplots(1, 2)
    names = [f"x{c + 1}" for c in coords]
    proj = "" if n <= 2 else f" (projection onto {', '.join(names)})"

    drawn = [k for k, _, _ in ERROR_SETS if k in sets]
    view_err = _view([sets[k] for k in drawn], coords) if drawn else None
    for key, label, color in ERROR_SETS:
        if key in sets:
            _draw(ax_err, sets[key], coords, view_err, color=color, label=label, **STYLE[key])
    if not drawn:
        ax_err.text(0.5, 0.5, "no error sets\n(nominal design)", ha="center", va="center",
                    transform=ax_err.transAxes)
    ax_err.set_title("Error sets" + proj)

    bounded = [sets[k] for k in ("X_bar", "X_f", "S") if k in sets]
    view_x = _view(bounded or [sets[k] for k in ("X",) if k in sets], coords)
    for key, label, color in STATE_SETS:
        if key in sets:
            _draw(ax_x, sets[key], coords, view_x, color=color, label=label, **STYLE[key])
    starts = _initial_states(design, coords, n)
    for ax, table in ((ax_err, ERROR_SETS), (ax_x, STATE_SETS)):
        avoid = [xy for xy, _, _ in starts] if ax is ax_x else []
        for key, label, color in table:
            if key in sets and key != "X":
                _mark_if_small(ax, sets[key], coords, label, color, STYLE[key], avoid)
    for xy, marker, label in starts:
        ax_x.plot(*xy, marker=marker, markersize=12, color="k", markerfacecolor="none"
                  if marker != "*" else "k", linestyle="none", label=label)
    scheme = getattr(design, "scheme", "")
    N = getattr(design, "N", None)
    ax_x.set_title(f"State constraints, {scheme}" + (f", N = {N}" if N is not None else "")
                   + proj)
    for ax in (ax_err, ax_x):
        if ax.get_legend_handles_labels()[0]:  # below the axes: it never covers a set
            ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=2,
                      fontsize="small", frameon=False)
        ax.set_xlabel(names[0])
        if len(names) > 1:
            ax.set_ylabel(names[1])
        ax.grid(True, alpha=0.3)
        ax.autoscale_view()
    return fig
