"""Command-line interface: ``lossympc COMMAND ...``.

Each command is a pair of functions: ``_add_<name>(subparsers)`` registers its parser (and
sets ``func``), ``_cmd_<name>(args) -> int`` runs it. To add a command, write both and list
the registrar in :data:`_COMMANDS`. Heavy modules are imported inside the ``_cmd_`` functions
so that ``lossympc scenarios`` and ``--help`` stay fast.

Errors a user can cause (:class:`~lossympc.errors.LossyMPCError`, ``ValueError``,
``OSError``) are printed as one line ``lossympc: error: <message>`` on stderr with exit
status 2; argparse usage errors also exit with 2.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from lossympc import __version__
from lossympc._atomic_io import (  # noqa: F401 (public here)
    atomic_path,
    file_kind,
    folders_to_create,
    make_dirs,
    remove_created,
    write_text_atomic,
)
from lossympc._atomic_io import check_output_dir as check_output_dir
from lossympc._atomic_io import check_output_file as check_output_file
from lossympc._atomic_io import write_json_atomic as _write_json_atomic
from lossympc.errors import LossyMPCError

PROG = "lossympc"
EXIT_USAGE = 2


# --------------------------------------------------------------------------- helpers


def _note(text: str) -> None:
    """A note for the user (not an error) as one line on stderr."""
    print(f"{PROG}: note: {text}", file=sys.stderr)


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip() or type(exc).__name__
    return "; ".join(line.strip() for line in text.splitlines() if line.strip())


def _check_output_path(path: Path, option: str, force: bool = False) -> None:
    """Fail early (before long computations) when ``path`` cannot be written: it must be
    absent or a regular file (a symbolic link only with ``--force``, which replaces the link
    itself), in a folder that exists or can be created (:func:`_make_parents`, after the
    work; see :func:`~lossympc._atomic_io.folders_to_create`)."""
    if path.is_dir() and not path.is_symlink():
        raise LossyMPCError(f"{option} {path}: is a folder; give a file name, e.g. {path}/out.json")
    check_output_file(path, option, replace_symlink=force)
    parent = path.parent
    if os.path.lexists(parent) and not parent.is_dir():
        raise LossyMPCError(f"{option} {path}: '{parent}' is {file_kind(os.lstat(parent).st_mode)}"
                            ", not a folder; pick another path")  # fmt: skip
    folders_to_create(parent, option, follow_symlink=force, shown=path)


def _make_parents(paths: Sequence[tuple[Path, str]], force: bool = False) -> list[Path]:
    """Create the absent parent folders of the output files ``(path, option)`` (checked
    by :func:`_check_output_path` before the work); return those created, outermost first."""
    created: list[Path] = []
    try:
        for path, option in paths:
            created += make_dirs(path.parent, option, follow_symlink=force)
    except BaseException:
        remove_created(created)
        raise
    return created


def _say_created(folders: Sequence[Path]) -> None:
    """Tell the user which folders an output needed and got created (``mkdir -p``)."""
    folders = [f for f in folders if f.is_dir()]
    if folders:
        print("created folder" + ("s " if len(folders) > 1 else " ")
              + ", ".join(f"{f}{os.sep}" for f in folders))  # fmt: skip


def _written_with_parents(paths: Sequence[tuple[Path, str]], write: Callable[[], None],
                          force: bool = False) -> list[Path]:  # fmt: skip
    """Create the outputs' absent parent folders, then ``write()``; when it fails remove the
    folders created (nothing is left behind). Return the folders created."""
    created = _make_parents(paths, force)
    try:
        write()
    except BaseException:
        remove_created(created)
        raise
    return created


def _check_plot_format(path: Path, option: str = "--plot") -> None:
    """The plot's file name must end in a format matplotlib writes (checked before work)."""
    from matplotlib.backend_bases import FigureCanvasBase

    formats = FigureCanvasBase.get_supported_filetypes()
    if path.suffix.lstrip(".").lower() not in formats:
        raise LossyMPCError(
            f"{option} {path}: unknown image format {path.suffix or '(no suffix)'!r}; end the "
            f"name in one of {', '.join('.' + f for f in sorted(formats))}"
        )


