"""Monte Carlo campaigns: many episodes, in chunks, in-process, on a local pool or on Dask,
resumable.

A campaign runs episodes ``0 .. N-1`` of one scenario and design with base seed ``s``.
Episode ``i`` depends only on ``(s, i)`` (:func:`~lossympc.sim.linear.episode_rngs`), so
the results are the same whatever runs them, in whatever order, with however many workers.

Execution. Episodes are grouped into chunks of ``C`` consecutive episodes (chunk ``j``
holds ``j*C .. min((j+1)*C, N) - 1``), one task per chunk. Where they run:

- ``client``: an existing :class:`distributed.Client` (a sweep on ``--scheduler`` shares
  one);
- ``scheduler="tcp://HOST:PORT"`` or ``"tls://HOST:PORT"`` (``tls``: CA, certificate and
  key files): an existing Dask cluster; other schemes are refused, and the connection and
  its handshake have a hard deadline (:data:`CONNECT_TIMEOUT`);
- ``workers=W >= 2``: this process and a pool of ``W - 1`` worker processes of this
  machine (:class:`concurrent.futures.ProcessPoolExecutor`), forked from this process once
  the design is built, stopped at the end (:class:`_LocalPool`); each takes the next chunk
  when it is free (:func:`_run_on_pool`), and forked children hand their chunks' numeric
  arrays back through shared memory (:mod:`lossympc.sim.shared_results`). No socket at
  all: parent and children talk over pipes, so nothing can connect to them (the project's
  rule that services listen on loopback and authenticate their peers has nothing to apply
  to). Where the platform cannot fork, the children are spawned and unpickle the payload
  (same results, slower start);
- ``workers=1``: in this process (no pool, no pickling; the results are identical since each
  episode depends only on ``(seed, i)``);
- neither: in this process below :data:`LARGE_CAMPAIGN` episodes or on a one-core machine,
  else a local pool with one worker per core.

The scenario and the design are built once, in this process (the design from the design
cache when ``design_cache``, :mod:`lossympc.control.design_cache`). Forked children inherit
them, and the modules already imported (pandas and pyarrow are imported before the fork for
that), with nothing pickled; each builds its :class:`~lossympc.sim.linear.EpisodeRunner`
once, on its first chunk, and reuses it for every later chunk (a pool serves one campaign).
On Dask (``client``, ``scheduler``) they are pickled once and scattered to every worker once
(about 13 kB for thesis-ch2), and each worker builds its runner once per campaign. Rebuilding
the design on each worker instead would cost the gain search (10 s for thesis-ch2) or, with
K/L fixed, still about 1.6 s per worker. A chunk's episodes are simulated into stacked arrays
(:meth:`~lossympc.sim.linear.EpisodeRunner.run_many`) and its summary rows computed from them
(:func:`~lossympc.sim.results.summary_from_arrays`). A pool child (same machine, same folders)
stores the chunk's files itself (the checkpoint) and hands back the arrays (shared memory
when forked, else the pipe) and summary rows; this process merges them from memory, as it
does with its own chunks
(the files are read and verified only by a later ``--resume``), a tick of the progress bar
and of ``on_chunk`` per chunk. A Dask worker (maybe on another machine) returns the
arrays and this process writes them. A pool child that dies (killed, out of memory) ends the
campaign with a :class:`CampaignError` (the chunks stored so far are kept: ``--resume``
continues); Ctrl-C (SIGINT to the whole process group) is ignored by the children and stops
the pool in this process, its running chunks ended at once (half-written temporaries are
deleted); a parent killed outright takes its children with it (Linux: ``PR_SET_PDEATHSIG``).
On Dask a worker that dies is replaced by its nanny and the scheduler reruns its task
elsewhere (``distributed.scheduler.allowed-failures`` times, default 3).

Ownership. A campaign holds an exclusive lock on its folder for the whole run
(:func:`~lossympc._lock.folder_lock`, lock file ``campaign.lock`` holding its PID): a second
campaign into the same folder is refused at once, naming the holder's PID; a lock left by a
killed run is taken over (the kernel released it).

Files (``out_dir`` with ``checkpoint=True``):

- ``campaign.json``: the manifest, written atomically *before* any work (design, cluster,
  chunk): a random ``campaign_id``, the full resolved scenario dict, ``inputs`` (the SHA-256
  of every input file: the scenario file and trace files), the lossympc version, seed, N, C;
  the design's K and L (``gains``) are added once the design is done; ``complete`` becomes
  true once the merged files are written;
- ``chunks/chunk-000123.npz`` and ``chunks/chunk-000123.parquet``: each chunk's recorded
  arrays (those of :meth:`~lossympc.sim.linear.EpisodeRunner.run`, stacked, plus
  ``episode``) and summary rows, each written to a temporary file and renamed (not
  fsynced: after a crash, a file that never reached the disk fails its checksum and the
  chunk runs again); then ``chunks/chunk-000123.json``, the chunk's record: the campaign id, its
  episodes and the SHA-256 of both files. Only a chunk whose record names this campaign and
  whose files match the checksums counts as done. The merged files are built from the chunks
  this run computed, held in memory (the arrays their files were written from: not read
  back), and from the chunks of an earlier run found done, read and verified again at the
  merge (a chunk file changed meanwhile is refused). (NumPy's ``.npz``
  rather than NetCDF: writing or reading one small NetCDF file through h5netcdf costs
  0.3-1 s, more than the chunk's episodes; the merged ``episodes.nc`` is built from the
  arrays by :func:`~lossympc.sim.results.episodes_dataset`, exactly as a sequential run
  builds it);
- at the end ``episodes.nc`` and ``summary.parquet`` (:func:`~lossympc.sim.results.write_results`,
  atomic), ``risk.json`` when a channel is probabilistic
  (:func:`~lossympc.network.risk.campaign_risk`); then ``chunks/`` is removed.

Resume (``resume=True``) after Ctrl-C, a killed client or killed workers: there must be a
valid manifest (else :class:`CampaignError`, and nothing is deleted); it must match (same
scenario dict, seed, N, C, every input file's checksum; else the error says what differs or
which file changed); a chunk counts as done only if it verifies (see above); anything else
(half-written temporaries, a truncated or altered file, a chunk of another campaign) is
deleted and rerun, and ``log`` says so. So every episode is run and stored exactly once in
the merged files, which are checked to hold episodes ``0 .. N-1``, each once, before they
are written. Without ``resume`` a folder with an unfinished campaign, or with chunk files
but no manifest, is refused (nothing is deleted by accident); a finished one is replaced.
"""

from __future__ import annotations

import contextlib
import copy
import dataclasses
import datetime as _dt
import functools
import hashlib
import io
import json
import logging
import math
import multiprocessing
import os
import pickle
import re
import signal
import sys
import threading
import time
import uuid
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from lossympc import __version__
from lossympc._atomic_io import (
    check_output_dir,
    check_output_file,
    ensure_dir,
    make_dirs,
    read_regular_file,
    remove_created,
    write_bytes_atomic,
    write_json_atomic,
)
from lossympc._lock import folder_lock
from lossympc.errors import LossyMPCError
from lossympc.network.risk import CHANNELS, campaign_risk, is_probabilistic

__all__ = [
    "CHUNKS_DIR",
    "LARGE_CAMPAIGN",
    "LOCK_FILE",
    "MANIFEST_FILE",
    "RISK_FILE",
    "CampaignError",
    "CampaignResult",
    "ChunkDone",
    "Problem",
    "default_chunk",
    "input_hashes",
    "load_problem",
    "local_cluster",
    "read_manifest",
    "run_campaign",
]

MANIFEST_FILE = "campaign.json"
LOCK_FILE = "campaign.lock"
RISK_FILE = "risk.json"
CHUNKS_DIR = "chunks"
#: From this many episodes ``simulate`` runs a checkpointed campaign on all cores by default.
LARGE_CAMPAIGN = 1000
_MAX_DEFAULT_CHUNK = 250
_FORMAT = "lossympc-campaign"
_VERSION = 2
_CHUNK_FORMAT = "lossympc-chunk"
#: Largest manifest or chunk record read back (bytes).
_MAX_RECORD = 64 << 20


class CampaignError(LossyMPCError, ValueError):
    """A campaign that cannot start, resume or finish (message says why and what to do)."""


# --------------------------------------------------------------------------- the problem


@dataclass(frozen=True, eq=False)
class Problem:
    """A scenario ready for campaigns.

    ``scenario`` is what the simulator and the design read: its channels are
    :class:`~lossympc.network.spec.ChannelSpec` objects, which carry the design bounds
    ``tau``/``T`` of probabilistic channels themselves; ``design_scenario`` is the same
    scenario (kept for callers of the earlier interface), ``raw`` the scenario dict (a
    campaign's identity, stored in its manifest), ``bounds`` the design ``(tau, T)`` of
    each channel (``None`` where the channel has none) and ``inputs`` the files the
    scenario was read from, by role (``"scenario"``, ``"network.sensor.file"``, ...:
    absolute paths; their checksums go into the manifest).
    """

    scenario: Any
    design_scenario: Any
    raw: dict[str, Any]
    bounds: dict[str, tuple[int, int] | None]
    inputs: dict[str, str] = dataclasses.field(default_factory=dict)

    @classmethod
    def from_scenario(
        cls,
        scenario: Any,
        design_bounds: Mapping[str, tuple[int, int]] | None = None,
        inputs: Mapping[str, str] | None = None,
    ) -> Problem:
        """Wrap a loaded :class:`~lossympc.scenarios.Scenario`; ``design_bounds`` are explicit
        ``(tau, T)`` by channel name that replace the channels' own ``tau``/``T``,
        ``inputs`` the input files by role (default: the scenario's trace files)."""
        from lossympc.network.spec import ChannelSpec

        raw = copy.deepcopy(dict(scenario.raw))
        if design_bounds:
            specs = {
                name: ChannelSpec.coerce(getattr(scenario, name), f"network.{name}")
                .with_design_bounds(int(tau), int(T))
                for name, (tau, T) in design_bounds.items()
            }
            scenario = dataclasses.replace(scenario, **specs)
            for name, spec in specs.items():
                raw.setdefault("network", {})[name] = spec.to_table()
        bounds = {
            name: ChannelSpec.coerce(getattr(scenario, name), f"network.{name}").design_bounds
            for name in CHANNELS
        }
        files = dict(inputs) if inputs is not None else _trace_inputs(scenario)
        return cls(scenario, scenario, raw, bounds, files)

    @property
    def probabilistic(self) -> bool:
        """Whether a channel is ``bernoulli`` or ``gilbert-elliott``."""
        return any(is_probabilistic(getattr(self.scenario, name)) for name in CHANNELS)

    def design(self, cache: bool = False, log: Callable[[str], None] | None = None) -> Any:
        """Run the offline design (raises DesignError / NoInvariantSetError if none exists).

        ``cache``: reuse the design from the design cache when it holds this scenario's
        (:func:`~lossympc.control.design_cache.cached_design`), else design and store it;
        ``log`` receives a note about an entry that was ignored or could not be written."""
        if cache:
            return self.cached_design(True, log).design
        from lossympc.control.design import design_from_scenario

        return design_from_scenario(self.design_scenario)

    def cached_design(self, cache: bool = True, log: Callable[[str], None] | None = None) -> Any:
        """:func:`~lossympc.control.design_cache.cached_design` of the design scenario
        (``cache=False``: designed afresh, the cache untouched)."""
        from lossympc.control.design_cache import cached_design

        return cached_design(self.design_scenario, use_cache=cache, log=log)


