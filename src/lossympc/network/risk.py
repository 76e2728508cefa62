"""Risk of probabilistic channels: how often a realization breaks the design's ``(tau, T)``.

The guarantee of the dropout-compensating design holds while the reception pattern
respects Assumption 1 with the design's ``(tau, T)`` (see
:func:`~lossympc.network.channels.respects_bounds`). A ``bounded`` channel respects its
bounds by construction; ``bernoulli`` and ``gilbert-elliott`` channels do not, so a scenario
gives the design bounds in the channel table, e.g.
``network.sensor = {model = "bernoulli", p = 0.2, tau = 1, T = 3}``, and the guarantee holds
only on the realizations that respect them. Channel tables are read by
:class:`~lossympc.network.spec.ChannelSpec` (``spec.design_bounds``, ``spec.channel()``).

This module offers

- :func:`violation_probability`: the exact probability that a ``horizon``-step realization
  breaks ``(tau, T)``, by dynamic programming over run lengths (Remark 1's approximation,
  done properly);
- :func:`smallest_design_bounds`: the bounds with the fewest tolerated dropouts whose
  violation probability is below a level;
- :func:`respects_bounds_rows` and :func:`campaign_risk`: the empirical counterpart on the
  episodes of a campaign (``DIR/risk.json``).

Channels as run-length Markov chains. Every supported model is a Markov chain on
``(kind, run length)``: after a received run of length ``l`` the next packet is lost with
probability ``h_R(l)``; after a dropout run of length ``d`` the next one is lost with
probability ``h_D(d)``; step 0 is received with probability ``pi0``.

- Bernoulli(p): ``h_R = h_D = p``, ``pi0 = 1 - p`` (i.i.d.).
- Gilbert-Elliott(p, q) (2.3): ``h_R = 1 - q``, ``h_D = p``, ``pi0 = 1`` (step 0 received).
- Bounded(tau_c, T_c, p): ``h_R(l) = 0`` for ``l < tau_c`` else ``p``; ``h_D(d) = p`` for
  ``d < T_c`` else 0; ``pi0 = 1``.
- none: ``h_R = 0``, ``pi0 = 1``.

``dos`` and ``trace`` channels are deterministic: the probability is 0 or 1.
"""

from __future__ import annotations

import json
import math
import numbers
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from lossympc.network.channels import (
    Bernoulli,
    Bounded,
    Channel,
    ChannelError,
    DoS,
    GilbertElliott,
    Perfect,
    Trace,
    respects_bounds,
)
from lossympc.network.spec import CHANNEL_MODELS, ChannelSpec

__all__ = [
    "CHANNELS",
    "PROBABILISTIC_MODELS",
    "campaign_risk",
    "is_probabilistic",
    "respects_bounds_rows",
    "smallest_design_bounds",
    "violation_probability",
]

#: Channel models whose realizations may break any finite ``(tau, T)``.
PROBABILISTIC_MODELS = tuple(m.name for m in CHANNEL_MODELS.values() if m.probabilistic)
#: The two links and the ``episodes.nc`` variable that records each one's receptions.
CHANNELS = {"sensor": "y_received", "actuator": "u_received"}
#: Tolerance on constraint excess (the QP solver's feasibility tolerance).
DEFAULT_TOL = 1e-6


def is_probabilistic(spec: ChannelSpec | Mapping[str, Any] | Channel) -> bool:
    """Whether a channel (spec, table or model) is ``bernoulli`` or ``gilbert-elliott``."""
    return ChannelSpec.coerce(spec).is_probabilistic


# --------------------------------------------------------------------------- exact risk


@dataclass(frozen=True)
class _RunChain:
    """Run-length Markov chain: ``pi0``, ``h_R(l)`` and ``h_D(d)`` constant beyond the
    last entry of ``h_r`` / ``h_d`` (index ``l - 1``)."""

    pi0: float
    h_r: tuple[float, ...]
    h_d: tuple[float, ...]