def _add_force(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--force",
        action="store_true",
        help="accept an --out that is a symbolic link (a file link is replaced by the result, "
        "a folder link is written into), and absent parent folders to create inside a folder "
        "reached by a link; device nodes, FIFOs and sockets are always refused",
    )


def write_json_atomic(path: str | os.PathLike, obj: Any, force: bool = False) -> None:
    """Serialize ``obj`` as strict JSON (no NaN/inf) and write it atomically (``force``:
    replace a symbolic link at ``path`` rather than refuse)."""
    try:
        _write_json_atomic(path, obj, replace_symlink=force)
    except ValueError as exc:  # NaN or inf
        raise LossyMPCError(f"cannot write {os.fspath(path)}: {exc} (NaN or inf)") from None


def _save_atomic(path: Path, save: Callable[[Path], Any], force: bool = False) -> None:
    """Call ``save(tmp)`` on a temporary path with the same suffix, then move it to ``path``."""
    with atomic_path(path, suffix=path.suffix, replace_symlink=force) as tmp:
        save(tmp)


def _add_scenario_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", metavar="SCENARIO", help="built-in name or path to a TOML file")
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a scenario key, value in TOML syntax (e.g. design.N=12); repeatable",
    )


def _load(args: argparse.Namespace) -> Any:
    from lossympc.scenarios import load_scenario

    return load_scenario(args.scenario, args.overrides)


# --------------------------------------------------------------------------- commands