def load_problem(name_or_path: str | os.PathLike, overrides: Sequence[str] = ()) -> Problem:
    """Load a scenario (built-in name or TOML path, ``--set`` overrides) as a :class:`Problem`.

    Channel tables (design bounds of probabilistic ones included, e.g.
    ``{model = "bernoulli", p = 0.2, tau = 1, T = 3}``) are checked and trace files read here,
    before any design.
    """
    from lossympc.scenarios import builtin_names, load_scenario_data, parse_scenario

    data, source, base_dir = load_scenario_data(name_or_path, overrides)
    inputs: dict[str, str] = {}
    path = Path(os.fspath(name_or_path)).expanduser()
    if os.fspath(name_or_path) not in builtin_names() and path.is_file():
        inputs["scenario"] = str(path.resolve())
    kind = data.pop("kind", "linear")
    if kind != "linear":
        raise CampaignError(
            f"{source}: kind = {kind!r}: campaigns and sweeps run linear scenarios "
            "(kind = \"linear\" or no kind) only"
        )
    scenario = parse_scenario(data, source=source, base_dir=base_dir)
    inputs.update(_trace_inputs(scenario))
    return Problem.from_scenario(scenario, None, inputs)


def _trace_inputs(scenario: Any) -> dict[str, str]:
    """``{"network.<channel>.file": absolute path}`` of the scenario's trace files."""
    from lossympc.network.channels import channel_from_spec

    out = {}
    for name in CHANNELS:
        spec = getattr(scenario, name, None)
        if spec is None:
            continue
        path = getattr(channel_from_spec(spec), "path", None)
        if path:
            out[f"network.{name}.file"] = str(Path(path).resolve())
    return out


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def input_hashes(inputs: Mapping[str, str]) -> dict[str, dict[str, str]]:
    """``{role: {"path": path, "sha256": hex}}`` of the input files (read now)."""
    from lossympc.errors import LossyMPCError as _Err

    out = {}
    for role, path in sorted(inputs.items()):
        try:
            data = read_regular_file(path, 1 << 31, f"input file ({role})")
        except _Err as exc:
            raise CampaignError(str(exc)) from None
        out[role] = {"path": path, "sha256": _sha256(data)}
    return out


# --------------------------------------------------------------------------- helpers


def default_chunk(episodes: int, in_process: bool = False, workers: int | None = None) -> int:
    """Episodes per chunk when none is given: on a cluster of unknown size about 40 chunks,
    at most 250 episodes each (a chunk of thesis-ch2 is then well under a second of one
    core); on a local pool of ``workers`` processes about 4 chunks per worker, at most 1024
    each; in this process (``in_process``) about 10 chunks, at most 1000 each: chunks there
    only checkpoint, and each costs its files (~25 ms), so fewer is faster.

    Large chunks matter because a chunk's episodes run in lock-step, up to 16 lanes of one
    per 64 episodes (:class:`~lossympc.sim.linear.EpisodeRunner`): chunks of 250 run on 4
    lanes. On a forked pool of 2 (thesis-ch2, 10,000 episodes, quiet 2-core machine, median
    of 3) chunks of 625, 1024 and 1250 took 3.24, 3.23 and 3.20 s, of 2500 and 5000 3.70 and
    3.44 s (the last chunk's verification and an uneven tail run alone); about 4 per worker
    also keep the progress bar moving."""
    if in_process:
        return max(1, min(4 * _MAX_DEFAULT_CHUNK, math.ceil(episodes / 10)))
    if workers is not None:
        return max(1, min(1024, math.ceil(episodes / (4 * max(workers, 1)))))
    return max(1, min(_MAX_DEFAULT_CHUNK, math.ceil(episodes / 40)))