def _as_channel(channel: Channel | Mapping[str, Any]) -> Channel:
    if isinstance(channel, Mapping):
        return ChannelSpec.coerce(channel).channel()
    return channel


def _chain(channel: Channel, horizon: int) -> _RunChain | None:
    """The run-length chain of ``channel``, or None for deterministic models. Run lengths
    beyond ``horizon`` cannot occur, so a bounded channel's tables stop there."""
    if isinstance(channel, Bernoulli):
        return _RunChain(1.0 - channel.p, (channel.p,), (channel.p,))
    if isinstance(channel, GilbertElliott):
        return _RunChain(1.0, (1.0 - channel.q,), (channel.p,))
    if isinstance(channel, Perfect):
        return _RunChain(1.0, (0.0,), (0.0,))
    if isinstance(channel, Bounded):
        tau_c, T_c, p = channel.tau, channel.T, channel.p
        if T_c == 0 or p == 0.0:
            return _RunChain(1.0, (0.0,), (0.0,))
        h_r = (0.0,) * (min(tau_c, horizon + 1) - 1) + (p,)
        h_d = (p,) * (min(T_c, horizon + 1) - 1) + (0.0,)
        return _RunChain(1.0, h_r, h_d)
    if isinstance(channel, DoS | Trace):
        return None
    raise ChannelError(
        f"risk: unsupported channel {type(channel).__name__}; give a bernoulli, "
        "gilbert-elliott, bounded, dos, trace or none channel"
    )


