"""Campaign chunk files: ASCII string arrays are stored as bytes and read back as the same
unicode arrays; other strings stay unicode; a chunk written with unicode arrays (the
earlier writer) still loads; every file is still checked against its record."""

from __future__ import annotations

import hashlib
import io
import json

import numpy as np
import pandas as pd
import pytest

from lossympc.sim import campaign
from lossympc.sim.campaign import CampaignError
from lossympc.sim.results import _ascii_bytes, _ascii_str

CID = "c" * 32


def _chunk(start: int, stop: int, status: str = "solved") -> tuple[dict, pd.DataFrame]:
    rng = np.random.default_rng(start)
    e = stop - start
    arrays = {
        "x": rng.normal(size=(e, 6, 3)),
        "feasible": rng.random((e, 6)) < 0.5,
        # run_many's string arrays are transposed views (Fortran order)
        "u_source": np.array(["new", "buffer", "terminal", "zero", "none", "new"] * e,
                             dtype="<U8").reshape(6, e).T,
        "status": np.full((e, 6), status),
        "episode": np.arange(start, stop, dtype=np.int64),
    }  # fmt: skip
    summary = pd.DataFrame({"episode": arrays["episode"],
                            "dev_outside_S": pd.array([1] * (e - 1) + [pd.NA], "Int64")})
    return arrays, summary


def test_string_arrays_round_trip_as_bytes(tmp_path):
    arrays, summary = _chunk(4, 9)
    campaign._store_chunk(tmp_path, 1, 4, 9, (arrays, summary), CID)
    with np.load(tmp_path / "chunk-000001.npz") as z:
        assert z["u_source"].dtype == np.dtype("S8") and z["status"].dtype == np.dtype("S6")
        assert z["x"].dtype == np.float64 and z["feasible"].dtype == bool
    got, got_summary = campaign._load_chunk(tmp_path, 1, 4, 9, CID)
    assert set(got) == set(arrays)
    for k, v in arrays.items():
        assert got[k].dtype == v.dtype, k
        np.testing.assert_array_equal(got[k], v, err_msg=k)
    pd.testing.assert_frame_equal(got_summary, summary)


def test_non_ascii_strings_stay_unicode(tmp_path):
    arrays, summary = _chunk(0, 3, status="résolu")
    campaign._store_chunk(tmp_path, 0, 0, 3, (arrays, summary), CID)
    with np.load(tmp_path / "chunk-000000.npz") as z:
        assert z["status"].dtype.kind == "U" and z["u_source"].dtype.kind == "S"
    got, _ = campaign._load_chunk(tmp_path, 0, 0, 3, CID)
    assert got["status"].tolist() == arrays["status"].tolist()


def test_a_chunk_of_the_unicode_writer_still_loads(tmp_path):
    """A chunk stored before string arrays were written as bytes (``--resume`` of a campaign
    started by the earlier version)."""
    arrays, summary = _chunk(0, 4)
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    npz = buf.getvalue()
    pq = io.BytesIO()
    summary.to_parquet(pq, engine="pyarrow", index=False)
    (tmp_path / "chunk-000000.npz").write_bytes(npz)
    (tmp_path / "chunk-000000.parquet").write_bytes(pq.getvalue())
    record = {"format": "lossympc-chunk", "campaign_id": CID, "chunk": 0, "start": 0,
              "stop": 4, "npz_sha256": hashlib.sha256(npz).hexdigest(),
              "parquet_sha256": hashlib.sha256(pq.getvalue()).hexdigest()}  # fmt: skip
    (tmp_path / "chunk-000000.json").write_text(json.dumps(record))
    got, _ = campaign._load_chunk(tmp_path, 0, 0, 4, CID)
    np.testing.assert_array_equal(got["u_source"], arrays["u_source"])
    assert got["u_source"].dtype == np.dtype("<U8")


def test_a_changed_byte_is_refused(tmp_path):
    arrays, summary = _chunk(0, 2)
    campaign._store_chunk(tmp_path, 0, 0, 2, (arrays, summary), CID)
    path = tmp_path / "chunk-000000.npz"
    blob = bytearray(path.read_bytes())
    i = blob.index(b"terminal")
    blob[i] = ord("T")
    path.write_bytes(bytes(blob))
    with pytest.raises(CampaignError, match="fails its checksum"):
        campaign._load_chunk(tmp_path, 0, 0, 2, CID)


def test_ascii_casts():
    u = np.array([["new", "buffer"], ["", "terminal"]], dtype="<U8")
    raw = _ascii_bytes(u)
    assert raw is not None and raw.dtype == np.dtype("S8")
    back = _ascii_str(raw)
    assert back.dtype == u.dtype and back.tolist() == u.tolist()
    assert _ascii_bytes(np.array(["é"])) is None
    with pytest.raises(ValueError, match="non-ASCII"):
        _ascii_str(np.array([b"\xe9t\xe9"], dtype="S3"))
    assert _ascii_str(np.zeros((0, 2), dtype="S4")).shape == (0, 2)
    f = np.array([["a", "bb", "ccc"], ["dddd", "", "e"]], dtype="<U4").T  # Fortran order
    raw = _ascii_bytes(f)
    assert raw is not None and raw.tolist() == [[s.encode() for s in r] for r in f.tolist()]
    back = _ascii_str(raw)
    assert back.dtype == f.dtype and back.tolist() == f.tolist()
    assert _ascii_bytes(np.array([["a", "é"], ["b", "c"]]).T) is None
    strided = np.array([["new", "x", "buffer"]] * 3)[:, ::2]  # neither order: copied
    assert _ascii_str(_ascii_bytes(strided)).tolist() == strided.tolist()
