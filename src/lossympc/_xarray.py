"""xarray, imported here with one start-up cost deferred: its check for Dask arrays.

Every new xarray ``Variable`` passes through ``as_compatible_data``, which tests
``isinstance(data, array_type("dask"))``; the first such test imports ``dask.array``
wherever Dask is installed (it is, for campaigns on a cluster): ~0.6 s on the test machine,
a fifth of a ``lossympc simulate`` of 10,000 thesis-ch2 episodes that never sees a Dask
array. No object can be a Dask array before ``dask.array`` is imported, so until then the
test's answer is known. :func:`defer_dask_array_import` gives xarray's cache of duck-array
modules (``xarray.namedarray.pycompat._cached_duck_array_modules``, a private name) an
entry for ``"dask"`` whose ``type`` is ``()`` while ``dask.array`` is not imported and
``(dask.array.Array,)`` as soon as it is (by anyone): the same answers as xarray's own
entry, without the import. It does nothing where that cache or its class is missing (an
xarray that works otherwise), where Dask is not installed or ``dask.array`` is already
imported (xarray's own entry is then as cheap), or where xarray already made its entry.

Import ``xr`` from here instead of ``import xarray as xr`` in lossympc's modules.
"""

from __future__ import annotations

import functools
import importlib.util
import sys
from typing import Any

import xarray as xr

__all__ = ["defer_dask_array_import", "xr"]


def _lazy_dask_entry(pycompat: Any) -> Any:
    """The cache entry: a ``DuckArrayModule`` whose attributes are read when asked for."""

    class LazyDask(pycompat.DuckArrayModule):  # type: ignore[misc, name-defined]
        available = True

        def __init__(self) -> None:  # (the base class imports the module: not that)
            pass

        @property
        def module(self) -> Any:  # type: ignore[override]
            import dask

            return dask

        @functools.cached_property
        def version(self) -> Any:  # type: ignore[override]
            try:  # (xarray's own entry gives 0.0.0 for a Dask that fails to import)
                return pycompat.Version(self.module.__version__)
            except (ImportError, AttributeError):
                return pycompat.Version("0.0.0")

        @property
        def type(self) -> tuple[type, ...]:  # type: ignore[override]
            array = sys.modules.get("dask.array")
            cls = getattr(array, "Array", None)  # (None while dask.array is half-imported)
            return () if cls is None else (cls,)

    return LazyDask()


def defer_dask_array_import() -> bool:
    """Install the deferred ``"dask"`` entry (see the module docstring); whether it was."""
    try:
        from xarray.namedarray import pycompat
    except ImportError:
        return False
    cache = getattr(pycompat, "_cached_duck_array_modules", None)
    needed = ("DuckArrayModule", "Version", "array_type")
    if not isinstance(cache, dict) or not all(hasattr(pycompat, n) for n in needed):
        return False
    if "dask" in cache or "dask.array" in sys.modules:
        return False
    if importlib.util.find_spec("dask") is None:
        return False
    cache["dask"] = _lazy_dask_entry(pycompat)
    return True


defer_dask_array_import()
