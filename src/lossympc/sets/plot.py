"""Drawing polytopes and zonotopes with matplotlib (headless-friendly: never calls ``show``).

:func:`plot_set` draws a 2-D set as a filled polygon (a flat set as a segment or a
point) and a 3-D set as the facets of its hull; higher-dimensional sets are drawn
through their projection onto two or three coordinates (:func:`project_points`).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from .polytope import EmptySetError, Polytope, UnboundedSetError
from .zonotope import Zonotope

#: directions used for the support-function outline of a projection
N_DIRECTIONS = 64


def _affine_rank(V: np.ndarray) -> tuple[int, np.ndarray, np.ndarray]:
    """``(rank, mean, basis)`` of the affine hull of the rows of ``V``."""
    mean = V.mean(axis=0)
    if len(V) == 1:
        return 0, mean, np.zeros((V.shape[1], 0))
    _, s, vt = np.linalg.svd(V - mean)
    scale = max(1.0, float(np.abs(V).max()))
    rank = int(np.sum(s > 1e-9 * scale))
    return rank, mean, vt[:rank].T


def _sphere_directions(k: int) -> np.ndarray:
    """About ``k`` unit vectors spread over the sphere (Fibonacci lattice) plus ``±e_i``."""
    i = np.arange(k) + 0.5
    phi = np.arccos(1 - 2 * i / k)
    theta = np.pi * (1 + 5**0.5) * i
    D = np.column_stack([np.cos(theta) * np.sin(phi), np.sin(theta) * np.sin(phi), np.cos(phi)])
    return np.vstack([D, np.eye(3), -np.eye(3)])


def _support_outline(S: Any, coords: Sequence[int], k: int) -> np.ndarray:
    """Vertices of the outer polygon (polyhedron) of the projection from ``k`` support values."""
    r = len(coords)
    if r == 1:
        D_r = np.array([[1.0], [-1.0]])
    elif r == 2:
        t = 2 * np.pi * np.arange(k) / k
        D_r = np.column_stack([np.cos(t), np.sin(t)])
    else:
        D_r = _sphere_directions(k)
    D = np.zeros((len(D_r), S.dim))
    D[:, list(coords)] = D_r
    h = np.asarray(S.support(D), dtype=float)
    if np.any(h == -np.inf):
        raise EmptySetError("cannot project an empty set")
    if not np.all(np.isfinite(h)):
        raise UnboundedSetError(
            f"the projection onto coordinates {list(coords)} is unbounded;"
            " intersect the set with a box before plotting it"
        )
    return Polytope(D_r, h).vertices


def project_points(
    S: Any, coords: Sequence[int] | None = None, *, n_directions: int = N_DIRECTIONS
) -> np.ndarray:
    """Points whose convex hull is ``S`` projected onto ``coords`` (default: all coordinates).

    Exact (vertices) for point arrays, zonotopes and polytopes whose vertices are
    cached or cheap (dimension <= 4); otherwise, or when vertex enumeration fails,
    the vertices of the outer approximation from ``n_directions`` support values.
    """
    if isinstance(S, np.ndarray):
        V = np.atleast_2d(np.asarray(S, dtype=float))
        return V if coords is None else V[:, list(coords)]
    n = S.dim
    coords = list(range(n)) if coords is None else [int(c) for c in coords]
    if len(set(coords)) != len(coords) or not all(0 <= c < n for c in coords):
        raise ValueError(f"projection {coords} must name distinct coordinates of a {n}-D set")
    if isinstance(S, Zonotope):
        Zp = S.linear_map(np.eye(n)[coords])
        if Zp.dim <= 2 or Zp.n_generators <= 12:
            return Zp.vertices
        return _support_outline(S, coords, n_directions)
    cheap = isinstance(S, Polytope) and (getattr(S, "_vertices", None) is not None or n <= 4)
    if cheap or (not isinstance(S, Polytope) and hasattr(S, "vertices") and n <= 3):
        try:
            return np.asarray(S.vertices)[:, coords]
        except UnboundedSetError:
            pass  # the projection may still be bounded
    return _support_outline(S, coords, n_directions)


def _next_color(ax: Any) -> Any:
    import matplotlib as mpl

    cycle = mpl.rcParams["axes.prop_cycle"].by_key().get("color", ["C0"])
    drawn = len(ax.patches) + len(ax.collections) + len(ax.lines)
    return cycle[drawn % len(cycle)]


def _ordered_polygon(V: np.ndarray) -> np.ndarray:
    """Hull vertices of planar points (2 columns), sorted by angle about their centroid."""
    from scipy.spatial import ConvexHull

    H = V[ConvexHull(V).vertices]
    c = H.mean(axis=0)
    return H[np.argsort(np.arctan2(H[:, 1] - c[1], H[:, 0] - c[0]))]


def _facets_3d(V: np.ndarray) -> list[np.ndarray]:
    """Facets of the hull of 3-D points as polygons (coplanar triangles merged)."""
    from scipy.spatial import ConvexHull

    hull = ConvexHull(V)
    scale = max(1.0, float(np.abs(V).max()))
    keys = np.round(hull.equations / np.array([1, 1, 1, scale]), 7)
    faces = []
    for key in np.unique(keys, axis=0):
        idx = np.unique(hull.simplices[np.all(keys == key, axis=1)])
        P = V[idx]
        _, mean, U = _affine_rank(P)
        Z = (P - mean) @ U[:, :2]
        order = np.argsort(np.arctan2(Z[:, 1], Z[:, 0]))
        faces.append(P[order])
    return faces


def plot_set(
    S: Any,
    ax: Any = None,
    *,
    projection: Sequence[int] | None = None,
    color: Any = None,
    alpha: float = 0.35,
    edgecolor: Any = None,
    fill: bool = True,
    label: str | None = None,
    linewidth: float = 1.2,
    linestyle: Any = "-",
    hatch: str | None = None,
    **kwargs: Any,
) -> Any:
    """Draw ``S`` (Polytope, Zonotope, anything with vertices or a support function, or an
    array of points whose hull is meant) on ``ax`` and return the axes.

    2-D: filled polygon, or a segment / marker for a flat set. 3-D: the hull's facets
    (pass an axes made with ``projection="3d"``; one is made when ``ax`` is None).
    Higher dimensions: ``projection`` names 2 or 3 coordinates (default the first two).
    ``linestyle`` styles the outline (or the segment of a flat set) and ``hatch`` fills a
    2-D polygon with a pattern (e.g. ``"//"``), so sets that overlap stay distinguishable
    without relying on colour. Extra keyword arguments go to the matplotlib artist.
    """
    n = S.shape[1] if isinstance(S, np.ndarray) else S.dim
    if projection is None:
        projection = tuple(range(n)) if n <= 3 else (0, 1)
    if len(projection) not in (1, 2, 3):
        raise ValueError(f"projection must name 1, 2 or 3 coordinates, got {len(projection)}")
    V = project_points(S, projection)
    if V.shape[1] == 1:  # an interval: draw it on the x-axis
        V = np.column_stack([V, np.zeros(len(V))])
    d = V.shape[1]
    if ax is None:
        import matplotlib.pyplot as plt

        _, ax = plt.subplots(subplot_kw={"projection": "3d"} if d == 3 else {})
    if d == 3 and getattr(ax, "name", "") != "3d":
        raise ValueError("a 3-D set needs axes made with projection='3d' (or pass projection=)")
    import matplotlib.colors as mcolors

    color = _next_color(ax) if color is None else color
    face = mcolors.to_rgba(color, alpha) if fill else "none"
    edge = mcolors.to_rgba(color if edgecolor is None else edgecolor, 1.0)
    rank, mean, U = _affine_rank(V)
    had_data = ax.has_data()
    if rank == 0:
        ax.plot(*mean[:, None], marker="o", color=edge, linestyle="none", label=label, **kwargs)
    elif rank == 1:
        t = (V - mean) @ U[:, 0]
        ends = mean + np.outer([t.min(), t.max()], U[:, 0])
        ax.plot(*ends.T, color=edge, linewidth=max(linewidth, 2.0), label=label,
                linestyle=linestyle, solid_capstyle="round", **kwargs)
    elif d == 2:
        from matplotlib.patches import Polygon as MplPolygon

        patch = MplPolygon(_ordered_polygon(V), closed=True, facecolor=face, edgecolor=edge,
                           linewidth=linewidth, linestyle=linestyle, hatch=hatch, label=label,
                           **kwargs)
        ax.add_patch(patch)
        ax.autoscale_view()
    else:
        from mpl_toolkits.mplot3d.art3d import Poly3DCollection

        if rank == 2:
            Z = (V - mean) @ U
            poly = _ordered_polygon(Z)
            faces = [mean + poly @ U.T]
        else:
            faces = _facets_3d(V)
        coll = Poly3DCollection(faces, facecolor=face, edgecolor=edge, linewidth=linewidth,
                                linestyle=linestyle, label=label, **kwargs)
        ax.add_collection3d(coll)
    if d == 3:  # 3-D collections do not update the data limits themselves
        ax.auto_scale_xyz(*np.column_stack([V.min(axis=0), V.max(axis=0)]), had_data=had_data)
    return ax