def _check_int(value: Any, name: str, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < minimum:
        raise ChannelError(f"{name} must be an integer >= {minimum}; got {value!r}")
    return int(value)


def _table(h: tuple[float, ...], size: int) -> np.ndarray:
    """``h`` extended (constant) or cut to ``size`` entries."""
    out = np.full(size, h[-1], dtype=float)
    k = min(size, len(h))
    out[:k] = h[:k]
    return out


def violation_probability(
    channel: Channel | Mapping[str, Any], horizon: int, tau: int, T: int
) -> float:
    """Exact probability that a ``horizon``-step realization of ``channel`` breaks ``(tau, T)``.

    "Breaks" is ``not respects_bounds(received, tau, T)``: a dropout run longer than ``T``, or
    a received run shorter than ``tau`` followed by a dropout. Computed by propagating the
    probability of every still-valid state ``(kind, run length)`` step by step and adding
    the mass that leaves them (no cancellation, so tiny probabilities stay accurate).
    ``channel`` is a model, a :class:`~lossympc.network.spec.ChannelSpec` or a channel table
    (design bounds ``tau``/``T`` in it are ignored: ``tau``/``T`` are the bounds tested).
    """
    horizon = _check_int(horizon, "horizon", 0)
    tau = _check_int(tau, "tau", 1)
    T = _check_int(T, "T", 0)
    ch = _as_channel(channel)
    chain = _chain(ch, horizon)
    if horizon == 0:
        return 0.0
    if chain is None:  # deterministic
        pattern = ch.sample(horizon, np.random.default_rng(0))
        return 0.0 if respects_bounds(pattern, tau, T) else 1.0
    cap = max(tau, len(chain.h_r))  # received run lengths 1..cap (cap means ">= cap")
    h_r = _table(chain.h_r, cap)
    h_d = _table(chain.h_d, max(T, 1))[:T]
    r = np.zeros(cap)  # r[l-1]: valid, in a received run of length l
    d = np.zeros(T)  # d[j-1]: valid, in a dropout run of length j <= T
    r[0] = chain.pi0
    viol = 0.0
    if T >= 1:
        d[0] = 1.0 - chain.pi0
    else:
        viol += 1.0 - chain.pi0
    short = np.arange(1, cap + 1) < tau  # received runs too short to be followed by a drop
    for _ in range(horizon - 1):
        drop_r = r * h_r
        new_r = np.zeros(cap)
        new_r[1:] = (r - drop_r)[:-1]
        new_r[-1] += r[-1] - drop_r[-1]
        new_d = np.zeros(T)
        if T:
            cont = d * h_d
            new_r[0] += float((d - cont).sum())
            new_d[1:] = cont[:-1]
            viol += float(cont[-1])
            new_d[0] = float(drop_r[~short].sum())
        else:
            viol += float(drop_r[~short].sum())
        viol += float(drop_r[short].sum())
        r, d = new_r, new_d
    return min(max(viol, 0.0), 1.0)


def smallest_design_bounds(
    channel: Channel | Mapping[str, Any], horizon: int, level: float
) -> tuple[int, int, float]:
    """``(tau, T, probability)``: the fewest tolerated dropouts with risk below ``level``.

    ``T`` is the smallest value for which a ``horizon``-step realization breaks ``(1, T)``
    with probability below ``level`` (``tau = 1`` is implied by every pattern, so it adds
    no risk); then ``tau`` is the largest value that keeps the probability of breaking
    ``(tau, T)`` below ``level`` (a larger ``tau`` makes the design less conservative).
    ``probability`` is that of ``(tau, T)``, exact (:func:`violation_probability`). For
    ``tau = 1`` at the same ``T`` call :func:`violation_probability` with ``tau=1``.
    Both searches are bisections: the probability is monotone in ``T`` and ``tau``.
    """
    horizon = _check_int(horizon, "horizon", 1)
    if isinstance(level, bool) or not isinstance(level, numbers.Real):
        raise ChannelError(f"level must be a probability in (0, 1); got {level!r}")
    level = float(level)
    if math.isnan(level) or not 0.0 < level < 1.0:
        raise ChannelError(f"level must be a probability in (0, 1); got {level}")
    ch = _as_channel(channel)

    def prob(tau: int, T: int) -> float:
        return violation_probability(ch, horizon, tau, T)

    lo, hi = 0, horizon  # prob(1, horizon) == 0 < level
    while lo < hi:
        mid = (lo + hi) // 2
        if prob(1, mid) < level:
            hi = mid
        else:
            lo = mid + 1
    T = lo
    lo, hi = 1, horizon  # the largest tau with prob < level; prob(1, T) < level
    while lo < hi:
        mid = (lo + hi + 1) // 2
        if prob(mid, T) < level:
            lo = mid
        else:
            hi = mid - 1
    return lo, T, prob(lo, T)


# --------------------------------------------------------------------------- empirical risk


def respects_bounds_rows(received: Any, tau: int, T: int) -> np.ndarray:
    """:func:`~lossympc.network.channels.respects_bounds` for every row of a 2-D array.

    ``received`` has shape ``(episodes, steps)`` (bool or 0/1); returns a bool array of shape
    ``(episodes,)``. Vectorized with window sums: a dropout run longer than ``T`` is a
    window of ``T + 1`` losses; a too-short received run is a reception at ``k`` followed by
    a loss at ``k + 1`` without ``tau`` receptions in ``k - tau + 1 .. k``.
    """
    tau = _check_int(tau, "tau", 1)
    T = _check_int(T, "T", 0)
    r = np.asarray(received)
    if r.ndim != 2:
        raise ChannelError(f"received must be 2-D (episodes, steps); got shape {r.shape}")
    if r.dtype != bool:
        if not np.isin(r, (0, 1)).all():
            raise ChannelError("received must hold only 0/1 (or bool)")
        r = r.astype(bool)
    E, K = r.shape
    ok = np.ones(E, dtype=bool)
    if K == 0:
        return ok
    zeros = np.zeros((E, 1), dtype=np.int64)
    lost = np.concatenate([zeros, np.cumsum(~r, axis=1)], axis=1)
    if T + 1 <= K:
        ok &= ~np.any(lost[:, T + 1 :] - lost[:, : K - T] == T + 1, axis=1)
    if K >= 2 and tau > 1:
        got = np.concatenate([zeros, np.cumsum(r, axis=1)], axis=1)
        ends = r[:, :-1] & ~r[:, 1:]  # reception at k, loss at k + 1, k = 0..K-2
        k = np.arange(K - 1)
        start = k + 1 - tau
        full = np.zeros((E, K - 1), dtype=bool)
        valid = start >= 0
        full[:, valid] = (got[:, k[valid] + 1] - got[:, start[valid]]) == tau
        ok &= ~np.any(ends & ~full, axis=1)
    return ok


def _attr_bounds(ds: Any, name: str) -> tuple[int, int] | None:
    text = ds.attrs.get(f"{name}_design_bounds", "")
    if not text:
        return None
    value = json.loads(text)
    return None if value is None else (int(value[0]), int(value[1]))


def campaign_risk(
    ds: Any,
    summary: Any,
    bounds: Mapping[str, tuple[int, int] | None] | None = None,
    tol: float = DEFAULT_TOL,
) -> dict[str, Any]:
    """Empirical risk of a campaign (the content of ``DIR/risk.json``).

    ``ds``/``summary`` are a campaign's ``episodes.nc`` dataset and ``summary.parquet``
    table; ``bounds`` the design ``(tau, T)`` by channel (default: the dataset's
    ``sensor_design_bounds`` / ``actuator_design_bounds`` attributes). A constraint is broken
    when ``max_state_excess`` or ``max_input_excess`` exceeds ``tol``. Per channel: the
    number and fraction of episodes whose realization breaks the bounds, how many of those
    broke a constraint, and the exact probability of breaking them
    (:func:`violation_probability`). Overall: episodes breaking any bound, episodes breaking
    a constraint, and those that broke a constraint although every bound held (the
    guarantee says: none).
    """
    n_ep = int(ds.sizes["episode"])
    steps = int(ds.sizes["k"])
    broken = (np.asarray(summary["max_state_excess"], float) > tol) | (
        np.asarray(summary["max_input_excess"], float) > tol
    )
    any_break = np.zeros(n_ep, dtype=bool)
    known = True
    channels: dict[str, Any] = {}
    for name, var in CHANNELS.items():
        spec = json.loads(ds.attrs.get(name, '{"model": "none"}'))
        b = bounds.get(name) if bounds is not None else _attr_bounds(ds, name)
        entry: dict[str, Any] = {
            "model": spec,
            "probabilistic": is_probabilistic(spec),
            "design_bounds": None if b is None else [int(b[0]), int(b[1])],
            "episodes_breaking_bounds": None,
            "fraction_breaking_bounds": None,
            "breaking_bounds_and_constraint": None,
            "probability_breaking_bounds": None,
        }
        if b is None:
            known = False
        else:
            ok = respects_bounds_rows(ds[var].values, b[0], b[1])
            bad = ~ok
            any_break |= bad
            entry["episodes_breaking_bounds"] = int(bad.sum())
            entry["fraction_breaking_bounds"] = float(bad.mean()) if n_ep else 0.0
            entry["breaking_bounds_and_constraint"] = int((bad & broken).sum())
            try:
                entry["probability_breaking_bounds"] = violation_probability(
                    spec, steps, b[0], b[1]
                )
            except ChannelError:
                pass
        channels[name] = entry
    return {
        "episodes": n_ep,
        "steps": steps,
        "tol": tol,
        "channels": channels,
        "episodes_breaking_any_bound": int(any_break.sum()) if known else None,
        "fraction_breaking_any_bound": (float(any_break.mean()) if n_ep else 0.0)
        if known
        else None,
        "episodes_breaking_constraint": int(broken.sum()),
        "constraint_broken_within_bounds": int((broken & ~any_break).sum()) if known else None,
    }