def _add_scenarios(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("scenarios", help="list the built-in scenarios (--schema: the keys)")
    p.add_argument(
        "--schema",
        action="store_true",
        help="print the scenario schema reference (Markdown, docs/scenario-schema.md)",
    )
    p.set_defaults(func=_cmd_scenarios)


def _cmd_scenarios(args: argparse.Namespace) -> int:
    if args.schema:
        from lossympc.scenarios.schema_doc import render_markdown

        sys.stdout.write(render_markdown())
        return 0
    from lossympc.scenarios import list_scenarios

    rows = list_scenarios()
    width = max((len(name) for name, _ in rows), default=0)
    for name, desc in rows:
        print(f"{name:<{width}}  {desc}".rstrip())
    return 0


def _add_sets(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "sets", help="offline design: gains, invariant and tightened sets, written as JSON"
    )
    _add_scenario_args(p)
    p.add_argument("--out", type=Path, metavar="FILE.json",
                   help="sets JSON file (required for linear scenarios; optional for quadrotor "
                   "scenarios, whose outer-loop design is printed either way)")  # fmt: skip
    p.add_argument("--plot", type=Path, metavar="FILE.png", help="also plot the sets")
    _add_force(p)
    p.set_defaults(func=_cmd_sets)


def _import_design() -> Callable[[Any], Any]:
    try:
        from lossympc.control.design import design_from_scenario
    except ModuleNotFoundError as exc:
        if exc.name not in ("lossympc.control.design", "lossympc.control"):
            raise
        raise LossyMPCError(
            "the 'sets' command needs lossympc.control.design, which this installation lacks; "
            "reinstall lossympc"
        ) from None
    return design_from_scenario


def _cmd_sets(args: argparse.Namespace) -> int:
    if args.out is not None:
        _check_output_path(args.out, "--out", args.force)
    if args.plot is not None:
        _check_output_path(args.plot, "--plot", args.force)
        _check_plot_format(args.plot)
    quadrotor = _is_quadrotor_source(args)
    if args.out is None and not quadrotor:
        raise LossyMPCError("sets: the argument --out FILE.json is required for a linear "
                            "scenario (the sets JSON file to write)")  # fmt: skip
    scenario = _load(args)
    if quadrotor:
        design = _quadrotor_design(scenario)
    else:
        design = _import_design()(scenario)
    if args.out is None and args.plot is None:
        print(design.summary())
        return 0
    outputs = [(p, o) for p, o in ((args.out, "--out"), (args.plot, "--plot")) if p is not None]

    def write() -> None:
        if args.out is not None:
            write_json_atomic(args.out, design.to_json_dict(), args.force)
        if args.plot is not None:
            _save_atomic(args.plot, design.plot, args.force)

    created = _written_with_parents(outputs, write, args.force)
    print(design.summary())
    _say_created(created)
    print("wrote " + " and ".join(str(p) for p, _ in outputs))
    return 0


def _quadrotor_design(scenario: Any) -> Any:
    """``sets`` on a quadrotor scenario: the outer loop's design
    (:func:`lossympc.control.quadrotor_design.tube_design`) on the nonlinear plant."""
    if scenario.plant != "nonlinear":
        raise LossyMPCError(
            f"sets: {scenario.name} flies plant.model = {scenario.plant!r}, whose outer loop "
            "is built for the vehicle when it flies; use plant.model = \"nonlinear\""
        )
    from lossympc.control.quadrotor_design import tube_design

    return tube_design(scenario)


def _add_dask_args(p: argparse.ArgumentParser, what: str) -> None:
    where = p.add_mutually_exclusive_group()
    where.add_argument(
        "--workers",
        type=int,
        default=None,
        metavar="W",
        help=f"run {what} on W workers: this process and W-1 worker processes forked "
        "from it (pipes and shared memory only, no socket); W=1 runs in this process; "
        "default: one per core from 1000 episodes on, else in this process",
    )
    where.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help="run on an existing Dask cluster: tcp://HOST:PORT, or tls://HOST:PORT with "
        "--tls-ca and --tls-cert (other schemes are refused)",
    )
    for name, what in (("ca", "the cluster's CA certificate (PEM)"),
                       ("cert", "this client's certificate (PEM)"),
                       ("key", "this client's private key (PEM), if not in --tls-cert")):
        p.add_argument(f"--tls-{name}", dest=f"tls_{name}", default=None, metavar="FILE",
                       help=f"for a tls:// --scheduler: {what}")  # fmt: skip
    p.add_argument(
        "--chunk",
        type=int,
        default=None,
        metavar="C",
        help="episodes per task and per checkpoint file (default: N/40, at most 250, on a "
        "cluster; N/(4W), at most 1024, with --workers W >= 2; N/10, at most 1000, with "
        "--workers 1)",
    )
    p.add_argument(
        "--resume",
        action="store_true",
        help="finish an interrupted run in --out DIR without redoing finished chunks",
    )
    _add_force(p)


def _add_simulate(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "simulate",
        help="closed-loop Monte Carlo episodes, written to DIR/episodes.nc and summary.parquet",
        description="Closed-loop Monte Carlo episodes. Small runs go in this process and write "
        "only the results; with --workers, --scheduler, --chunk, --resume or from 1000 "
        "episodes on, the run is a campaign: checkpointed in chunks (DIR/campaign.json, "
        "DIR/chunks/), resumable with --resume, results identical whatever runs them.",
    )
    _add_scenario_args(p)
    p.add_argument("--out", required=True, type=Path, metavar="DIR", help="results folder")
    p.add_argument(
        "--episodes",
        type=int,
        default=None,
        metavar="N",
        help="number of episodes (default 1; with --resume the campaign's)",
    )
    p.add_argument(
        "--seed",
        type=int,
        default=None,
        metavar="S",
        help="base seed (default: simulation.seed, else 0); episode i of seed S is the same "
        "run whatever N is",
    )
    p.add_argument(
        "--no-cache",
        dest="no_cache",
        action="store_true",
        help="design afresh and leave the design cache alone (default: reuse the design of "
        "the same scenario from the cache, $LOSSYMPC_CACHE_DIR or the user cache folder; "
        "safe to delete)",
    )
    _add_dask_args(p, "the episodes")
    p.set_defaults(func=_cmd_simulate)


