"""Monte Carlo campaigns: many episodes, in chunks, in-process or on Dask, resumable.

A campaign runs episodes ``0 .. N-1`` of one scenario and design with base seed ``s``.
Episode ``i`` depends only on ``(s, i)`` (:func:`~lossympc.sim.linear.episode_rngs`), so
the results are the same whatever runs them, in whatever order, with however many workers.

Execution. Episodes are grouped into chunks of ``C`` consecutive episodes (chunk ``j``
holds ``j*C .. min((j+1)*C, N) - 1``), one task per chunk. Where they run:

- ``client``: an existing :class:`distributed.Client` (the sweep shares one);
- ``scheduler="tcp://HOST:PORT"``: an existing Dask cluster;
- ``workers=W >= 2``: a :class:`distributed.LocalCluster` of ``W`` single-threaded worker
  processes bound to 127.0.0.1, no dashboard, closed on exit (context managers);
- ``workers=1``: in this process, without Dask (no cluster start-up, no pickling; the
  results are identical since each episode depends only on ``(seed, i)``);
- neither: in this process below :data:`LARGE_CAMPAIGN` episodes or on a one-core machine,
  else a LocalCluster with one worker per core.

The scenario and the design are built once, in the client, pickled once and shipped with
every task (about 13 kB for thesis-ch2); each task unpickles them and builds its
:class:`~lossympc.sim.linear.EpisodeRunner` (about 15 ms, against ~1 s of episodes per
chunk). Rebuilding the design on each worker instead would cost the gain search (10 s for
thesis-ch2) or, with K/L fixed, still about 1.6 s per worker. A worker returns its chunk's
dataset and summary rows; the client writes them. A worker that dies is replaced by its
nanny and the scheduler reruns its task elsewhere (``distributed.scheduler.allowed-failures``
times, default 3).

Files (``out_dir`` with ``checkpoint=True``):

- ``campaign.json``: the manifest (scenario dict, seed, N, C, the design's K and L), written
  before any chunk; ``complete`` becomes true once the merged files are written;
- ``chunks/chunk-000123.npz`` and ``chunks/chunk-000123.parquet``: each chunk's recorded
  arrays (those of :meth:`~lossympc.sim.linear.EpisodeRunner.run`, stacked, plus
  ``episode``) and summary rows, each written to a temporary file, flushed to disk and
  renamed; the parquet file is written last and marks the chunk as done. (NumPy's ``.npz``
  rather than NetCDF: writing or reading one small NetCDF file through h5netcdf costs
  0.3-1 s, more than the chunk's episodes; the merged ``episodes.nc`` is built from the
  arrays by :func:`~lossympc.sim.results.episodes_dataset`, exactly as a sequential run
  builds it);
- at the end ``episodes.nc`` and ``summary.parquet`` (:func:`~lossympc.sim.results.write_results`,
  atomic), ``risk.json`` when a channel is probabilistic
  (:func:`~lossympc.network.risk.campaign_risk`); then ``chunks/`` is removed.

Resume (``resume=True``) after Ctrl-C, a killed client or killed workers: the manifest must
match (same scenario dict, seed, N, C; else :class:`CampaignError` says what differs); a
chunk counts as done only if both its files exist and its summary holds exactly its
episodes, anything else (half-written temporaries, a lone ``.nc``) is deleted and rerun. So
every episode is run and stored exactly once in the merged files, which are checked to hold
episodes ``0 .. N-1``, each once, before they are written. Without ``resume`` a folder with
an unfinished campaign is refused (nothing is deleted by accident); a finished one is
replaced.
"""

from __future__ import annotations

import contextlib
import copy
import dataclasses
import datetime as _dt
import json
import logging
import math
import os
import pickle
import re
import signal
import sys
import threading
import time
import uuid
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from distributed.diagnostics.plugin import WorkerPlugin

from lossympc import __version__
from lossympc._atomic_io import atomic_path, write_json_atomic
from lossympc.errors import LossyMPCError
from lossympc.network.risk import CHANNELS, campaign_risk, is_probabilistic

__all__ = [
    "CHUNKS_DIR",
    "LARGE_CAMPAIGN",
    "MANIFEST_FILE",
    "RISK_FILE",
    "CampaignError",
    "CampaignResult",
    "ChunkDone",
    "Problem",
    "default_chunk",
    "load_problem",
    "local_cluster",
    "read_manifest",
    "run_campaign",
]

