"""A cache of offline designs (gains, invariant sets, tightened constraints) on disk.

The design of a scenario (:func:`~lossympc.control.design.design_from_scenario`: the gain
search and every set, seconds to minutes) depends only on the scenario's design inputs, so
a second run of the same scenario can reuse it. :func:`cached_design` looks the design up
by :func:`design_key`, the SHA-256 of a canonical JSON document (:func:`design_inputs`) of

- everything :func:`design_from_scenario` reads: ``scheme``, ``A``, ``B``, ``C``, the sets
  ``W``, ``V``, ``X``, ``U``, ``E0`` (their inequalities ``A z <= b``), ``Q``, ``R``, ``N``,
  ``K``, ``L``, ``Qo``, ``Ro``, ``x0``, ``e0``, ``erpi_tau``, the ``gain_search`` mode and,
  for the dropout scheme, the design bounds ``(tau, T)`` of both channels (values after
  ``--set`` overrides, exact to the last bit: floats as their shortest round-trip repr);
- the lossympc version, a digest of the source files of the design code (the ``control``,
  ``sets``, ``models`` and ``network`` subpackages: an edited checkout never reuses a
  design made by other code) and the versions of Python, NumPy, SciPy and DAQP.

Simulation-only keys (``steps``, ``seed``, ``disturbance``, a probabilistic channel's drop
probability once its design bounds are fixed, ...) are not in the key: changing them reuses
the design.

Where. One file per design, ``<key>.design`` in :func:`cache_dir`: ``$LOSSYMPC_CACHE_DIR``
when set, else the platform's user cache folder (``platformdirs.user_cache_dir``: e.g.
``~/.cache/lossympc/designs`` on Linux, ``~/Library/Caches/lossympc/designs`` on macOS).
The folder is safe to delete at any time; entries are small (10-100 kB).

Integrity. An entry is written to a temporary file, flushed and renamed
(:func:`~lossympc._atomic_io.write_bytes_atomic`), so readers never see half of one and
concurrent writers of the same key both leave a complete entry. It starts with a header
line and the SHA-256 of its payload; it is trusted only when the checksum matches, the
payload names the same key, and it unpickles with an allow-list (classes of lossympc and
the NumPy array constructors; nothing else can be called while loading). An entry that
fails any check (truncated, altered, written by a foreign program) is ignored, reported
through ``log`` and replaced by a freshly computed design; it never stops a run.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import io
import json
import os
import pickle
import platform
import time
from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from lossympc import __version__
from lossympc._atomic_io import ensure_dir, read_regular_file, write_bytes_atomic
from lossympc.errors import LossyMPCError

__all__ = [
    "CACHE_ENV",
    "CachedDesign",
    "cache_dir",
    "cache_path",
    "cached_design",
    "design_inputs",
    "design_key",
    "load_entry",
]

#: Environment variable that overrides the cache folder.
CACHE_ENV = "LOSSYMPC_CACHE_DIR"
_MAGIC = b"lossympc-design-cache 1\n"
_SUFFIX = ".design"
_MAX_ENTRY = 256 << 20
_FORMAT = 1


def cache_dir() -> Path:
    """The cache folder: ``$LOSSYMPC_CACHE_DIR`` if set (and not empty), else
    ``platformdirs.user_cache_dir("lossympc") / "designs"``. Not created here."""
    env = os.environ.get(CACHE_ENV, "").strip()
    if env:
        return Path(env).expanduser()
    import platformdirs

    return Path(platformdirs.user_cache_dir("lossympc", appauthor=False)) / "designs"


#: The parts of the package the design runs (their source is in the key); the simulator,
#: the CLI, reports and scenario parsing are not (parsed values are in the key themselves).
_DESIGN_CODE = ("control", "sets", "models", "network", "errors.py", "__init__.py")


@lru_cache(maxsize=1)
def _source_digest() -> str:
    """SHA-256 over the design code's ``.py`` files (:data:`_DESIGN_CODE`: relative path and
    bytes), computed once per process."""
    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    files = [p for part in _DESIGN_CODE for p in
             ((root / part).rglob("*.py") if (root / part).is_dir() else [root / part])]
    for path in sorted(files):
        h.update(path.relative_to(root).as_posix().encode() + b"\0")
        h.update(path.read_bytes() + b"\0")
    return h.hexdigest()


def _dist_version(name: str) -> str | None:
    try:
        return importlib.metadata.version(name)
    except importlib.metadata.PackageNotFoundError:
        return None


def _code_identity() -> dict[str, Any]:
    return {
        "lossympc": __version__,
        "source_sha256": _source_digest(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scipy": _dist_version("scipy"),
        "daqp": _dist_version("daqp"),
    }


def _array(value: Any) -> Any:
    if value is None:
        return None
    a = np.asarray(value, dtype=float)
    return {"shape": list(a.shape), "data": a.ravel().tolist()}


def _polytope(P: Any) -> Any:
    if P is None:
        return None
    return {"A": _array(P.A), "b": _array(P.b)}


def design_inputs(scenario: Any) -> dict[str, Any]:
    """The document :func:`design_key` hashes: every design input of ``scenario`` (a
    :class:`~lossympc.scenarios.Scenario`) and the code identity (see the module docstring).

    Raises what :func:`~lossympc.control.design.design_from_scenario` raises for a bad
    ``gain_search`` or a dropout-scheme channel without design bounds.
    """
    from lossympc.control.design import channel_bounds, scenario_gain_search

    sc = scenario
    sets = sc.sets
    doc: dict[str, Any] = {
        "format": _FORMAT,
        "code": _code_identity(),
        "scheme": str(sc.scheme),
        "N": int(sc.N),
        "gain_search": scenario_gain_search(sc),
        "erpi_tau": None if getattr(sc, "erpi_tau", None) is None else int(sc.erpi_tau),
        "sets": {k: _polytope(sets.get(k)) for k in ("W", "V", "X", "U", "E0")},
    }
    for name in ("A", "B", "C", "Q", "R", "K", "L", "Qo", "Ro", "x0", "e0"):
        doc[name] = _array(getattr(sc, name, None))
    if sc.scheme == "dropout-output-feedback":
        net = getattr(sc, "network", {}) or {}
        doc["channel_bounds"] = {
            which: list(channel_bounds(net.get(which), which)) for which in ("sensor", "actuator")
        }
    return doc


def design_key(scenario: Any) -> str:
    """SHA-256 (hex) of :func:`design_inputs` as canonical JSON (sorted keys)."""
    return _key_of(design_inputs(scenario))


def _key_of(inputs: dict[str, Any]) -> str:
    text = json.dumps(inputs, sort_keys=True, separators=(",", ":"), allow_nan=True)
    return hashlib.sha256(text.encode()).hexdigest()


def cache_path(key: str, folder: str | os.PathLike | None = None) -> Path:
    """The entry file of ``key`` in ``folder`` (default :func:`cache_dir`)."""
    return Path(folder if folder is not None else cache_dir()) / f"{key}{_SUFFIX}"


# ------------------------------------------------------------------- entries on disk


class _DesignUnpickler(pickle.Unpickler):
    """Loads only lossympc classes and NumPy's array/dtype constructors."""

    _NUMPY = {
        ("numpy", "dtype"),
        ("numpy", "ndarray"),
        ("numpy._core.numeric", "_frombuffer"),
        ("numpy.core.numeric", "_frombuffer"),
        ("numpy._core.multiarray", "_reconstruct"),
        ("numpy.core.multiarray", "_reconstruct"),
        ("numpy._core.multiarray", "scalar"),
        ("numpy.core.multiarray", "scalar"),
    }

    def find_class(self, module: str, name: str) -> Any:
        if (module, name) in self._NUMPY or module == "numpy.dtypes":
            return super().find_class(module, name)
        if module == "lossympc" or module.startswith("lossympc."):
            obj = super().find_class(module, name)
            if isinstance(obj, type):
                return obj
        raise pickle.UnpicklingError(f"{module}.{name} is not allowed in a design cache entry")