def _check_run_args(args: argparse.Namespace) -> None:
    """The checks ``simulate`` and ``sweep`` share: --out, --episodes, --seed, Dask flags.
    Sets ``args.new_parents``: the absent parent folders of --out, created with it."""
    _check_out_dir(args.out, args.force)
    args.new_parents = folders_to_create(args.out.parent, "--out", follow_symlink=args.force)
    if args.force and args.out.is_symlink():  # write into the folder the link points to
        args.out = Path(os.path.realpath(args.out))
    if args.episodes is not None and args.episodes < 1:
        raise LossyMPCError(f"--episodes must be >= 1; got {args.episodes}")
    from lossympc.limits import check, limits_of

    if args.episodes is not None:  # before anything is built for them (issue 12)
        check(limits_of(args.scenario, args.overrides), "episodes", "--episodes", args.episodes)
    if args.seed is not None and args.seed < 0:
        raise LossyMPCError(f"--seed must be >= 0; got {args.seed}")
    if args.workers is not None and args.workers < 1:
        raise LossyMPCError(f"--workers must be >= 1; got {args.workers}")
    if args.chunk is not None and args.chunk < 1:
        raise LossyMPCError(f"--chunk must be >= 1; got {args.chunk}")
    tls = _tls(args)
    if args.scheduler is not None:
        from lossympc.sim.campaign import scheduler_security

        scheduler_security(args.scheduler, tls)  # the scheme and the certificate files
    elif tls:
        raise LossyMPCError("--tls-ca/--tls-cert/--tls-key need a tls:// --scheduler")


def _tls(args: argparse.Namespace) -> dict[str, str]:
    return {k: getattr(args, f"tls_{k}") for k in ("ca", "cert", "key")
            if getattr(args, f"tls_{k}", None)}  # fmt: skip


def _check_out_dir(out: Path, force: bool = False) -> None:
    """``--out`` must be absent or a real folder (a link to one with ``--force``), and the
    results it would hold regular files."""
    from lossympc.sim.results import EPISODES_FILE, SUMMARY_FILE

    check_output_dir(out, "--out", follow_symlink=force)
    if out.is_dir():
        for name in (EPISODES_FILE, SUMMARY_FILE, "campaign.json", "risk.json", "sweep.json",
                     "sweep.parquet"):  # fmt: skip
            check_output_file(out / name, "--out: file")


def _is_quadrotor_source(args: argparse.Namespace) -> bool:
    """Whether the scenario (after ``--set``) is ``kind = "quadrotor"``."""
    from lossympc.scenarios import load_scenario_data
    from lossympc.scenarios.quadrotor import is_quadrotor

    return is_quadrotor(load_scenario_data(args.scenario, args.overrides)[0])


def _simulate_quadrotor(args: argparse.Namespace) -> int:
    """``simulate`` on a quadrotor scenario: ``--episodes N`` flights, flight i with the wind
    realization of :func:`~lossympc.sim.quadrotor_scenario.flight_seed` ``(S, i)``; one row
    per flight in summary.parquet, the flights along ``episode`` in episodes.nc."""
    from lossympc.sim.quadrotor_scenario import run_quadrotor_flights
    from lossympc.sim.results import write_results

    for flag in ("workers", "scheduler", "chunk"):
        if getattr(args, flag) is not None:
            raise LossyMPCError(
                f"--{flag}: quadrotor scenarios run in this process (one flight is seconds); "
                f"leave --{flag} out"
            )
    if args.resume:
        raise LossyMPCError("--resume: quadrotor runs are not checkpointed; leave --resume out")
    from lossympc.sim.campaign import MANIFEST_FILE, read_manifest

    manifest = read_manifest(args.out) if args.out.is_dir() else None
    if manifest is not None and not manifest.get("complete"):
        raise LossyMPCError(
            f"--out {args.out} holds an unfinished linear campaign ({MANIFEST_FILE}); finish "
            "it with --resume or pick another --out"
        )
    scenario = _load(args)
    episodes = args.episodes or 1
    seed = args.seed if args.seed is not None else int(scenario.seed)
    ds, summary = run_quadrotor_flights(scenario, episodes, seed)
    make_dirs(args.out, "--out", follow_symlink=args.force)  # --out and its parents, checked
    write_results(args.out, ds, summary)
    infeasible = int((~ds["feasible"].values.astype(bool)).sum())
    wall = float(summary["wall_time"].sum())
    print(
        f"{scenario.name}: quadrotor, scheme {scenario.scheme}, plant {scenario.plant}, "
        f"ratio {scenario.ratio}, {episodes} flight(s) x {scenario.duration:g} s, seed {seed}, "
        f"{wall:.2f} s wall"
    )
    print(f"infeasible outer solves: {infeasible}")
    _say_created(args.new_parents)
    print(f"wrote {args.out / 'episodes.nc'} and {args.out / 'summary.parquet'}")
    return 0