MANIFEST_FILE = "campaign.json"
RISK_FILE = "risk.json"
CHUNKS_DIR = "chunks"
#: From this many episodes ``simulate`` runs a checkpointed campaign on all cores by default.
LARGE_CAMPAIGN = 1000
_MAX_DEFAULT_CHUNK = 250
_FORMAT = "lossympc-campaign"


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
    campaign's identity, stored in its manifest) and ``bounds`` the design ``(tau, T)`` of
    each channel (``None`` where the channel has none).
    """

    scenario: Any
    design_scenario: Any
    raw: dict[str, Any]
    bounds: dict[str, tuple[int, int] | None]

    @classmethod
    def from_scenario(
        cls, scenario: Any, design_bounds: Mapping[str, tuple[int, int]] | None = None
    ) -> Problem:
        """Wrap a loaded :class:`~lossympc.scenarios.Scenario`; ``design_bounds`` are explicit
        ``(tau, T)`` by channel name that replace the channels' own ``tau``/``T``."""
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
        return cls(scenario, scenario, raw, bounds)

    @property
    def probabilistic(self) -> bool:
        """Whether a channel is ``bernoulli`` or ``gilbert-elliott``."""
        return any(is_probabilistic(getattr(self.scenario, name)) for name in CHANNELS)

    def design(self) -> Any:
        """Run the offline design (raises DesignError / NoInvariantSetError if none exists)."""
        from lossympc.control.design import design_from_scenario

        return design_from_scenario(self.design_scenario)


def load_problem(name_or_path: str | os.PathLike, overrides: Sequence[str] = ()) -> Problem:
    """Load a scenario (built-in name or TOML path, ``--set`` overrides) as a :class:`Problem`.

    Channel tables (design bounds of probabilistic ones included, e.g.
    ``{model = "bernoulli", p = 0.2, tau = 1, T = 3}``) are checked and trace files read here,
    before any design.
    """
    from lossympc.scenarios import load_scenario_data, parse_scenario

    data, source, base_dir = load_scenario_data(name_or_path, overrides)
    kind = data.pop("kind", "linear")
    if kind != "linear":
        raise CampaignError(
            f"{source}: kind = {kind!r}: campaigns and sweeps run linear scenarios "
            "(kind = \"linear\" or no kind) only"
        )
    return Problem.from_scenario(parse_scenario(data, source=source, base_dir=base_dir))


# --------------------------------------------------------------------------- helpers


def default_chunk(episodes: int) -> int:
    """Episodes per chunk when none is given: about 40 chunks, at most 250 episodes each
    (a chunk of thesis-ch2 is then at most about a second of one core)."""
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
    if not path.is_file():
        return None
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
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


_CHUNK_FILE = re.compile(r"chunk-\d{6}\.(npz|parquet)")
_CHUNK_TMP = re.compile(r"\.chunk-\d{6}\.(npz|parquet)\..*\.tmp")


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


def _chunk_path(folder: Path, j: int, suffix: str) -> Path:
    return folder / f"chunk-{j:06d}{suffix}"


def _bounds_attr(b: tuple[int, int] | None) -> str:
    return json.dumps(None if b is None else [int(b[0]), int(b[1])])


# --------------------------------------------------------------------------- the task


def _run_chunk(
    payload: bytes | tuple[Any, Any, Any], seed: int, start: int, stop: int
) -> tuple[dict[str, np.ndarray], Any]:
    """Episodes ``start .. stop-1`` (runs on a worker): the recorded arrays stacked over
    the chunk's episodes (plus ``episode``), and the chunk's summary rows."""
    from lossympc.sim.linear import EpisodeRunner
    from lossympc.sim.results import episodes_dataset, summarize

    scenario, design, factory = pickle.loads(payload) if isinstance(payload, bytes) else payload
    runner = EpisodeRunner(scenario, design, factory)
    runs = [runner.run(seed, i) for i in range(start, stop)]
    arrays = {k: np.stack([r[k] for r in runs]) for k in runs[0] if k not in ("seed", "episode")}
    arrays["episode"] = np.array([r["episode"] for r in runs], dtype=np.int64)
    return arrays, summarize(episodes_dataset(runs, scenario, design, seed))