def _encode(key: str, inputs: dict[str, Any], design: Any) -> bytes:
    payload = pickle.dumps({"key": key, "inputs": inputs, "design": design}, protocol=5)
    digest = hashlib.sha256(payload).hexdigest().encode()
    return _MAGIC + digest + b"\n" + payload


def _decode(blob: bytes, key: str) -> Any:
    """The design in ``blob`` if it is a sound entry of ``key``; else raise ValueError."""
    from lossympc.control.design import Design

    head = len(_MAGIC) + 65
    if not blob.startswith(_MAGIC) or len(blob) < head or blob[head - 1 : head] != b"\n":
        raise ValueError("not a design cache entry (bad header)")
    digest, payload = blob[len(_MAGIC) : head - 1].decode("ascii", "replace"), blob[head:]
    if hashlib.sha256(payload).hexdigest() != digest:
        raise ValueError("checksum mismatch (truncated or altered)")
    try:
        data = _DesignUnpickler(io.BytesIO(payload)).load()
    except Exception as exc:  # any unpickling failure means: do not trust it
        raise ValueError(f"unreadable payload ({type(exc).__name__}: {exc})") from None
    if not isinstance(data, dict) or data.get("key") != key:
        raise ValueError("the entry belongs to another key")
    design = data.get("design")
    if not isinstance(design, Design):
        raise ValueError("the entry holds no design")
    return design