def _tube_line(tube: dict[str, int], name: str) -> str:
    """The CLI's line on the tube check: only steps on a buffered plan test Theorem 3 (on a
    step that starts a new plan the OCP imposes the deviation's membership itself)."""
    dev = "x - xbar" if name == "Z" else "xhat - xbar"
    n, bad = tube["buffered steps"], tube["outside the tube"]
    head = f"tube check ({dev} in {name}{', Theorem 3' if name == 'S' else ''}): "
    if n == 0:
        return head + (f"no buffered step, nothing tested (xbar is always the current "
                       f"solution's xbar_0, which the OCP keeps in {name})")
    return head + (f"{n} buffered step(s) tested, {bad} outside {name} (the other steps "
                   f"start a new plan, whose OCP imposes {dev}_0 in {name})")


def _cmd_simulate(args: argparse.Namespace) -> int:
    out: Path = args.out
    _check_run_args(args)
    if _is_quadrotor_source(args):
        return _simulate_quadrotor(args)
    from lossympc.sim.campaign import LARGE_CAMPAIGN, load_problem, run_campaign

    problem = load_problem(args.scenario, args.overrides)  # checks channel tables too
    from lossympc.limits import check, limits_of

    check(limits_of(args.scenario, args.overrides), "samples", "--episodes x (steps + 1)",
          (args.episodes or 1) * (problem.scenario.steps + 1))  # fmt: skip
    _import_design()
    checkpoint = (
        args.resume
        or args.workers is not None
        or args.scheduler is not None
        or args.chunk is not None
        or (args.episodes or 1) >= LARGE_CAMPAIGN
    )
    try:
        res = run_campaign(
            problem,
            None,
            out,
            args.episodes,
            args.seed,
            chunk=args.chunk,
            workers=args.workers if checkpoint else 1,
            scheduler=args.scheduler,
            resume=args.resume,
            checkpoint=checkpoint,
            log=_note,
            force=args.force,
            tls=_tls(args),
            design_cache=not args.no_cache,
        )
    except KeyboardInterrupt:
        hint = f"; finished chunks are saved in {out}, rerun with --resume" if checkpoint else ""
        print(f"{PROG}: interrupted{hint}", file=sys.stderr)
        return 130
    summary, design = res.summary, res.design
    from lossympc.sim.results import tube_check, violation_counts

    bad = violation_counts(summary)
    scheme = design.scheme if design is not None else res.dataset.attrs["scheme"]
    print(
        f"{problem.scenario.name}: scheme {scheme}, {res.episodes} episode(s) x "
        f"{problem.scenario.steps} steps, seed {res.seed}, {res.seconds:.2f} s "
        f"({res.episodes_run / max(res.seconds, 1e-9):.1f} episodes/s)"
        f" {res.where}"
    )
    if res.design_source != "given":
        how = ("reused from the design cache" if res.design_source == "cache"
               else "computed" + (" (--no-cache)" if args.no_cache else ", saved to the cache"))
        print(f"design: {how} in {res.design_seconds:.2f} s")  # fmt: skip
    if checkpoint:
        print(
            f"campaign: {res.chunks_run + res.chunks_reused} chunk(s) of {res.chunk} episode(s),"
            f" {res.chunks_reused} reused, {res.chunks_run} run now"
        )
    print("episodes with " + ", ".join(f"{k}: {v}" for k, v in bad.items()))
    tube = tube_check(summary)
    if tube is not None:
        print(_tube_line(tube, res.dataset.attrs.get("tube_name") or "S"))
    files = [out / "episodes.nc", out / "summary.parquet"]
    if problem.probabilistic:
        risk = res.risk
        for name, ch in risk["channels"].items():
            if ch["design_bounds"] is None:
                continue
            tau, T = ch["design_bounds"]
            print(
                f"{name} channel broke its design bounds tau={tau}, T={T} in "
                f"{ch['episodes_breaking_bounds']} episode(s) "
                f"({ch['fraction_breaking_bounds']:.3g}; exact probability "
                f"{ch['probability_breaking_bounds']:.3g}), "
                f"{ch['breaking_bounds_and_constraint']} of them broke a constraint"
            )
        files.append(out / "risk.json")
    _say_created(args.new_parents)
    print("wrote " + ", ".join(str(f) for f in files[:-1]) + f" and {files[-1]}")
    return 0