def _int_arg(value: Any, name: str, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < minimum:
        raise CampaignError(f"{name} must be an integer >= {minimum}; got {value!r}")
    return int(value)


def _normal(obj: Any) -> Any:
    """JSON round trip: the form a manifest stores (arrays as lists, tuples as lists)."""

    def default(o: Any) -> Any:
        if hasattr(o, "tolist"):
            return o.tolist()
        if isinstance(o, _dt.date | _dt.time):
            return o.isoformat()
        raise TypeError(f"cannot store {type(o).__name__} in {MANIFEST_FILE}")

    return json.loads(json.dumps(obj, default=default, sort_keys=True))


def read_manifest(out_dir: str | os.PathLike) -> dict[str, Any] | None:
    """The campaign manifest in ``out_dir``, or None if there is none."""
    path = Path(out_dir) / MANIFEST_FILE
    if not os.path.lexists(path):
        return None
    try:
        data = json.loads(read_regular_file(path, _MAX_RECORD, "campaign manifest"))
    except (OSError, ValueError, LossyMPCError) as exc:
        raise CampaignError(
            f"{path}: unreadable campaign manifest ({exc}); remove the folder or pick another "
            "--out"
        ) from None
    if not isinstance(data, dict) or data.get("format") != _FORMAT:
        raise CampaignError(f"{path}: not a lossympc campaign manifest; pick another --out")
    missing = [k for k in ("scenario", "seed", "episodes", "chunk", "chunks", "gains")
               if k not in data]  # fmt: skip
    if missing:
        raise CampaignError(
            f"{path}: campaign manifest lacks {', '.join(missing)}; remove the folder or pick "
            "another --out"
        )
    return data


def _flat(obj: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(obj, dict):
        out: dict[str, Any] = {}
        for k, v in obj.items():
            out.update(_flat(v, f"{prefix}.{k}" if prefix else str(k)))
        return out or {prefix: {}}
    return {prefix: obj}


def _scenario_diff(old: Any, new: Any) -> str:
    a, b = _flat(old), _flat(new)
    keys = sorted(k for k in set(a) | set(b) if a.get(k, "<absent>") != b.get(k, "<absent>"))
    shown = ", ".join(
        f"{k}: {json.dumps(a.get(k, '<absent>'))} -> {json.dumps(b.get(k, '<absent>'))}"
        for k in keys[:3]
    )
    return shown + (f" (and {len(keys) - 3} more)" if len(keys) > 3 else "")


_CHUNK_FILE = re.compile(r"chunk-\d{6}\.(npz|parquet|json)")
_CHUNK_TMP = re.compile(r"\.chunk-\d{6}\.(npz|parquet|json)\..*\.tmp")


def _clear_chunks(chunk_dir: Path) -> None:
    """Remove this module's chunk files (and their temporaries) from ``chunk_dir``, then the
    folder if that left it empty; anything else in it is kept."""
    if not chunk_dir.is_dir():
        return
    for f in chunk_dir.iterdir():
        if f.is_file() and (_CHUNK_FILE.fullmatch(f.name) or _CHUNK_TMP.fullmatch(f.name)):
            f.unlink(missing_ok=True)
    with contextlib.suppress(OSError):
        chunk_dir.rmdir()


def _remove_temporaries(chunk_dir: Path) -> None:
    """Delete half-written chunk files (``.chunk-*.tmp``: a writer interrupted, e.g. a
    worker stopped with its cluster); they are never read. Quiet if the folder goes away
    meanwhile (the cluster closes in the background while the finished campaign removes
    its chunk folder)."""
    with contextlib.suppress(FileNotFoundError, NotADirectoryError):
        for stray in list(chunk_dir.iterdir()):
            if _CHUNK_TMP.fullmatch(stray.name):
                stray.unlink(missing_ok=True)


def _chunk_path(folder: Path, j: int, suffix: str) -> Path:
    return folder / f"chunk-{j:06d}{suffix}"


def _bounds_attr(b: tuple[int, int] | None) -> str:
    return json.dumps(None if b is None else [int(b[0]), int(b[1])])


# --------------------------------------------------------------------------- the task


class _ChunkRunner:
    """Runs chunks of one campaign: the :class:`~lossympc.sim.linear.EpisodeRunner` is
    built once (per process) and reused by every chunk."""

    def __init__(self, scenario: Any, design: Any, factory: Any) -> None:
        from lossympc.sim.linear import EpisodeRunner

        self.scenario, self.design = scenario, design
        self.runner = EpisodeRunner(scenario, design, factory)

    def __call__(
        self, seed: int, start: int, stop: int, into: Mapping[str, np.ndarray] | None = None
    ) -> tuple[dict[str, np.ndarray], Any]:
        """Episodes ``start .. stop-1``: their arrays stacked (plus ``episode``), and the
        chunk's summary rows. ``into``: the whole campaign's numeric arrays (episodes on
        the first axis, :attr:`layout`): the chunk's arrays are written into their rows
        (views of them are returned) instead of new arrays."""
        from lossympc.sim.results import summary_from_arrays

        out = None if into is None else {k: v[start:stop] for k, v in into.items()}
        arrays = self.runner.run_many(seed, range(start, stop), out=out)
        return arrays, summary_from_arrays(arrays, self.scenario, self.design, seed)

    def warm_up(self, seed: int) -> None:
        """Run one episode and its summary (discarded) before the episodes are timed, and
        before a pool forks, so that its children inherit what that loads instead of each
        loading it: Numba and the compiled loop (~0.45 s, :mod:`lossympc.sim.compiled_loop`),
        pandas, and the summary's per-design cache (the outer bound of E + S: its LPs take
        ~1.5 s in 4-D). Keeps the numeric arrays' :attr:`layout`
        (:meth:`~lossympc.sim.linear.EpisodeRunner.record_layout`)."""
        from lossympc.sim.results import summary_from_arrays

        arrays = self.runner.run_many(seed, [0])
        summary_from_arrays(arrays, self.scenario, self.design, seed)
        self.layout = self.runner.record_layout()


@functools.lru_cache(maxsize=16)
def _worker_runner(token: str, payload: bytes, thread: int) -> _ChunkRunner:
    """The chunk runner of campaign ``token`` in this worker thread: the payload (scenario,
    design, controller factory) is unpickled and the runner built once per worker thread,
    not once per chunk. ``token`` is unique per campaign, so runs never mix; ``thread``
    keeps a runner (whose controller has state) to one thread of a multi-threaded worker."""
    return _ChunkRunner(*pickle.loads(payload))


def _run_chunk(
    token: str, payload: bytes, seed: int, start: int, stop: int
) -> tuple[dict[str, np.ndarray], Any]:
    """A Dask task: episodes ``start .. stop-1`` of campaign ``token`` (see
    :class:`_ChunkRunner`); ``payload`` is scattered to each worker once."""
    return _worker_runner(token, payload, threading.get_ident())(seed, start, stop)


# --------------------------------------------------------------------------- the local pool

#: How the children of a local pool start: ``"fork"`` on Linux (they inherit the imported
#: modules and the built scenario and design: nothing is pickled or imported), else
#: ``"spawn"`` (each child imports lossympc and unpickles them on its first chunk; macOS has
#: fork, but system libraries there are not fork-safe).
_START_METHOD = "fork" if sys.platform.startswith("linux") else "spawn"
#: In a pool child: its payload ``(scenario, design, controller factory)``, or its pickled
#: bytes when spawned, and once its first chunk ran, its :class:`_ChunkRunner`.
_child: dict[str, Any] = {}


def _child_init(payload: Any, parent: int, runner: Any = None, shared: Any = None) -> None:
    """Initializer of every pool child: ignore SIGINT (Ctrl-C reaches the whole process
    group; the parent alone handles it and stops the pool), end with the parent (process
    ``parent``; Linux: the kernel sends SIGTERM when it exits, even killed with SIGKILL, so
    no orphan is left) and keep the campaign's payload. Forked, ``payload`` is the parent's
    objects themselves (inherited, not pickled), with the parent's warmed-up chunk runner
    ``runner`` (its controller, DAQP workspace and loaded compiled loop, each child's own
    copy) and the parent's :class:`~lossympc.sim.shared_results.SharedResults` ``shared``
    (the chunks' numeric arrays go there instead of over the pipe); spawned, their pickled
    bytes, unpickled and the runner built on the first chunk."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if sys.platform.startswith("linux"):
        import ctypes

        with contextlib.suppress(OSError, AttributeError):
            ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
        if os.getppid() != parent:  # the parent died before that: nobody waits for us
            os._exit(1)
    _child.clear()
    _child["payload"] = payload
    if runner is not None:
        _child["runner"] = runner
    _child["shared"] = shared


def _pool_chunk(
    seed: int, j: int, start: int, stop: int, chunk_dir: str | None, campaign_id: str
) -> Any:
    """A pool task: chunk ``j`` (episodes ``start .. stop-1``). The child's runner, inherited
    from the parent (forked) or built on its first chunk (spawned), serves every chunk (a
    pool serves one campaign). With
    ``chunk_dir`` the child stores the chunk itself (:func:`_store_chunk`: the checkpoint);
    either way it hands the arrays and summary rows to the parent, which merges them
    instead of reading the files back (~30 ms of the parent's CPU per chunk, taken from the
    children on a machine with as many cores as children): forked, the episode loop writes
    the numeric arrays straight into their rows of the parent's shared memory
    (:mod:`lossympc.sim.shared_results`) and only the strings and the summary go over the
    pipe; spawned, all of it goes over the pipe (~7 MB
    and ~8 ms per 1000 thesis-ch2 episodes). Returns ``(arrays sent, summary, names in
    order or None)``, which :meth:`_LocalPool.collect` turns back into a chunk result."""
    runner = _child.get("runner")
    if runner is None:
        payload = _child["payload"]
        if isinstance(payload, bytes):
            payload = pickle.loads(payload)
        runner = _child["runner"] = _ChunkRunner(*payload)
    shared = _child.get("shared")
    arrays, summary = runner(seed, start, stop, None if shared is None else shared.arrays)
    arrays = _strings_as_bytes(arrays)  # once, for the chunk file and the pipe
    if chunk_dir is not None:
        _store_chunk(Path(chunk_dir), j, start, stop, (arrays, summary), campaign_id)
    order = None
    if shared is not None:
        arrays, order = shared.put(start, stop, arrays)
    return arrays, summary, order


def _strings_as_bytes(arrays: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The arrays with the ASCII unicode ones (``u_source``, ``status``) as bytes (``S{n}``,
    :func:`~lossympc.sim.results._ascii_bytes`: a cast, one byte a character instead of
    four), how chunk files and the pool's pipe carry them (3 of a thesis-ch2 chunk's 7.2 MB
    were those strings); :func:`_strings_as_text` undoes it. Others are kept as they are
    (no result array is bytes)."""
    from lossympc.sim.results import _ascii_bytes

    out = {}
    for k, v in arrays.items():
        raw = _ascii_bytes(v) if v.dtype.kind == "U" else None
        out[k] = v if raw is None else raw
    return out


def _strings_as_text(arrays: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The inverse of :func:`_strings_as_bytes`: byte-string arrays back as unicode."""
    from lossympc.sim.results import _ascii_str

    return {k: _ascii_str(v) if v.dtype.kind == "S" else v for k, v in arrays.items()}


def _parquet_warm_up() -> None:
    """Import what writing and reading a chunk's summary needs (pandas, pyarrow's parquet:
    ~0.3-0.5 s). This process needs them anyway for the merge; done before the fork,
    the children inherit them instead of each importing them on its first chunk."""
    import pandas as pd

    buf = io.BytesIO()
    pd.DataFrame({"episode": [0]}).to_parquet(buf, engine="pyarrow", index=False)
    pd.read_parquet(io.BytesIO(buf.getvalue()))


def _release_free_heap() -> None:
    """Give the heap's free pages back to the kernel (glibc's ``malloc_trim(0)``) before a
    fork. Memory that is free but still mapped is shared copy-on-write with the children
    after the fork, so the first chunks of both sides, which reuse it, each pay a page copy
    per 4 kB; released, it comes back as zero-filled pages. On the 2-core test machine
    (slow page faults, ~4 us each) this took the 2-worker campaign of 10,000 thesis-ch2
    episodes from 0.615 to 0.576 s (medians of 14 runs). No-op where there is no glibc."""
    import ctypes

    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL("libc.so.6").malloc_trim(0)


class _LocalPool:
    """``workers`` worker processes of this machine for one campaign
    (:class:`concurrent.futures.ProcessPoolExecutor`), started by :meth:`start` once the
    scenario and design are built, stopped by :meth:`close`.

    Private by construction: the parent and its children talk over pipes only (no socket is
    opened, none listens), so no other process can reach them; the project's rule for
    services (loopback only, peers authenticated) has nothing to apply to.

    Forked (:data:`_START_METHOD`): the children are forked all at once, in :meth:`start`,
    from the calling thread, before the pool's own manager thread exists. The campaign calls
    it after the design and before its progress bar (tqdm starts a monitor thread) and
    before any closing thread (:func:`_close_in_background`), so no thread of lossympc holds
    a lock at the fork; a thread the caller started itself is the caller's business (the
    children touch no lock but the pool's own queues and the logging module's, which Python
    re-initializes after a fork). Native thread pools started before the fork (OpenBLAS,
    Arrow's, used by the parquet warm-up) reset themselves in a child (their at-fork
    handlers). The children are forked with SIGINT ignored (no window in
    which Ctrl-C could reach one) and ignore it for good (:func:`_child_init`)."""

    def __init__(
        self, workers: int, payload: tuple[Any, Any, Any], runner: Any = None,
        episodes: int = 0,
    ) -> None:  # fmt: skip
        self.workers = workers
        self.method = _START_METHOD
        self._payload = payload if self.method == "fork" else pickle.dumps(payload)
        self._runner = runner if self.method == "fork" else None  # inherited by the children
        #: forked: the shared memory every chunk's episode loop writes its numeric arrays into
        #: (rows = episodes 0 .. ``episodes``-1; needs the runner's layout, from its warm-up)
        self.shared: Any = None
        layout = getattr(self._runner, "layout", None)
        if self.method == "fork" and layout and episodes > 0:
            from lossympc.sim.shared_results import SharedResults

            with contextlib.suppress(OSError):  # no room to map it: the pipe, as spawned
                self.shared = SharedResults(layout, episodes)
        self._executor: Any = None
        self._processes: list[Any] = []

    @property
    def where(self) -> str:
        how = "forked" if self.method == "fork" else "spawned"
        return (f"on {self.workers + 1} workers: this process and {self.workers} {how} "
                f"worker process{'es' if self.workers > 1 else ''}")  # fmt: skip

    def start(self) -> None:
        """Start the children (forked now, in this thread; spawned ones import meanwhile)."""
        from concurrent.futures import ProcessPoolExecutor

        if self.method == "fork":
            _parquet_warm_up()  # imported once here, not once per child
            _release_free_heap()
        self._executor = ProcessPoolExecutor(
            self.workers, mp_context=multiprocessing.get_context(self.method),
            initializer=_child_init,
            initargs=(self._payload, os.getpid(), self._runner, self.shared),
        )  # fmt: skip
        with _sigint_ignored():  # the first task starts every child (fork: all of them now)
            self._executor.submit(int)
        self._processes = list(getattr(self._executor, "_processes", {}).values())

    def processes(self) -> list[Any]:
        """The children: those seen at the start and any the executor started since (a
        spawned pool starts them one by one as chunks come)."""
        now = list((getattr(self._executor, "_processes", None) or {}).values())
        return self._processes + [p for p in now if p not in self._processes]

    def submit(self, *args: Any) -> Any:
        """Submit :func:`_pool_chunk` ``(*args)``; its future."""
        return self._executor.submit(_pool_chunk, *args)

    def collect(
        self, j: int, start: int, stop: int, reply: tuple[Any, Any, Any],
        full: Mapping[str, np.ndarray],
    ) -> tuple[dict, Any]:  # fmt: skip
        """The result ``(arrays, summary)`` of chunk ``j``, episodes ``start .. stop-1``,
        from the reply of :func:`_pool_chunk`: the arrays sent (strings back as unicode)
        and, when the child used the shared memory (``full`` is its arrays), the chunk's
        rows of it; a spawned child's numeric arrays are copied into their rows of
        ``full`` (:func:`_placed`), as the merge wants them."""
        sent, summary, order = reply
        arrays = _strings_as_text(sent)
        what = f"chunk {j} from a worker"
        if order is None:
            return _placed(full, start, stop, arrays, what), summary
        # a numeric array the child sent although it has shared rows (SharedResults.put:
        # sent, not lost) is copied into them too: the merge reads full only
        stray = [k for k in sent if k in full]
        return _placed(full, start, stop, self.shared.take(start, stop, arrays, order), what,
                       stray), summary  # fmt: skip

    def close(self, error: bool = False) -> None:
        """Stop the pool and reap its children. After an ``error`` (Ctrl-C, a failed chunk)
        no further chunk starts and the running ones are ended at once (SIGTERM): their
        half-written temporaries are deleted by the campaign (:func:`_remove_temporaries`)."""
        if self._executor is None:
            return
        self._processes = self.processes()  # with those started since (spawned) or half-way
        executor, self._executor = self._executor, None
        if error:
            for p in self._processes:
                with contextlib.suppress(Exception):
                    p.terminate()
        executor.shutdown(wait=True, cancel_futures=True)
        for p in self._processes:  # reaped (their CPU time counts in RUSAGE_CHILDREN)
            with contextlib.suppress(Exception):
                p.join(10)

    @contextlib.contextmanager
    def running(self) -> Iterator[_LocalPool]:
        """:meth:`start`, then :meth:`close` on exit (``error=True`` on an exception); a
        pool that cannot start (the system refuses more processes) is a :class:`CampaignError`."""
        try:
            self.start()
        except OSError as exc:
            self.close(error=True)
            raise CampaignError(
                f"could not start {self.workers} worker process"
                f"{'es' if self.workers > 1 else ''} for --workers {self.workers + 1} "
                f"({exc}); run in this "
                "process with --workers 1"
            ) from None
        except BaseException:
            self.close(error=True)
            raise
        try:
            yield self
        except BaseException:
            self.close(error=True)
            raise
        self.close()


def _run_on_pool(
    pool: _LocalPool,
    seed: int,
    todo: Sequence[tuple[int, int, int]],
    done: dict[int, Any],
    tick: Callable[[int, int, int], None],
    chunk_dir: Path | None,
    campaign_id: str,
    run_here: Callable[[int, int, int], None],
    full: Mapping[str, np.ndarray],
) -> None:
    """Run the chunks ``todo`` on ``pool``'s children and in this process: each child has
    one chunk at a time (the next one is submitted as its result arrives, from the pool's
    thread), and this process takes the next chunk not yet submitted whenever it is free
    (``run_here(j, start, stop)``: runs, stores and records it). A child's result (arrays,
    summary rows; the child stored them in ``chunk_dir`` first, if given) goes to
    ``done[j]`` (its numeric arrays in their rows of ``full``, the campaign's arrays), then
    ``tick``, in this thread. A child that dies is a
    :class:`CampaignError` (the chunks stored so far stay: ``--resume`` continues).

    Why this process works too: with W workers on W cores, W-1 children and this process
    are busy, instead of W children and this process mostly waiting for them; and the
    chunks run here pay no fork (copy-on-write faults), no transfer and no merge of a
    child's reply. One chunk per child at a time, not a queue: a queued chunk is committed
    to its child, so at the end this process could wait for it instead of taking it."""
    import collections
    from concurrent.futures import FIRST_COMPLETED
    from concurrent.futures import wait as wait_futures
    from concurrent.futures.process import BrokenProcessPool

    where = None if chunk_dir is None else str(chunk_dir)
    queue = collections.deque(todo)
    lock = threading.Lock()
    futures: dict[Any, tuple[int, int, int]] = {}  # submitted to a child, not yet collected
    halt = threading.Event()  # no further chunk starts (an error here or in a child)
    submit_errors: list[BaseException] = []

    def feed(came: Any = None) -> None:  # this thread, then the pool's (a child's result came)
        with lock:
            if came is not None and (came.cancelled() or came.exception() is not None):
                halt.set()  # the child's error is raised by this thread when collected
            if halt.is_set() or not queue:
                return
            item = queue.popleft()
            try:
                fut = pool.submit(seed, *item, where, campaign_id)
            except BaseException as exc:  # a broken or closing pool: raised by this thread
                halt.set()
                submit_errors.append(exc)
                return
            futures[fut] = item
        fut.add_done_callback(feed)  # outside the lock: runs at once if already done

    def collect(block: bool) -> None:
        with lock:
            pending = list(futures)
        ready = [f for f in pending if f.done()]
        if not ready and block and pending:
            ready = list(wait_futures(pending, return_when=FIRST_COMPLETED).done)
        for fut in ready:
            reply = fut.result()  # a child's error, raised here; its chunk stays in futures
            with lock:
                j, start, stop = futures.pop(fut)
            done[j] = pool.collect(j, start, stop, reply, full)
            tick(j, start, stop)

    try:
        try:
            for _ in range(pool.workers):
                feed()
            while True:
                with lock:
                    item = queue.popleft() if queue and not halt.is_set() else None
                if item is None:
                    break
                run_here(*item)
                tick(*item)
                collect(block=False)
            while True:
                with lock:
                    left = bool(futures)
                if not left:
                    break
                collect(block=True)
            if submit_errors:
                raise submit_errors[0]
        except BaseException:
            halt.set()  # no further chunk is submitted
            raise
    except BrokenProcessPool:
        # the pool can notice a dead child (its pipe closed) a moment before the kernel has
        # its exit status: wait for one, briefly
        deadline = time.monotonic() + 2.0
        while not any(p.exitcode for p in pool.processes()) and time.monotonic() < deadline:
            time.sleep(0.01)
        codes = sorted({p.exitcode for p in pool.processes() if p.exitcode})
        if any(c != -signal.SIGTERM for c in codes):  # not the ones the pool ended since
            codes = [c for c in codes if c != -signal.SIGTERM]
        how = ", ".join(f"killed by signal {-c}" if c < 0 else f"exit status {c}"
                        for c in codes)  # fmt: skip
        how = f" ({how})" if how else ""
        kept = ("the chunks finished so far are kept; rerun with --resume to continue"
                if chunk_dir is not None else "rerun the campaign")  # fmt: skip
        with lock:  # the chunks the children had when the pool broke
            lost = sorted(futures.values())
        msg = f"a worker process died{how}"
        if lost:
            j, a, b = lost[0]
            msg += f" while running chunk {j} (episodes {a}..{b - 1})"
            msg += " or another" if len(lost) > 1 else ""
        raise CampaignError(f"{msg}; {kept}") from None


# --------------------------------------------------------------------------- results


@dataclass(frozen=True)
class ChunkDone:
    """Passed to ``on_chunk`` after a chunk is stored: its index, its episodes, the totals."""

    chunk: int
    start: int
    stop: int
    episodes_done: int
    episodes: int


@dataclass
class CampaignResult:
    """What :func:`run_campaign` returns.

    ``dataset``/``summary`` are the merged results (as in ``episodes.nc`` and
    ``summary.parquet``), ``risk`` the :func:`~lossympc.network.risk.campaign_risk` report,
    ``chunks_run``/``chunks_reused`` how many chunks this call computed / found done,
    ``episodes_run`` the episodes this call computed, ``seconds`` their wall-clock time
    (after the design and the pool or cluster start), ``where`` where they ran. After a
    forked local pool, ``dataset``'s numeric arrays are memory this process maps shared
    (:mod:`~lossympc.sim.shared_results`; the children have exited): a process forked from
    this one later would share them, so copy them before writing to them there.
    """

    dataset: Any
    summary: Any
    risk: dict[str, Any]
    design: Any
    seed: int
    episodes: int
    chunk: int
    chunks_run: int
    chunks_reused: int
    seconds: float
    where: str
    out_dir: Path | None
    episodes_run: int = 0
    #: where the design came from: "given" (passed in), "computed" or "cache"
    design_source: str = "given"
    #: seconds of the design (or of its cache lookup); 0 when it was given
    design_seconds: float = 0.0


@contextlib.contextmanager
def _sigint_ignored() -> Iterator[None]:
    """Ignore SIGINT while worker processes are spawned (they inherit it), main thread only."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


#: Dask settings while a local cluster runs: no HTTP routes (no /metrics, no worker pages);
#: no statistical profiler in the workers (a thread sampling the task's stack every 10 ms,
#: for a dashboard these clusters do not have).
_PRIVATE_CONFIG = {
    "distributed.scheduler.http.routes": [],
    "distributed.worker.http.routes": [],
    "distributed.worker.profile.enabled": False,
}
#: Seconds a connection to a --scheduler may take (TCP connect and handshake), and the hard
#: limit on the whole client start against a silent or hostile peer (twice it plus 5 s).
CONNECT_TIMEOUT = 15.0
SCHEMES = ("tcp://", "tls://")
_ABSENT = object()


@contextlib.contextmanager
def local_cluster(workers: int) -> Iterator[Any]:
    """A :class:`distributed.Client` on a private LocalCluster of ``workers``
    single-threaded worker processes, closed on exit.

    Private: every connection is TLS with a certificate made for this run
    (``Security.temporary()``, held in memory, required of both ends), so no other local
    process can connect to the scheduler, nannies or workers; all listen on 127.0.0.1 only;
    no dashboard and no HTTP server (distributed starts one per node: their routes are
    emptied and they are closed at once). Logs below ERROR are silenced. The workers ignore
    SIGINT: Ctrl-C interrupts the client, which shuts them down."""
    import dask
    from distributed import Client, LocalCluster
    from distributed.security import Security

    workers = _int_arg(workers, "workers", 1)
    with contextlib.ExitStack() as stack:
        stack.enter_context(dask.config.set(_PRIVATE_CONFIG))
        try:
            security = Security.temporary()
        except ImportError as exc:  # pragma: no cover - cryptography is a dependency
            raise CampaignError(f"a private local cluster needs 'cryptography' ({exc})") from None
        with _sigint_ignored():
            try:
                cluster = stack.enter_context(
                    LocalCluster(
                        n_workers=workers,
                        threads_per_worker=1,
                        processes=True,
                        host="127.0.0.1",
                        protocol="tls://",
                        security=security,
                        dashboard_address=None,
                        worker_dashboard_address=None,
                        # an explicit free port: no "Port 8787 is already in use" warning
                        scheduler_kwargs={"dashboard": False, "dashboard_address": "127.0.0.1:0"},
                        silence_logs=logging.ERROR,
                    )
                )
            except (RuntimeError, OSError, TimeoutError) as exc:
                raise CampaignError(
                    f"could not start a local Dask cluster of {workers} workers ({exc}); "
                    "from a Python script, call the campaign under "
                    "'if __name__ == \"__main__\":' (worker processes re-import the main "
                    "module), or run in this process with workers=1"
                ) from None
        server = getattr(cluster.scheduler, "http_server", None)
        if server is not None:

            async def stop_http() -> None:
                server.stop()

            cluster.sync(stop_http)
        # not dask's default scheduler: every call here names this client, so nothing else
        # in the process (xarray's writers, a user's dask code) is routed to the cluster, and
        # the client can be closed from another thread (_close_in_background)
        client = stack.enter_context(Client(cluster, security=security, set_as_default=False))
        from lossympc.sim._dask_plugins import IgnoreSigint, NoHttp

        client.register_plugin(IgnoreSigint())  # restarted workers too
        client.register_plugin(NoHttp())
        yield client


def scheduler_security(scheduler: str, tls: Mapping[str, str] | None) -> Any:
    """The :class:`distributed.security.Security` for ``--scheduler`` (None for ``tcp://``).

    ``tls://`` needs ``tls["ca"]`` (the cluster's CA certificate) and ``tls["cert"]`` (this
    client's certificate; ``tls["key"]`` its key if not in the same file). Any other scheme
    is refused (:class:`CampaignError`, one line)."""
    from distributed.security import Security

    if not isinstance(scheduler, str) or not scheduler.startswith(SCHEMES):
        scheme = str(scheduler).partition("://")[0] if "://" in str(scheduler) else ""
        what = f"scheme {scheme}://" if scheme else "no scheme"
        raise CampaignError(
            f"--scheduler {str(scheduler)[:200]}: {what} is not supported; give tcp://HOST:PORT "
            "or tls://HOST:PORT (with --tls-ca and --tls-cert)"
        )
    tls = {k: v for k, v in (tls or {}).items() if v}
    if scheduler.startswith("tcp://"):
        if tls:
            raise CampaignError(
                f"--scheduler {scheduler}: --tls-* options need a tls:// address"
            )
        return None
    missing = [f"--tls-{k}" for k in ("ca", "cert") if k not in tls]
    if missing:
        raise CampaignError(
            f"--scheduler {scheduler}: a tls:// scheduler needs {' and '.join(missing)} (the "
            "cluster's CA certificate and this client's certificate, PEM files)"
        )
    for k, path in tls.items():
        read_regular_file(path, 1 << 20, f"--tls-{k}")
    return Security(
        tls_ca_file=tls["ca"], tls_client_cert=tls["cert"], tls_client_key=tls.get("key"),
        require_encryption=True,
    )


@contextlib.contextmanager
def _connect(scheduler: str, tls: Mapping[str, str] | None = None) -> Iterator[Any]:
    import dask
    from distributed import Client

    security = scheduler_security(scheduler, tls)
    timeout = CONNECT_TIMEOUT
    box: dict[str, Any] = {}

    def start() -> None:
        try:
            with dask.config.set({"distributed.comm.timeouts.connect": f"{timeout}s",
                                  "distributed.comm.timeouts.tcp": f"{timeout}s"}):  # fmt: skip
                box["client"] = Client(scheduler, timeout=f"{timeout}s", security=security,
                                       set_as_default=False)
        except BaseException as exc:  # handed to the caller's thread
            box["error"] = exc

    # a Client that fails to start leaves dask's global "scheduler" set to dask.distributed
    # (later xarray writes would then ask for a client): restore it on failure
    saved = {k: dask.config.config.get(k, _ABSENT) for k in ("scheduler", "shuffle")}
    thread = threading.Thread(target=start, name="lossympc-connect", daemon=True)
    thread.start()
    thread.join(2 * timeout + 5)
    exc = box.get("error")
    if thread.is_alive() or exc is not None or "client" not in box:
        for k, v in saved.items():
            if v is _ABSENT:
                dask.config.config.pop(k, None)
            else:
                dask.config.config[k] = v
        if thread.is_alive():
            why = f"no answer within {2 * timeout + 5:g} s"
        elif isinstance(exc, MemoryError):
            why = "the peer sent an oversized message"
        else:
            why = _one_line_exc(exc)
        raise CampaignError(
            f"--scheduler {scheduler}: cannot connect ({why}); start a scheduler there "
            "(dask scheduler), check --tls-* for a tls:// one, or leave --scheduler out to use "
            "a local cluster"
        ) from None
    with box["client"] as client:
        yield client


def _one_line_exc(exc: BaseException | None) -> str:
    text = str(exc).strip() if exc is not None else ""
    text = text or type(exc).__name__
    return "; ".join(line.strip() for line in text.splitlines() if line.strip())[:300]


def _cpus() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def _plan(workers: int | None, scheduler: str | None, client: Any, episodes: int) -> str:
    if client is not None:
        return "client"
    if scheduler is not None:
        return "scheduler"
    if workers is None:
        return "local" if episodes >= LARGE_CAMPAIGN and _cpus() >= 2 else "inprocess"
    return "inprocess" if workers == 1 else "local"


def _verified_chunk(
    folder: Path, j: int, start: int, stop: int, campaign_id: str
) -> tuple[bytes, bytes] | str:
    """The chunk's ``.npz`` and ``.parquet`` bytes if its record (``.json``) names this
    campaign and these episodes and both files match their checksums; else why not."""
    record_path = _chunk_path(folder, j, ".json")
    npz, pq = _chunk_path(folder, j, ".npz"), _chunk_path(folder, j, ".parquet")
    if not os.path.lexists(record_path):
        present = [p.name for p in (npz, pq) if os.path.lexists(p)]
        return f"has no checksum record (only {', '.join(present)}: interrupted while stored)"
    try:
        record = json.loads(read_regular_file(record_path, _MAX_RECORD, "chunk record"))
    except (OSError, ValueError, LossyMPCError):
        return "has an unreadable checksum record"
    if not isinstance(record, dict) or record.get("format") != _CHUNK_FORMAT:
        return "has an unreadable checksum record"
    if record.get("campaign_id") != campaign_id:
        return f"belongs to another campaign ({record.get('campaign_id')!r})"
    if (record.get("chunk"), record.get("start"), record.get("stop")) != (j, start, stop):
        return "records other episodes"
    data = []
    for path, key in ((npz, "npz_sha256"), (pq, "parquet_sha256")):
        try:
            blob = read_regular_file(path, 1 << 40, "chunk file")
        except LossyMPCError:
            return f"lacks {path.name}"
        if _sha256(blob) != record.get(key):
            return f"fails its checksum ({path.name} is truncated or altered)"
        data.append(blob)
    return data[0], data[1]


def _parse_chunk(npz: bytes, pq: bytes) -> tuple[dict, Any]:
    """The arrays and summary rows of a chunk's verified file bytes; byte-string arrays (the
    ASCII string arrays :func:`_store_chunk` writes as bytes) come back as unicode."""
    import pandas as pd

    with np.load(io.BytesIO(npz), allow_pickle=False) as z:
        arrays = _strings_as_text({k: z[k] for k in z.files})
    return arrays, pd.read_parquet(io.BytesIO(pq))


def _load_chunk(
    folder: Path, j: int, start: int, stop: int, campaign_id: str
) -> tuple[dict, Any]:
    """A chunk stored by an earlier run, read and verified (merged from verified bytes
    only)."""
    got = _verified_chunk(folder, j, start, stop, campaign_id)
    name = _chunk_path(folder, j, ".npz")
    if isinstance(got, str):
        raise CampaignError(
            f"{name}: chunk {j} {got} (changed during the run?); rerun with --resume, which "
            "runs it again"
        )
    try:
        arrays, summary = _parse_chunk(*got)
    except (OSError, ValueError, KeyError) as exc:
        raise CampaignError(f"{name}: unreadable chunk ({exc}); rerun with --resume") from None
    for got_ep in (arrays.get("episode"), summary["episode"].to_numpy()):
        if not np.array_equal(got_ep, np.arange(start, stop)):
            raise CampaignError(
                f"{name}: holds episodes other than {start}..{stop - 1}; rerun with --resume"
            )
    return arrays, summary


def _store_chunk(
    folder: Path, j: int, start: int, stop: int, result: tuple[Any, Any], campaign_id: str
) -> dict[str, Any]:
    """Write the chunk's two files, then its record (campaign id, checksums): the record
    written last marks the chunk as done. Returns the record. String arrays that are ASCII
    (``u_source``, ``status``) are stored as bytes (``S{n}``; :func:`_parse_chunk` turns
    them back into unicode): 3 of a thesis-ch2 chunk's 7.2 MB were those strings."""
    arrays, summary = result
    stored = _strings_as_bytes(arrays)  # (already bytes from a pool child: kept)
    buf = io.BytesIO()
    np.savez(buf, **stored)
    npz = buf.getbuffer()  # no copy: hashed and written from the buffer
    buf = io.BytesIO()
    summary.to_parquet(buf, engine="pyarrow", index=False)
    pq = buf.getbuffer()
    # not fsynced: a file that did not reach the disk before a crash fails its checksum on
    # --resume and its chunk runs again (fsync cost ~10 ms per 7 MB file)
    write_bytes_atomic(_chunk_path(folder, j, ".npz"), npz, sync=False)
    write_bytes_atomic(_chunk_path(folder, j, ".parquet"), pq, sync=False)
    record = {
        "format": _CHUNK_FORMAT, "campaign_id": campaign_id, "chunk": j, "start": start,
        "stop": stop, "npz_sha256": _sha256(npz), "parquet_sha256": _sha256(pq),
    }  # fmt: skip
    write_json_atomic(_chunk_path(folder, j, ".json"), record, sync=False)
    return record


def _merge(
    parts: Sequence[tuple[Mapping[str, np.ndarray], Any]],
    episodes: int,
    scenario: Any,
    design: Any,
    seed: int,
    full: Mapping[str, np.ndarray] | None = None,
) -> tuple[Any, Any]:
    """The ``episodes.nc`` dataset (built by ``dataset_from_arrays``, exactly as a sequential
    run builds it) and the summary, after checking they hold episodes 0..N-1 once each.
    ``full``: the campaign's numeric arrays, every part's rows already in them (written
    there by the episode loop, or copied in by :func:`_placed` when the part arrived as
    arrays of its own); the other arrays (strings), and all without ``full``, are stacked."""
    import pandas as pd

    from lossympc.sim.results import dataset_from_arrays

    full = full or {}
    arrays = {k: full[k] if k in full else np.concatenate([p[0][k] for p in parts])
              for k in parts[0][0]}  # fmt: skip
    summary = pd.concat([p[1] for p in parts], ignore_index=True)
    expected = np.arange(episodes)
    for got in (arrays["episode"], summary["episode"].to_numpy()):
        if not np.array_equal(got, expected):
            missing = np.setdiff1d(expected, got)
            raise CampaignError(
                f"merged results hold {got.size} episodes ({np.unique(got).size} distinct), "
                f"expected 0..{episodes - 1} each once (missing e.g. {missing[:3].tolist()}); "
                "rerun with --resume"
            )
    return dataset_from_arrays(arrays, scenario, design, seed), summary


def _placed(
    full: Mapping[str, np.ndarray], start: int, stop: int, arrays: Mapping[str, np.ndarray],
    what: str, names: Iterable[str] | None = None,
) -> dict[str, np.ndarray]:  # fmt: skip
    """A chunk that arrived as arrays of its own (read back by ``--resume``, sent by a
    spawned child) joins those written in place: its numeric arrays copied into rows
    ``start .. stop-1`` of ``full`` (the campaign's arrays; none: kept as they are) and
    replaced by those rows (``names``: only those of ``full``'s arrays; default all). An
    array missing or of another dtype or shape is a :class:`CampaignError` naming ``what``
    (the chunk)."""
    got = dict(arrays)
    for k in full if names is None else names:
        rows, a = full[k][start:stop], arrays.get(k)
        if a is None or a.dtype != rows.dtype or a.shape != rows.shape:
            have = "none" if a is None else f"{a.dtype} {a.shape}"
            raise CampaignError(
                f"{what}: its {k!r} is {have}, not {rows.dtype} {rows.shape} as this "
                "campaign records it (stored by another version of lossympc?); use another "
                "--out"
            )
        rows[...] = a
        got[k] = rows
    return got


def _check_manifest(
    manifest: dict[str, Any], raw: dict[str, Any], seed: int, episodes: int, chunk: int
) -> None:
    diffs = []
    for key, value in (("seed", seed), ("episodes", episodes), ("chunk", chunk)):
        if manifest.get(key) != value:
            diffs.append(f"{key} {manifest.get(key)} (now {value})")
    if manifest.get("scenario") != raw:
        diffs.append(f"the scenario ({_scenario_diff(manifest.get('scenario'), raw)})")
    if diffs:
        raise CampaignError(
            f"--resume: this campaign was started with different settings: "
            f"{'; '.join(diffs)}; rerun with the original scenario, --set, --seed, "
            "--episodes and --chunk, or use another --out"
        )


def check_inputs(recorded: Any, now: Mapping[str, dict[str, str]], what: str = "campaign") -> None:
    """Raise :class:`CampaignError` naming the first input file whose checksum differs from
    the one ``recorded`` in a manifest (or that was added or removed)."""
    if not isinstance(recorded, dict):
        raise CampaignError(f"--resume: the {what}'s manifest records no input checksums")
    for role in sorted(set(recorded) | set(now)):
        old, new = recorded.get(role), now.get(role)
        if old is None or new is None:
            path = (new or old or {}).get("path", role)
            raise CampaignError(
                f"--resume: input file {path} ({role}) was {'added' if old is None else 'removed'}"
                f" since the {what} started; rerun with the original inputs or use another --out"
            )
        if not isinstance(old, dict) or old.get("sha256") != new["sha256"]:
            raise CampaignError(
                f"--resume: input file {new['path']} ({role}) changed since the {what} started "
                f"(sha256 {str(old.get('sha256') if isinstance(old, dict) else old)[:12]}... "
                f"now {new['sha256'][:12]}...); restore it, or start a new {what} in another "
                "--out"
            )


def _has_chunk_files(chunk_dir: Path) -> bool:
    return chunk_dir.is_dir() and any(_CHUNK_FILE.fullmatch(f.name) for f in chunk_dir.iterdir())


def run_campaign(
    problem: Problem,
    design: Any = None,
    out_dir: str | os.PathLike | None = None,
    episodes: int | None = None,
    seed: int | None = None,
    *,
    chunk: int | None = None,
    workers: int | None = None,
    scheduler: str | None = None,
    client: Any = None,
    resume: bool = False,
    checkpoint: bool = True,
    progress: bool | None = None,
    on_chunk: Callable[[ChunkDone], None] | None = None,
    controller_factory: Callable[[Any, Any], Any] | None = None,
    check_x0: bool = True,
    force: bool = False,
    log: Callable[[str], None] | None = None,
    tls: Mapping[str, str] | None = None,
    design_cache: bool = False,
) -> CampaignResult:
    """Run (or finish) a campaign of ``episodes`` episodes; see the module docstring.

    ``design`` defaults to ``problem.design()``, run after the manifest is written.
    ``episodes`` (default 1), ``seed`` (default ``simulation.seed``, else 0) and ``chunk``
    (default :func:`default_chunk`) default, with ``resume``, to the manifest's.
    ``checkpoint=False`` keeps chunks in memory and writes only the merged files (when
    ``out_dir`` is given); it cannot be resumed. ``progress``: a tqdm bar on stderr (None:
    only when stderr is a terminal). ``on_chunk`` is called in this process after each chunk
    is stored. With ``check_x0`` an infeasible first OCP raises
    :class:`~lossympc.sim.linear.SimulationError` before any episode runs. ``force``
    accepts an ``out_dir`` that is a symbolic link to a folder. ``log(text)`` receives notes
    (a damaged chunk run again, a stale lock taken over; default: the ``lossympc.campaign``
    logger). ``tls``: ``{"ca": ..., "cert": ..., "key": ...}`` file paths for a
    ``tls://`` ``scheduler``. ``design_cache``: take the design from the design cache
    (:mod:`lossympc.control.design_cache`) when it holds this scenario's, else design and
    store it (the ``simulate`` command's default; ``--no-cache`` turns it off).

    Parameters
    ----------
    problem : Problem
        The scenario as :func:`load_problem` returns it.
    design : Design, optional
        A design to reuse.
    out_dir : path, optional
        The campaign folder (locked for the run; ``None``: results in memory only).
    episodes, seed, chunk : int, optional
        Number of episodes, base seed, episodes per chunk.
    workers : int, optional
        Workers on this machine: this process and ``workers - 1`` processes of a local pool
        forked from it (1: in this process alone).
    scheduler : str, optional
        ``tcp://`` or ``tls://`` address of a running Dask scheduler.
    client : distributed.Client, optional
        A client to use instead.
    resume : bool
        Finish the campaign in ``out_dir`` (refused without a valid manifest).
    checkpoint, progress, on_chunk, controller_factory, check_x0, force, log, tls
        See above.
    design_cache : bool
        Reuse / store the design in the design cache (default False).

    Returns
    -------
    CampaignResult
        Episodes, chunks run and the merged summary.

    Raises
    ------
    CampaignError
        On a locked or foreign folder, a bad manifest, an unreachable scheduler or bad input.
    """
    if log is None:
        log = logging.getLogger("lossympc.campaign").warning
    folder = None if out_dir is None else Path(out_dir)
    if folder is None and checkpoint:
        raise CampaignError("a checkpointed campaign needs out_dir (--out DIR)")
    if workers is not None:
        workers = _int_arg(workers, "--workers", 1)
    if sum(x is not None for x in (workers, scheduler, client)) > 1:
        raise CampaignError("give at most one of --workers, --scheduler (or a client)")
    for value, name, minimum in ((episodes, "--episodes", 1), (seed, "--seed", 0),
                                 (chunk, "--chunk", 1)):  # fmt: skip
        if value is not None:
            _int_arg(value, name, minimum)
    if resume and not checkpoint:
        raise CampaignError("--resume needs a checkpointed campaign")
    kwargs = dict(
        chunk=chunk, workers=workers, scheduler=scheduler, client=client, resume=resume,
        checkpoint=checkpoint, progress=progress, on_chunk=on_chunk,
        controller_factory=controller_factory, check_x0=check_x0, log=log, tls=tls,
        design_cache=design_cache,
    )
    if folder is None:
        return _run_campaign(problem, design, None, episodes, seed, **kwargs)
    check_output_dir(folder, "--out", follow_symlink=force)
    if force and folder.is_symlink():  # --force: write into the folder the link points to
        folder = Path(os.path.realpath(folder))
    if resume and not folder.is_dir():
        raise CampaignError(
            f"--resume: {folder} does not exist, so there is no campaign to resume; run "
            "without --resume to start one"
        )
    from lossympc.sim.results import EPISODES_FILE, SUMMARY_FILE

    for name in (MANIFEST_FILE, EPISODES_FILE, SUMMARY_FILE, RISK_FILE):
        check_output_file(folder / name, "--out: file")
    if os.path.lexists(folder / CHUNKS_DIR):
        ensure_dir(folder / CHUNKS_DIR, "--out: folder")  # a real folder, not a link
    created = make_dirs(folder, "--out", follow_symlink=force)  # --out and absent parents
    ensure_dir(folder, "--out")
    try:
        with folder_lock(folder, LOCK_FILE, "campaign") as lock:
            if lock.stale_pid is not None:
                log(f"{folder}: took over the lock of PID {lock.stale_pid}, which has exited")
            return _run_campaign(problem, design, folder, episodes, seed, **kwargs)
    finally:
        remove_created(created)  # a refused campaign leaves no empty folder behind


def _run_campaign(
    problem: Problem,
    design: Any,
    folder: Path | None,
    episodes: int | None,
    seed: int | None,
    *,
    chunk: int | None,
    workers: int | None,
    scheduler: str | None,
    client: Any,
    resume: bool,
    checkpoint: bool,
    progress: bool | None,
    on_chunk: Callable[[ChunkDone], None] | None,
    controller_factory: Callable[[Any, Any], Any] | None,
    check_x0: bool,
    log: Callable[[str], None],
    tls: Mapping[str, str] | None,
    design_cache: bool,
) -> CampaignResult:
    """:func:`run_campaign` once the folder (if any) is locked."""
    from lossympc.sim.linear import EpisodeRunner, check_initial_feasibility
    from lossympc.sim.results import EPISODES_FILE, SUMMARY_FILE

    manifest = read_manifest(folder) if folder is not None else None
    chunk_dir = None if folder is None else folder / CHUNKS_DIR
    if resume:
        assert folder is not None
        if manifest is None:
            raise CampaignError(
                f"--resume: {folder} holds no campaign manifest ({MANIFEST_FILE}), so there is "
                "nothing to resume; nothing was deleted. Run without --resume in another --out "
                "(or move the folder's files away) to start a campaign"
            )
        if manifest.get("version") != _VERSION or not isinstance(
            manifest.get("campaign_id"), str
        ):
            raise CampaignError(
                f"--resume: {folder / MANIFEST_FILE} was written by another lossympc version "
                f"(format version {manifest.get('version')}, this one writes {_VERSION}) and "
                "its chunks cannot be verified; finish it with that version or use another --out"
            )
    elif manifest is not None and not manifest.get("complete"):
        raise CampaignError(
            f"--out {folder} holds an unfinished campaign ({MANIFEST_FILE}); add --resume to "
            "finish it, or use another --out"
        )
    elif manifest is None and chunk_dir is not None and _has_chunk_files(chunk_dir):
        raise CampaignError(
            f"--out {folder}: {CHUNKS_DIR}/ holds chunk files but there is no {MANIFEST_FILE} "
            "(deleted?), so they cannot be verified; nothing was deleted: move them away or "
            "use another --out"
        )
    if resume and manifest is not None:
        episodes = manifest["episodes"] if episodes is None else episodes
        seed = manifest["seed"] if seed is None else seed
        chunk = manifest["chunk"] if chunk is None else chunk
    episodes = _int_arg(1 if episodes is None else episodes, "--episodes", 1)
    if seed is None:
        seed = problem.scenario.seed or 0
    seed = _int_arg(seed, "--seed", 0)
    if chunk is None:
        plan = _plan(workers, scheduler, client, episodes)
        local = (workers if workers is not None else _cpus()) if plan == "local" else None
        chunk = default_chunk(episodes, plan == "inprocess", local)
    chunk = _int_arg(chunk, "--chunk", 1)
    raw = _normal(problem.raw)
    inputs = input_hashes(problem.inputs) if checkpoint else {}
    if resume and manifest is not None:
        _check_manifest(manifest, raw, seed, episodes, chunk)
        check_inputs(manifest.get("inputs"), inputs)
        if manifest.get("complete"):
            assert folder is not None
            return _finished(problem, design, folder, manifest)

    scenario = problem.scenario
    n_chunks = math.ceil(episodes / chunk)
    ranges = [(j, j * chunk, min((j + 1) * chunk, episodes)) for j in range(n_chunks)]
    done: dict[int, tuple[Any, Any] | None] = {}
    fresh = checkpoint and not resume
    if checkpoint:
        assert folder is not None and chunk_dir is not None
        if fresh:  # a new campaign: no stale chunks or results; the manifest before any work
            _clear_chunks(chunk_dir)
            for name in (EPISODES_FILE, SUMMARY_FILE, RISK_FILE):
                (folder / name).unlink(missing_ok=True)
            manifest = {
                "format": _FORMAT,
                "version": _VERSION,
                "campaign_id": uuid.uuid4().hex,
                "lossympc": __version__,
                "created": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
                "pid": os.getpid(),
                "scenario_name": str(scenario.name),
                "source": str(scenario.source),
                "scenario": raw,
                "inputs": inputs,
                "seed": seed,
                "episodes": episodes,
                "chunk": chunk,
                "chunks": n_chunks,
                "gains": None,
                "design_bounds": _normal(problem.bounds),
                "stream_rule": "np.random.SeedSequence([seed, episode]).spawn(4)",
                "complete": False,
            }
            write_json_atomic(folder / MANIFEST_FILE, manifest)
        else:
            assert manifest is not None
            done, notes = _scan_chunks(chunk_dir, ranges, manifest["campaign_id"])
            for note in notes:
                log(note)
    assert manifest is not None or not checkpoint
    campaign_id = manifest["campaign_id"] if manifest is not None and checkpoint else ""
    reused = len(done)
    todo = [r for r in ranges if r[0] not in done]
    plan = _plan(workers, scheduler, client, episodes) if todo else "inprocess"

    with contextlib.ExitStack() as stack:
        if checkpoint and plan == "local":  # runs once the cluster is closed (LIFO)
            stack.callback(_remove_temporaries, chunk_dir)
        # a cluster starts (and its workers import) while the design runs here; a local
        # pool is forked once the design is built (its children inherit it)
        if plan == "local":
            dask_client, where = None, ""
        else:
            dask_client, where = _open(stack, plan, workers, scheduler, client, tls)
        try:
            design_source, design_seconds = "given", 0.0
            if design is None and design_cache:
                got = problem.cached_design(True, log)
                design, design_seconds = got.design, got.seconds
                design_source = "cache" if got.hit else "computed"
            elif design is None:
                t_design = time.perf_counter()
                design = problem.design()
                design_source, design_seconds = "computed", time.perf_counter() - t_design
            if check_x0:
                check_initial_feasibility(EpisodeRunner(scenario, design, controller_factory))
            # built here: a scenario and design that do not fit (SimulationError) leave no
            # unfinished campaign either, with check_x0 off too
            run_chunk = (_ChunkRunner(scenario, design, controller_factory)
                         if dask_client is None and todo else None)  # fmt: skip
        except (LossyMPCError, ValueError, np.linalg.LinAlgError):
            if fresh and folder is not None:  # nothing ran: leave no unfinished campaign
                (folder / MANIFEST_FILE).unlink(missing_ok=True)
                with contextlib.suppress(OSError):
                    chunk_dir.rmdir()  # type: ignore[union-attr]
            raise
        gains = _normal({"K": design.K, "L": design.L})
        if checkpoint:
            assert folder is not None and chunk_dir is not None and manifest is not None
            if manifest.get("gains") is None:
                manifest = {**manifest, "gains": gains, "scheme": str(design.scheme)}
                write_json_atomic(folder / MANIFEST_FILE, manifest)
            elif manifest["gains"] != gains:
                raise CampaignError(
                    f"--resume: the design's gains {gains} differ from the campaign's "
                    f"{manifest.get('gains')} (was lossympc changed?); use another --out"
                )
            ensure_dir(chunk_dir, "chunk folder")

        def store(j: int, start: int, stop: int, result: tuple[Any, Any]) -> None:
            if checkpoint:
                assert chunk_dir is not None
                _store_chunk(chunk_dir, j, start, stop, result, campaign_id)
            done[j] = result  # merged from memory: the arrays just written, not re-read

        if run_chunk is not None:
            run_chunk.warm_up(seed)
        pool = None
        if plan == "local":  # forked before the progress bar: no thread of ours at the fork
            size = min(workers if workers is not None else _cpus(), len(todo))
            if size > 1:  # this process is one of the workers
                pool = _LocalPool(size - 1, (scenario, design, controller_factory), run_chunk,
                                  episodes)  # fmt: skip
                stack.enter_context(pool.running())
                where = pool.where
            else:
                where = "in this process"
        # the numeric arrays of the whole result, written in place by the chunks run here
        # and in forked children: the merge copies nothing (and the chunks' arrays are not
        # held twice); a resumed chunk read from disk is copied in at the merge
        full: dict[str, np.ndarray] = {}
        if run_chunk is not None:
            if pool is not None and pool.shared is not None:
                full = pool.shared.arrays
            else:
                from lossympc.sim.shared_results import result_arrays

                full = result_arrays(run_chunk.layout, episodes)
        bar = _progress(progress, episodes, sum(b - a for i, a, b in ranges if i in done))
        t0 = time.perf_counter()
        try:
            if pool is not None:
                # the children store their chunks themselves (the checkpoint) and return
                # the arrays: merged from memory, as in this process; the files are read
                # and verified only by a later --resume
                def tick(j: int, start: int, stop: int) -> None:
                    _tick(bar, on_chunk, j, start, stop, done, ranges, episodes)

                def run_here(j: int, start: int, stop: int) -> None:
                    assert run_chunk is not None
                    store(j, start, stop, run_chunk(seed, start, stop, full))

                _run_on_pool(pool, seed, todo, done, tick, chunk_dir if checkpoint else None,
                             campaign_id, run_here, full)  # fmt: skip
                pool.close()  # the children exit (and are reaped) before the merge
            elif dask_client is None:
                for j, start, stop in todo:  # (run_chunk is built when todo is not empty)
                    assert run_chunk is not None
                    store(j, start, stop, run_chunk(seed, start, stop, full))
                    _tick(bar, on_chunk, j, start, stop, done, ranges, episodes)
            else:
                blob = pickle.dumps((scenario, design, controller_factory))
                _run_on_dask(
                    dask_client, blob, seed, todo, store, bar, on_chunk, done, ranges, episodes
                )
        finally:
            if bar is not None:
                bar.close()
        seconds = time.perf_counter() - t0
        # every chunk is in: the cluster (its workers' exit, ~0.3-0.8 s of waiting) closes
        # in the background while the results are merged and written here
        closing = stack.pop_all()
    join_close = _close_in_background(closing) if dask_client is not None else closing.close
    try:
        result = _finish(problem, design, folder, chunk_dir, manifest, checkpoint, campaign_id,
                         ranges, done, episodes, seed, chunk, seconds, full)  # fmt: skip
    except BaseException:
        with contextlib.suppress(Exception):  # the first error is the one to report
            join_close()
        raise
    join_close()
    ds, summary, risk = result
    return CampaignResult(
        ds, summary, risk, design, seed, episodes, chunk, len(todo), reused, seconds, where,
        folder, sum(b - a for _, a, b in todo), design_source, design_seconds,
    )


def _close_in_background(stack: contextlib.ExitStack) -> Callable[[], None]:
    """Close ``stack`` (a cluster or a connection) in a thread; the returned function waits
    for it and raises what closing raised."""
    box: dict[str, BaseException] = {}

    def close() -> None:
        try:
            stack.close()
        except BaseException as exc:  # handed to the caller's thread
            box["error"] = exc

    thread = threading.Thread(target=close, name="lossympc-cluster-close", daemon=True)
    thread.start()

    def join() -> None:
        thread.join()
        if "error" in box:
            raise box.pop("error")

    return join


def _finish(
    problem: Problem,
    design: Any,
    folder: Path | None,
    chunk_dir: Path | None,
    manifest: dict[str, Any] | None,
    checkpoint: bool,
    campaign_id: str,
    ranges: Sequence[tuple[int, int, int]],
    done: Mapping[int, tuple[Any, Any] | None],
    episodes: int,
    seed: int,
    chunk: int,
    seconds: float,
    full: Mapping[str, np.ndarray] | None = None,
) -> tuple[Any, Any, dict[str, Any]]:
    """Merge the chunks (into ``full``, see :func:`_merge`), write the results and complete
    the manifest; ``(ds, summary, risk)``."""
    from lossympc.sim.results import write_results

    scenario = problem.scenario
    # chunks of an earlier run (value None) are read from disk and verified again; the
    # chunks computed now are in memory
    def part(j: int, a: int, b: int) -> tuple[Any, Any]:
        got = done[j]
        if got is not None:  # computed now: in place in full already, or full is empty
            return got
        assert chunk_dir is not None
        arrays, summary = _load_chunk(chunk_dir, j, a, b, campaign_id)
        return _placed(full or {}, a, b, arrays, str(_chunk_path(chunk_dir, j, ".npz"))), summary

    parts = [part(j, a, b) for j, a, b in ranges]
    ds, summary = _merge(parts, episodes, scenario, design, seed, full)
    ds.attrs.update(
        run_seconds=seconds,
        campaign_chunk=chunk,
        sensor_design_bounds=_bounds_attr(problem.bounds.get("sensor")),
        actuator_design_bounds=_bounds_attr(problem.bounds.get("actuator")),
    )
    if campaign_id:
        ds.attrs["campaign_id"] = campaign_id
    risk = campaign_risk(ds, summary, problem.bounds)
    if folder is not None:
        write_results(folder, ds, summary)
        if problem.probabilistic:
            write_json_atomic(folder / RISK_FILE, risk)
        else:
            (folder / RISK_FILE).unlink(missing_ok=True)
    if not checkpoint and folder is not None:  # a finished campaign's manifest is stale now
        (folder / MANIFEST_FILE).unlink(missing_ok=True)
    if checkpoint:
        assert folder is not None and manifest is not None and chunk_dir is not None
        manifest = {**manifest, "complete": True}
        write_json_atomic(folder / MANIFEST_FILE, manifest)
        _clear_chunks(chunk_dir)
    return ds, summary, risk


def _scan_chunks(
    chunk_dir: Path, ranges: Sequence[tuple[int, int, int]], campaign_id: str
) -> tuple[dict[int, tuple[Any, Any] | None], list[str]]:
    """The chunks already done and verified (value None: on disk), and a note for each chunk
    found damaged, incomplete or foreign (its files are deleted: it runs again)."""
    done: dict[int, tuple[Any, Any] | None] = {}
    notes: list[str] = []
    if not chunk_dir.is_dir():
        return done, notes
    ensure_dir(chunk_dir, "chunk folder")
    _remove_temporaries(chunk_dir)
    for j, start, stop in ranges:
        files = [_chunk_path(chunk_dir, j, s) for s in (".npz", ".parquet", ".json")]
        if not any(os.path.lexists(f) for f in files):
            continue
        got = _verified_chunk(chunk_dir, j, start, stop, campaign_id)
        if isinstance(got, str):
            notes.append(f"chunk {j} (episodes {start}..{stop - 1}) {got}; running it again")
            for f in files:
                f.unlink(missing_ok=True)
        else:
            done[j] = None
    return done, notes


def _warm_up() -> None:
    """Import what a chunk needs (run on every worker while the client designs)."""
    import lossympc.control.controllers  # noqa: F401
    import lossympc.sim.linear  # noqa: F401
    import lossympc.sim.results  # noqa: F401


def _open(
    stack: contextlib.ExitStack,
    plan: str,
    workers: int | None,
    scheduler: str | None,
    client: Any,
    tls: Mapping[str, str] | None = None,
) -> tuple[Any, str]:
    """``(client or None, where)`` for ``plan``; clusters/connections close with ``stack``;
    ``tls``: certificate files for a ``tls://`` scheduler (see :func:`connect`)."""
    if plan == "inprocess":
        return None, "in this process"
    if plan == "client":
        c, where = client, "on the given Dask client"
    elif plan == "scheduler":
        assert scheduler is not None
        c = stack.enter_context(_connect(scheduler, tls))
        where = f"on the Dask scheduler {scheduler}"
    else:
        w = workers if workers is not None else _cpus()
        c, where = stack.enter_context(local_cluster(w)), f"on a LocalCluster of {w} workers"
    from distributed import fire_and_forget

    for addr in c.scheduler_info().get("workers", {}):
        fire_and_forget(c.submit(_warm_up, workers=[addr], pure=False, priority=10))
    return c, where


def _finished(problem: Problem, design: Any, folder: Path, manifest: dict) -> CampaignResult:
    from lossympc.sim.results import load_results

    ds, summary = load_results(folder)
    _clear_chunks(folder / CHUNKS_DIR)
    risk = campaign_risk(ds, summary, problem.bounds)
    return CampaignResult(
        ds, summary, risk, design, manifest["seed"], manifest["episodes"], manifest["chunk"],
        0, manifest["chunks"], 0.0, "(already complete: nothing ran)", folder,
    )


def _progress(progress: bool | None, total: int, initial: int) -> Any:
    """A tqdm bar, or None when there is none to show (``progress`` False, or None and
    stderr is not a terminal: tqdm is then not even imported, ~0.06 s)."""
    if progress is False or (progress is None and not _isatty(sys.stderr)):
        return None
    from tqdm.auto import tqdm

    disable = None if progress is None else not progress
    return tqdm(
        total=total,
        initial=initial,
        unit="episode",
        desc="episodes",
        file=sys.stderr,
        disable=disable,
        dynamic_ncols=True,
        smoothing=0.1,
    )


def _isatty(stream: Any) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):  # no isatty, or closed
        return False