def load_entry(key: str, folder: str | os.PathLike | None = None) -> Any:
    """The cached design of ``key``, or None when there is none.

    Raises ValueError (saying why) when an entry exists but is not sound.
    """
    path = cache_path(key, folder)
    if not os.path.lexists(path):
        return None
    try:
        blob = read_regular_file(path, _MAX_ENTRY, "design cache entry")
    except LossyMPCError as exc:
        raise ValueError(str(exc)) from None
    return _decode(blob, key)


@dataclass(frozen=True)
class CachedDesign:
    """What :func:`cached_design` returns: the ``design``, whether it came from the cache
    (``hit``), its ``key``, the entry ``path`` (None with ``use_cache=False``) and the
    ``seconds`` the lookup plus any design took."""

    design: Any
    hit: bool
    key: str | None
    path: Path | None
    seconds: float


def cached_design(
    scenario: Any,
    *,
    use_cache: bool = True,
    folder: str | os.PathLike | None = None,
    design_fn: Callable[[Any], Any] | None = None,
    log: Callable[[str], None] | None = None,
) -> CachedDesign:
    """The design of ``scenario``, from the cache when a sound entry exists.

    Parameters
    ----------
    scenario : Scenario
        A parsed linear scenario.
    use_cache : bool
        False: design afresh and neither read nor write the cache (``--no-cache``).
    folder : path, optional
        The cache folder (default :func:`cache_dir`); created when an entry is written.
    design_fn : callable, optional
        ``scenario -> Design`` (default
        :func:`~lossympc.control.design.design_from_scenario`).
    log : callable, optional
        Receives one line when an entry is ignored (damaged) or cannot be written.

    Returns
    -------
    CachedDesign

    Raises
    ------
    DesignError
        What the design raises (nothing is cached then).
    """
    if design_fn is None:
        from lossympc.control.design import design_from_scenario as design_fn
    t0 = time.perf_counter()
    if not use_cache:
        return CachedDesign(design_fn(scenario), False, None, None, time.perf_counter() - t0)
    say = log or (lambda _text: None)
    inputs = design_inputs(scenario)
    key = _key_of(inputs)
    path = cache_path(key, folder)
    try:
        design = load_entry(key, folder)
    except ValueError as exc:
        say(f"design cache: ignoring {path} ({exc}); designing again")
        design = None
    if design is not None:
        return CachedDesign(design, True, key, path, time.perf_counter() - t0)
    design = design_fn(scenario)
    limit = getattr(design, "limit_hrep", None)
    if limit is not None:
        limit()  # the runs' outer bound of E + tube, stored with the design (LPs in 3-D and up)
    try:
        blob = _encode(key, inputs, design)
        _decode(blob, key)  # only what loads back is stored
        ensure_dir(path.parent, "design cache folder")
        write_bytes_atomic(path, blob)
    except Exception as exc:  # a cache that cannot be written never stops a run
        say(f"design cache: could not store the design in {path} ({exc}); continuing")
    return CachedDesign(design, False, key, path, time.perf_counter() - t0)