def _add_sweep(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "sweep",
        help="one campaign per grid point; DIR/sweep.parquet and DIR/sweep_<metric>.png",
        description="Run the product of the --grid values, one campaign per point, into "
        "DIR/sweep.parquet (one row per point; points without a design are recorded rows) "
        "and plots DIR/sweep_<metric>.png.",
    )
    _add_scenario_args(p)
    p.add_argument(
        "--grid",
        action="append",
        default=[],
        required=True,
        metavar="KEY=V1,V2,...",
        help="a swept scenario key and its values in TOML syntax (like --set), e.g. "
        "network.sensor.T=1,2,3; repeatable (the product is run)",
    )
    p.add_argument("--out", required=True, type=Path, metavar="DIR", help="sweep folder")
    p.add_argument(
        "--episodes", type=int, default=None, metavar="N",
        help="episodes per point (default 1; with --resume the sweep's)",
    )
    p.add_argument(
        "--seed", type=int, default=None, metavar="S",
        help="base seed of every point (default: simulation.seed, else 0)",
    )
    _add_dask_args(p, "the campaigns")
    p.add_argument("--no-plots", action="store_true", help="write the table only")
    p.set_defaults(func=_cmd_sweep)


def _cmd_sweep(args: argparse.Namespace) -> int:
    _check_run_args(args)
    _import_design()
    from lossympc.sim.sweep import SWEEP_FILE, run_sweep

    try:
        table = run_sweep(
            args.scenario,
            args.grid,
            args.episodes,
            args.out,
            overrides=args.overrides,
            seed=args.seed,
            workers=args.workers,
            scheduler=args.scheduler,
            chunk=args.chunk,
            resume=args.resume,
            plot=not args.no_plots,
            log=print,
            force=args.force,
            tls=_tls(args),
        )
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted; finished points are saved, rerun with --resume",
              file=sys.stderr)
        return 130
    ran = int((table["status"] == "ok").sum())
    print(f"{len(table)} point(s): {ran} ran, {len(table) - ran} without a design or feasible x0")
    _say_created(args.new_parents)
    plots = table.attrs.get("plots", [])
    print(f"wrote {args.out / SWEEP_FILE}" + (f" and {len(plots)} plot(s)" if plots else ""))
    return 0


def _add_risk(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "risk",
        help="smallest design bounds (tau, T) of a probabilistic channel at a risk level",
        description="Exact probability (dynamic programming over run lengths) that a "
        "realization of HORIZON steps breaks the design bounds; prints the bounds with the "
        "fewest tolerated dropouts (smallest T, then largest tau) whose probability is below "
        "LEVEL.",
    )
    p.add_argument(
        "--channel",
        required=True,
        metavar="TABLE",
        help="channel table in TOML syntax, e.g. '{model=\"gilbert-elliott\", p=0.5, q=0.7}'",
    )
    p.add_argument("--horizon", type=int, required=True, metavar="STEPS", help="episode length")
    p.add_argument(
        "--level", type=float, default=1e-3, metavar="P", help="risk level (default 1e-3)"
    )
    p.add_argument(
        "--set", dest="overrides", action="append", default=[], metavar="limits.KEY=VALUE",
        help="raise a work limit, e.g. limits.horizon=1000000 (see lossympc.limits)",
    )
    p.set_defaults(func=_cmd_risk)