def _tick(
    bar: Any,
    on_chunk: Callable[[ChunkDone], None] | None,
    j: int,
    start: int,
    stop: int,
    done: dict,
    ranges: Sequence[tuple[int, int, int]],
    episodes: int,
) -> None:
    if bar is not None:
        bar.update(stop - start)
    if on_chunk is not None:
        n_done = sum(b - a for i, a, b in ranges if i in done)
        on_chunk(ChunkDone(j, start, stop, n_done, episodes))


def _run_on_dask(
    client: Any,
    blob: bytes,
    seed: int,
    todo: Sequence[tuple[int, int, int]],
    store: Callable[[int, int, int, tuple[Any, Any]], None],
    bar: Any,
    on_chunk: Callable[[ChunkDone], None] | None,
    done: dict,
    ranges: Sequence[tuple[int, int, int]],
    episodes: int,
) -> None:
    """Run the chunks ``todo`` on ``client`` (its workers maybe on other machines: they
    return the arrays, and each result goes to ``store`` here)."""
    from distributed import as_completed
    from distributed.scheduler import KilledWorker

    token = uuid.uuid4().hex[:12]
    # the payload travels to each worker once (a worker that joins later fetches it from a
    # peer); every task names it, and the worker builds its runner once (_worker_runner)
    payload = client.scatter(blob, broadcast=True, hash=False)
    futures = {}
    for j, start, stop in todo:
        key = f"lossympc-chunk-{j:06d}-{token}"
        fut = client.submit(_run_chunk, token, payload, seed, start, stop, key=key, pure=False)
        futures[fut] = (j, start, stop)
    try:
        for fut in as_completed(list(futures), loop=client.loop):
            j, start, stop = futures[fut]
            try:
                result = fut.result()
            except KilledWorker as exc:
                raise CampaignError(
                    f"chunk {j} (episodes {start}..{stop - 1}): its workers died too often "
                    f"({exc}); finished chunks are saved, rerun with --resume"
                ) from None
            store(j, start, stop, result)
            fut.release()
            _tick(bar, on_chunk, j, start, stop, done, ranges, episodes)
    finally:
        for fut in futures:
            fut.cancel()
        payload.release()