def _unstack(arrays: Mapping[str, np.ndarray], seed: int) -> list[dict[str, Any]]:
    """The episode dicts of :meth:`EpisodeRunner.run` back from stacked arrays."""
    names = [k for k in arrays if k != "episode"]
    return [
        {"seed": seed, "episode": int(ep), **{k: arrays[k][e] for k in names}}
        for e, ep in enumerate(arrays["episode"])
    ]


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
    (after the cluster start and the design), ``where`` where they ran.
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


class _IgnoreSigint(WorkerPlugin):
    """Worker plugin: the worker processes ignore SIGINT, so that Ctrl-C (sent to the whole
    process group by a terminal) reaches only the client, which closes the cluster."""

    name = "lossympc-ignore-sigint"

    def setup(self, worker: Any) -> None:
        if threading.current_thread() is threading.main_thread():
            signal.signal(signal.SIGINT, signal.SIG_IGN)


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


@contextlib.contextmanager
def local_cluster(workers: int) -> Iterator[Any]:
    """A :class:`distributed.Client` on a LocalCluster of ``workers`` single-threaded worker
    processes on 127.0.0.1 (no dashboard; logs below ERROR silenced); closed on exit.
    The workers ignore SIGINT: Ctrl-C interrupts the client, which shuts them down."""
    from distributed import Client, LocalCluster

    workers = _int_arg(workers, "workers", 1)
    with contextlib.ExitStack() as stack:
        with _sigint_ignored():
            try:
                cluster = stack.enter_context(
                    LocalCluster(
                        n_workers=workers,
                        threads_per_worker=1,
                        processes=True,
                        host="127.0.0.1",
                        dashboard_address=None,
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
        client = stack.enter_context(Client(cluster))
        client.register_plugin(_IgnoreSigint())  # restarted workers too
        yield client


@contextlib.contextmanager
def _connect(scheduler: str) -> Iterator[Any]:
    from distributed import Client

    try:
        client = Client(scheduler, timeout="15s")
    except (OSError, TimeoutError, ValueError) as exc:
        raise CampaignError(
            f"--scheduler {scheduler}: cannot connect ({exc}); start a scheduler there "
            "(dask scheduler) or leave --scheduler out to use a local cluster"
        ) from None
    with client:
        yield client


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


def _load_chunk(folder: Path, j: int, start: int, stop: int) -> tuple[dict, Any]:
    import pandas as pd

    npz = _chunk_path(folder, j, ".npz")
    try:
        with np.load(npz, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
        summary = pd.read_parquet(_chunk_path(folder, j, ".parquet"))
    except (OSError, ValueError, KeyError) as exc:
        raise CampaignError(
            f"{npz}: unreadable chunk ({exc}); delete it and its .parquet file and rerun with "
            "--resume"
        ) from None
    if not np.array_equal(arrays.get("episode"), np.arange(start, stop)):
        raise CampaignError(
            f"{npz}: holds episodes other than {start}..{stop - 1}; delete it and its .parquet "
            "file and rerun with --resume"
        )
    return arrays, summary


def _chunk_done(folder: Path, j: int, start: int, stop: int) -> bool:
    import pandas as pd

    npz, pq = _chunk_path(folder, j, ".npz"), _chunk_path(folder, j, ".parquet")
    if not (npz.is_file() and pq.is_file()):
        return False
    try:
        episodes = pd.read_parquet(pq, columns=["episode"])["episode"].to_numpy()
    except (OSError, ValueError):
        return False
    return bool(np.array_equal(episodes, np.arange(start, stop)))


def _merge(
    parts: Sequence[tuple[Mapping[str, np.ndarray], Any]],
    episodes: int,
    scenario: Any,
    design: Any,
    seed: int,
) -> tuple[Any, Any]:
    """The ``episodes.nc`` dataset (built by ``episodes_dataset``, exactly as a sequential
    run builds it) and the summary, after checking they hold episodes 0..N-1 once each."""
    import pandas as pd

    from lossympc.sim.results import episodes_dataset

    arrays = {k: np.concatenate([p[0][k] for p in parts]) for k in parts[0][0]}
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
    return episodes_dataset(_unstack(arrays, seed), scenario, design, seed), summary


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
) -> CampaignResult:
    """Run (or finish) a campaign of ``episodes`` episodes; see the module docstring.

    ``design`` defaults to ``problem.design()``, run after the manifest checks.
    ``episodes`` (default 1), ``seed`` (default ``simulation.seed``, else 0) and ``chunk``
    (default :func:`default_chunk`) default, with ``resume``, to the manifest's.
    ``checkpoint=False`` keeps chunks in memory and writes only the merged files (when
    ``out_dir`` is given); it cannot be resumed. ``progress``: a tqdm bar on stderr (None:
    only when stderr is a terminal). ``on_chunk`` is called in this process after each chunk
    is stored. With ``check_x0`` an infeasible first OCP raises
    :class:`~lossympc.sim.linear.SimulationError` before any episode runs.
    """
    from lossympc.sim.linear import EpisodeRunner, check_initial_feasibility
    from lossympc.sim.results import EPISODES_FILE, SUMMARY_FILE, write_results

    folder = None if out_dir is None else Path(out_dir)
    if folder is None and checkpoint:
        raise CampaignError("a checkpointed campaign needs out_dir (--out DIR)")
    if folder is not None:
        if folder.exists() and not folder.is_dir():
            raise CampaignError(f"--out {folder}: is a file; give a folder for the results")
        if not folder.parent.is_dir():
            raise CampaignError(
                f"--out {folder}: folder '{folder.parent}' does not exist; create it first"
            )
    if workers is not None:
        workers = _int_arg(workers, "--workers", 1)
    if sum(x is not None for x in (workers, scheduler, client)) > 1:
        raise CampaignError("give at most one of --workers, --scheduler (or a client)")
    manifest = read_manifest(folder) if folder is not None else None
    if manifest is not None and not manifest.get("complete") and not resume:
        raise CampaignError(
            f"--out {folder} holds an unfinished campaign ({MANIFEST_FILE}); add --resume to "
            "finish it, or use another --out"
        )
    if resume and manifest is not None:
        episodes = manifest["episodes"] if episodes is None else episodes
        seed = manifest["seed"] if seed is None else seed
        chunk = manifest["chunk"] if chunk is None else chunk
    episodes = _int_arg(1 if episodes is None else episodes, "--episodes", 1)
    if seed is None:
        seed = problem.scenario.seed or 0
    seed = _int_arg(seed, "--seed", 0)
    chunk = _int_arg(default_chunk(episodes) if chunk is None else chunk, "--chunk", 1)
    raw = _normal(problem.raw)
    if resume and manifest is not None:
        _check_manifest(manifest, raw, seed, episodes, chunk)
        if not checkpoint:
            raise CampaignError("--resume needs a checkpointed campaign")
        if manifest.get("complete"):
            assert folder is not None
            return _finished(problem, design, folder, manifest)

    scenario = problem.scenario
    n_chunks = math.ceil(episodes / chunk)
    ranges = [(j, j * chunk, min((j + 1) * chunk, episodes)) for j in range(n_chunks)]
    chunk_dir = None if folder is None else folder / CHUNKS_DIR
    resuming = resume and manifest is not None
    done: dict[int, tuple[Any, Any] | None] = {}
    if checkpoint and resuming:
        assert chunk_dir is not None
        done = _scan_chunks(chunk_dir, ranges)
    reused = len(done)
    todo = [r for r in ranges if r[0] not in done]
    plan = _plan(workers, scheduler, client, episodes) if todo else "inprocess"

    with contextlib.ExitStack() as stack:
        # the cluster starts (and its workers import) while the design runs here
        dask_client, where = _open(stack, plan, workers, scheduler, client)
        if design is None:
            design = problem.design()
        gains = _normal({"K": design.K, "L": design.L})
        if resuming and manifest is not None and manifest.get("gains") != gains:
            raise CampaignError(
                f"--resume: the design's gains {gains} differ from the campaign's "
                f"{manifest.get('gains')} (was lossympc changed?); use another --out"
            )
        if check_x0:
            check_initial_feasibility(EpisodeRunner(scenario, design, controller_factory))
        if checkpoint:
            assert folder is not None and chunk_dir is not None
            folder.mkdir(exist_ok=True)
            if not resuming:  # a fresh campaign: no stale chunks or results
                _clear_chunks(chunk_dir)
                for name in (EPISODES_FILE, SUMMARY_FILE, RISK_FILE):
                    (folder / name).unlink(missing_ok=True)
                manifest = {
                    "format": _FORMAT,
                    "version": 1,
                    "lossympc": __version__,
                    "created": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
                    "scenario_name": str(scenario.name),
                    "source": str(scenario.source),
                    "scenario": raw,
                    "seed": seed,
                    "episodes": episodes,
                    "chunk": chunk,
                    "chunks": n_chunks,
                    "scheme": str(design.scheme),
                    "gains": gains,
                    "design_bounds": _normal(problem.bounds),
                    "stream_rule": "np.random.SeedSequence([seed, episode]).spawn(4)",
                    "complete": False,
                }
                write_json_atomic(folder / MANIFEST_FILE, manifest)
            chunk_dir.mkdir(exist_ok=True)

        def store(j: int, start: int, stop: int, result: tuple[Any, Any]) -> None:
            if checkpoint:
                assert chunk_dir is not None
                arrays, sm_c = result
                with atomic_path(_chunk_path(chunk_dir, j, ".npz")) as tmp, tmp.open("wb") as fh:
                    np.savez(fh, **arrays)
                with atomic_path(_chunk_path(chunk_dir, j, ".parquet")) as tmp:
                    sm_c.to_parquet(tmp, engine="pyarrow", index=False)
                done[j] = None
            else:
                done[j] = result

        bar = _progress(progress, episodes, sum(b - a for i, a, b in ranges if i in done))
        t0 = time.perf_counter()
        try:
            if dask_client is None:
                payload = (scenario, design, controller_factory)
                for j, start, stop in todo:
                    store(j, start, stop, _run_chunk(payload, seed, start, stop))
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

    if checkpoint:
        assert chunk_dir is not None
        parts = [_load_chunk(chunk_dir, j, a, b) for j, a, b in ranges]
    else:
        parts = [done[j] for j, _, _ in ranges]  # type: ignore[misc]
    ds, summary = _merge(parts, episodes, scenario, design, seed)
    ds.attrs.update(
        run_seconds=seconds,
        campaign_chunk=chunk,
        sensor_design_bounds=_bounds_attr(problem.bounds.get("sensor")),
        actuator_design_bounds=_bounds_attr(problem.bounds.get("actuator")),
    )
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
    return CampaignResult(
        ds, summary, risk, design, seed, episodes, chunk, len(todo), reused, seconds, where,
        folder, sum(b - a for _, a, b in todo),
    )


def _scan_chunks(
    chunk_dir: Path, ranges: Sequence[tuple[int, int, int]]
) -> dict[int, tuple[Any, Any] | None]:
    """The chunks already done (value None: on disk); deletes temporaries and half chunks."""
    done: dict[int, tuple[Any, Any] | None] = {}
    if not chunk_dir.is_dir():
        return done
    for stray in chunk_dir.iterdir():
        if _CHUNK_TMP.fullmatch(stray.name):
            stray.unlink(missing_ok=True)
    for j, start, stop in ranges:
        if _chunk_done(chunk_dir, j, start, stop):
            done[j] = None
        else:
            for suffix in (".npz", ".parquet"):
                _chunk_path(chunk_dir, j, suffix).unlink(missing_ok=True)
    return done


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
) -> tuple[Any, str]:
    """``(client or None, where)`` for ``plan``; clusters/connections close with ``stack``."""
    if plan == "inprocess":
        return None, "in this process"
    if plan == "client":
        c, where = client, "on the given Dask client"
    elif plan == "scheduler":
        assert scheduler is not None
        c, where = stack.enter_context(_connect(scheduler)), f"on the Dask scheduler {scheduler}"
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
    from distributed import as_completed
    from distributed.scheduler import KilledWorker

    token = uuid.uuid4().hex[:12]
    futures = {}
    for j, start, stop in todo:
        fut = client.submit(
            _run_chunk, blob, seed, start, stop, key=f"lossympc-chunk-{j:06d}-{token}",
            pure=False,
        )
        futures[fut] = (j, start, stop)
    try:
        for fut in as_completed(list(futures)):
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