def _cmd_risk(args: argparse.Namespace) -> int:
    import tomllib

    from lossympc.network.risk import smallest_design_bounds, violation_probability
    from lossympc.network.spec import ChannelSpec

    try:
        table = tomllib.loads(f"v = {args.channel}")["v"]
    except tomllib.TOMLDecodeError as exc:
        raise LossyMPCError(
            f"--channel {args.channel}: not a TOML table ({exc}); write e.g. "
            '\'{model="bernoulli", p=0.2}\''
        ) from None
    spec = ChannelSpec.parse(table, "--channel")
    if args.horizon < 1:
        raise LossyMPCError(f"--horizon must be >= 1; got {args.horizon}")
    from lossympc.limits import check, override_limits

    lim = override_limits(args.overrides)
    check(lim, "horizon", "--horizon", args.horizon)
    for key in ("tau", "T"):
        value = spec.get(key)
        if isinstance(value, int) and not isinstance(value, bool):
            check(lim, key, f"--channel {key}", value)
    if spec.is_probabilistic and spec.tau is not None and spec.T is not None:
        tau_g, T_g = spec.tau, spec.T
        pg = violation_probability(spec, args.horizon, tau_g, T_g)
        print(f"given tau = {tau_g}, T = {T_g}: probability {pg:.6g} that "
              f"{args.horizon} steps break them")
    tau, T, prob = smallest_design_bounds(spec, args.horizon, args.level)
    print(f"tau = {tau}, T = {T}: probability {prob:.6g} that {args.horizon} steps break them "
          f"(level {args.level:g})")
    if tau > 1:
        p1 = violation_probability(spec, args.horizon, 1, T)
        print(f"tau = 1, T = {T}: probability {p1:.6g}")
    if T > 0:
        pm = violation_probability(spec, args.horizon, 1, T - 1)
        print(f"(T = {T - 1} would have probability {pm:.6g} >= {args.level:g})")
    return 0


