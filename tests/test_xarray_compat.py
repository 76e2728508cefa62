"""lossympc._xarray: xarray without its eager ``dask.array`` import, same answers.

Run in fresh interpreters (the import state of this one is the test suite's)."""

from __future__ import annotations

import subprocess
import sys
import textwrap

import pytest

pytest.importorskip("dask")


def _run(code: str) -> str:
    out = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True,
                         text=True, timeout=120, check=True)  # fmt: skip
    return out.stdout.strip()


def test_datasets_are_built_without_importing_dask_array():
    """A dataset of NumPy arrays (what every simulation writes) leaves ``dask.array``
    unimported; plain xarray imports it on the first Variable (fails if the entry is not
    installed, or xarray stops importing it: then this module can go)."""
    got = _run("""
        import sys
        import numpy as np
        from lossympc._xarray import xr
        from lossympc.sim.results import _xr
        assert _xr() is xr
        xr.Dataset({"x": (("e", "k"), np.zeros((2, 3))), "s": ("e", np.array(["a", "b"]))})
        print("dask.array" in sys.modules)
    """)
    assert got == "False"
    plain = _run("""
        import sys
        import numpy as np
        import xarray as xr
        xr.Variable(("x",), np.zeros(3))
        print("dask.array" in sys.modules)
    """)
    assert plain == "True"


def test_dask_arrays_are_recognised_once_dask_array_is_imported():
    """The deferred entry answers as xarray's own: no Dask type before ``dask.array`` is
    imported, its ``Array`` after; a Dask-backed variable stays lazy (chunked), a masked
    array is still filled with NaN, and the version is Dask's."""
    got = _run("""
        import numpy as np
        from lossympc._xarray import xr
        from xarray.namedarray import pycompat
        before = pycompat.array_type("dask")
        import dask
        import dask.array as da
        after = pycompat.array_type("dask")
        ds = xr.Dataset({"a": ("x", da.zeros(4, chunks=2))})
        masked = xr.Variable(("x",), np.ma.masked_array([1.0, 2.0], mask=[False, True]))
        print(before == (), after == (da.Array,), ds.a.chunks == ((2, 2),),
              np.isnan(masked.values[1]), str(pycompat.mod_version("dask")) == dask.__version__)
    """)
    assert got == "True True True True True"


def test_the_entry_is_left_alone_where_it_is_not_needed(monkeypatch):
    """Not installed where xarray already has its entry, where ``dask.array`` is imported,
    or where Dask is missing."""
    import importlib.util

    from xarray.namedarray import pycompat

    from lossympc import _xarray

    cache = dict(pycompat._cached_duck_array_modules)
    try:
        pycompat._cached_duck_array_modules["dask"] = "xarray's own"
        assert not _xarray.defer_dask_array_import()
        assert pycompat._cached_duck_array_modules["dask"] == "xarray's own"
        del pycompat._cached_duck_array_modules["dask"]
        monkeypatch.setitem(sys.modules, "dask.array", sys.modules.get("dask.array", object()))
        assert not _xarray.defer_dask_array_import()
        monkeypatch.delitem(sys.modules, "dask.array")
        real = importlib.util.find_spec

        def no_dask(name, *args):
            return None if name == "dask" else real(name, *args)

        monkeypatch.setattr(importlib.util, "find_spec", no_dask)
        assert not _xarray.defer_dask_array_import()
        assert "dask" not in pycompat._cached_duck_array_modules
    finally:
        pycompat._cached_duck_array_modules.clear()
        pycompat._cached_duck_array_modules.update(cache)
