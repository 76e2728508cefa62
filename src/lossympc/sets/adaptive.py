"""The template fixed point above three states: adapted directions, policy iteration on LP
multipliers, and a multiplier certificate.

For a recursion ``O = co{O_0 ∪ M_m O ⊕ R_m}`` (GRPI, ERPI, mRPI) the template is the
caller's directions (treated as "at least these") plus ``±e_i`` and the axes of a
Lyapunov ellipsoid, closed under the adjoint maps (:mod:`.directions`); the least template
fixed point is approached from above by policy iteration (:mod:`.policy`), and the result
is certified by weak LP duality (:func:`.policy.multiplier_margins`), independently of how
it was found. Failures say what was tried and what to change.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from .directions import adapted_directions, lyapunov_axes, lyapunov_metric, unit_rows
from .policy import multiplier_margins, policy_fixed_point
from .support import support, support_upper
from .template import Certificate, NoInvariantSetError, TemplateResult


def default_cap(n: int, n_maps: int) -> int:
    """Template size used above three states: ``100 n`` directions for one map (mRPI: 400 at
    n = 4, 800 at n = 8; its chains are exact and cheap), ``60 n + 10 M`` for ``M`` maps
    (GRPI, ERPI: most queries need an LP)."""
    if n_maps == 1:
        return int(100 * n)
    return int(60 * n + 10 * min(n_maps, 20))


def adaptive_fixed_point(
    name: str,
    branches: list[tuple[np.ndarray, Any]],
    base: np.ndarray | None,
    *,
    O0: Any | None = None,
    c0: Any | None = None,
    weight_tol: float = 1e-4,
    cap: int | None = None,
    rtol: float = 1e-6,
    certify: bool = True,
    hint: str = "",
) -> TemplateResult:
    """Certified template fixed point of ``c -> max(h_{O0}, max_m h(M_m' F) + h_{R_m})``.

    Parameters
    ----------
    name : set name used in messages ("GRPI O", "mRPI", ...).
    branches : ``[(M_m, R_m)]``, ``M_m`` (n, n) and ``R_m`` anything with a support function.
    base : (k, n) directions the template must contain (``None``: only ``±e_i``).
    O0 : start set the result must contain (its support is a floor), or None.
    c0 : callable ``F -> (k,)`` start values (default: supports of ``co{O_0 ∪ M_m O_0 ⊕ R_m}``
        or of the offsets), any values; near the fixed point saves LP rounds.
    weight_tol, cap : adapted-template closure (:func:`.directions.adapted_directions`).
    rtol : relative decrease at which the policy iteration stops (every round's point is
        already invariant, so this only trades rounds for tightness).
    certify : run the multiplier certificate (else the certificate is marked "none").
    hint : what the user can change, appended to failure messages.
    """
    t0 = time.perf_counter()
    maps = [np.atleast_2d(np.asarray(M, dtype=float)) for M, _ in branches]
    n = maps[0].shape[0]
    parts = [np.eye(n), -np.eye(n)]
    if base is not None and len(base):
        parts.append(unit_rows(base))
    P = lyapunov_metric(maps)
    parts.append(lyapunov_axes(maps, P))
    cap = default_cap(n, len(maps)) if cap is None else int(cap)
    F = adapted_directions(maps, np.vstack(parts), weight_tol=weight_tol, cap=cap, metric=P)
    offs = np.vstack([support_upper(R, F) for _, R in branches])
    floor = None if O0 is None else support(O0, F)
    if c0 is not None:
        start = np.asarray(c0(F), dtype=float)
    elif O0 is not None:
        h = np.vstack([support(O0, F @ M) for M in maps])
        start = np.maximum(np.max(h + offs, axis=0), floor)
    else:
        start = offs.max(axis=0)
    res = policy_fixed_point(F, maps, offs, start, floor=floor, rtol=rtol)
    if not res.converged:
        raise NoInvariantSetError(
            f"{name}: the template fixed point did not converge with these {len(F)} template"
            f" directions ({res.reason}); "
            + (hint or "add template directions (extra_directions) or change the gains")
        )
    c = res.c
    k = len(F)
    if not certify:
        cert = Certificate(name, float("nan"), float("nan"), res.rounds, 0.0, len(maps), k,
                           "none")
        return TemplateResult(F, c, res.rounds, time.perf_counter() - t0, cert)
    top = float(np.max(np.abs(c)))
    margin = None
    for delta in (1e-8, 1e-7, 1e-6, 1e-5, 1e-4, 1e-3):
        # strict margin: re-solve the last multipliers' map with raised offsets (an
        # absolute inflation of c would not do: non-normal maps have multipliers summing > 1)
        c_try = res.strict(delta * (np.abs(offs).max(axis=0) + 1e-3 * top))
        if c_try is None:
            c_try = c * (1 + delta)
        margin = multiplier_margins(F, c_try, maps, offs, floor)
        if np.min(margin) >= 0:
            m = float(np.min(margin))
            cert = Certificate(
                name, m, m / float(np.max(np.abs(c_try))), res.rounds,
                time.perf_counter() - t0, len(maps), k, "lp-dual (multipliers)",
                note=f"policy iteration on LP multipliers, {res.lp_queries} support LPs",
            )
            return TemplateResult(F, c_try, res.rounds, time.perf_counter() - t0, cert)
    raise NoInvariantSetError(
        f"{name}: the template set found with {k} directions could not be certified invariant"
        f" (worst LP-duality margin {np.min(margin):.3e} after inflating by 0.1%); "
        + (hint or "add template directions (extra_directions) or change the gains")
    )