def _add_reproduce(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("reproduce", help="run the thesis' experiments into DIR/report.html")
    p.add_argument("--out", required=True, type=Path, metavar="DIR", help="report folder")
    p.add_argument("--quick", action="store_true", help="fewer episodes, shorter runs")
    p.add_argument("--only", action="append", metavar="CHAPTER",
                   help="run only this chapter (repeatable), e.g. ch2")
    p.set_defaults(func=_cmd_reproduce)


def _cmd_reproduce(args: argparse.Namespace) -> int:
    out: Path = args.out
    check_output_dir(out, "--out")
    new_parents = folders_to_create(out.parent, "--out")
    from lossympc.report.reproduce import reproduce

    path = reproduce(out, args.only, args.quick)
    _say_created(new_parents)
    print(f"wrote {path}")
    return 0


def _add_bench(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bench", help="controller step vs DAQP and OSQP baselines; episodes/s")
    p.add_argument("--out", required=True, type=Path, metavar="FILE.json")
    p.add_argument("--quick", action="store_true", help="short runs (for smoke tests)")
    _add_force(p)
    p.add_argument("--scaling", action="store_true",
                   help="scaling curves instead (--out is then a folder): step vs N, sets vs"
                        " T, mRPI vs n, campaign vs workers, as JSON, CSV and PNG")
    p.add_argument("--curve", action="append", metavar="NAME",
                   help="with --scaling: (re-)measure only this curve (repeatable; the others"
                        " of DIR/scaling.json are kept): step_vs_N, sets_vs_T, mrpi_vs_n,"
                        " campaign_vs_workers")
    p.set_defaults(func=_cmd_bench)


def _cmd_bench(args: argparse.Namespace) -> int:
    if args.scaling:
        return _cmd_bench_scaling(args)
    _check_output_path(args.out, "--out", args.force)
    from lossympc.bench import run_bench

    res = run_bench(quick=args.quick)
    created = _written_with_parents(
        [(args.out, "--out")], lambda: write_json_atomic(args.out, res, args.force), args.force
    )
    from lossympc.bench import summary_lines

    for line in summary_lines(res):
        print(line)
    _say_created(created)
    print(f"wrote {args.out}")
    return 0


def _cmd_bench_scaling(args: argparse.Namespace) -> int:
    """``lossympc bench --scaling --out DIR`` (lossympc.bench_scaling)."""
    out: Path = args.out
    check_output_dir(out, "--out", follow_symlink=args.force)
    new_parents = folders_to_create(out.parent, "--out", follow_symlink=args.force)
    from lossympc.bench_scaling import CURVES, run_scaling

    bad = [c for c in args.curve or [] if c not in CURVES]
    if bad:
        raise LossyMPCError(f"--curve {bad[0]}: unknown; choose from {', '.join(CURVES)}")

    doc = run_scaling(out, quick=args.quick, curves=args.curve)
    _say_created(new_parents)
    for name, c in doc["curves"].items():
        slopes = ", ".join(f"{k} {v['slope']:.2f}" for k, v in c["series"].items()
                           if v["slope"] is not None)
        print(f"{name:20s} log-log slope: {slopes}")
    print(f"wrote {out / 'scaling.json'}, {out / 'scaling.csv'} and"
          f" {len(doc['figures'])} PNG plots in {out}")
    return 0


# --------------------------------------------------------------------------- network loop
# (issue 13: serve, plant, hil; the commands live in lossympc.netloop.commands)


def _add_network(sub: argparse._SubParsersAction) -> None:
    from lossympc.netloop.commands import register

    register(sub)


#: Registrars, in the order the commands appear in ``--help``.
_COMMANDS: tuple[Callable[[argparse._SubParsersAction], None], ...] = (
    _add_scenarios,
    _add_sets,
    _add_simulate,
    _add_reproduce,
    _add_bench,
    _add_sweep,
    _add_risk,
    _add_network,
)


# --------------------------------------------------------------------------- entry point


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every subcommand registered."""
    parser = argparse.ArgumentParser(
        prog=PROG, description="Model predictive control over lossy networks."
    )
    parser.add_argument("--version", action="version", version=f"{PROG} {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for register in _COMMANDS:
        register(sub)
    return parser


_EXIT_FREEZE: list[bool] = []


def _freeze_at_exit() -> None:
    """At interpreter exit, leave the objects alive then out of the final garbage collection
    (``gc.freeze`` in an ``atexit`` handler, registered once): the operating system frees
    them anyway, and that collection over what a command imported (pandas, xarray, SciPy,
    dask: several 100,000 objects) took ~0.3 s of a ``simulate`` run's exit. Other ``atexit``
    handlers (temporary folders, logging, HDF5), file flushes and module teardown still run;
    a process that calls :func:`main` and goes on (tests) is unaffected until it exits."""
    if not _EXIT_FREEZE:
        import atexit
        import gc

        atexit.register(gc.freeze)
        _EXIT_FREEZE.append(True)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI with ``argv`` (default ``sys.argv[1:]``); return the exit status."""
    _freeze_at_exit()
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version, usage errors
        code = exc.code
        return code if isinstance(code, int) else (0 if code is None else EXIT_USAGE)
    try:
        return int(args.func(args) or 0)
    except (LossyMPCError, ValueError, OSError) as exc:
        print(f"{PROG}: error: {_one_line(exc)}", file=sys.stderr)
        return EXIT_USAGE
    except RecursionError:
        print(f"{PROG}: error: input nested too deeply (TOML tables/arrays or a --set key); "
              "a scenario needs a few levels", file=sys.stderr)  # fmt: skip
        return EXIT_USAGE
    except MemoryError:
        print(f"{PROG}: error: out of memory: an input is too large (see the limits in "
              "lossympc.limits, --set limits.<key>=...)", file=sys.stderr)  # fmt: skip
        return EXIT_USAGE
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
