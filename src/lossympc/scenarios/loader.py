"""Loading scenarios: built-in names, TOML files and ``dotted.key=value`` overrides."""

from __future__ import annotations

import copy
import difflib
import os
import tomllib
from collections.abc import Mapping, Sequence
from importlib import resources
from pathlib import Path
from typing import Any

from lossympc.errors import ScenarioError
from lossympc.scenarios.quadrotor import QuadrotorScenario, parse_quadrotor_scenario
from lossympc.scenarios.scenario import Scenario
from lossympc.scenarios.schema import parse_scenario

_BUILTIN = resources.files("lossympc.scenarios").joinpath("builtin")


def builtin_names() -> list[str]:
    """Names of the built-in scenarios, sorted."""
    return sorted(
        Path(f.name).stem for f in _BUILTIN.iterdir() if f.is_file() and f.name.endswith(".toml")
    )


def _parse_toml(text: str, source: str) -> dict[str, Any]:
    try:
        return tomllib.loads(text)
    except RecursionError:
        raise ScenarioError(f"{source}: invalid TOML: nested too deeply") from None
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{source}: invalid TOML: {exc}; fix the syntax there") from None


def _available() -> str:
    return "built-in scenarios: " + ", ".join(builtin_names())


def _read_source(name_or_path: str) -> tuple[dict[str, Any], str, Path | None]:
    names = builtin_names()
    if name_or_path in names:
        res = _BUILTIN.joinpath(f"{name_or_path}.toml")
        data = _parse_toml(res.read_text(encoding="utf-8"), name_or_path)
        return data, name_or_path, Path(str(_BUILTIN))
    path = Path(name_or_path).expanduser()
    if path.is_file():
        try:
            text = path.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            raise ScenarioError(f"{name_or_path}: cannot read scenario file: {exc}") from None
        return _parse_toml(text, name_or_path), name_or_path, path.resolve().parent
    if path.is_dir():
        raise ScenarioError(
            f"{name_or_path}: is a folder, not a scenario; "
            f"give a TOML file or a name ({_available()})"
        )
    looks_like_path = path.suffix == ".toml" or os.sep in name_or_path or "/" in name_or_path
    if looks_like_path:
        raise ScenarioError(
            f"scenario file '{name_or_path}' not found; check the path, or use a name "
            f"({_available()})"
        )
    guess = difflib.get_close_matches(name_or_path, names, n=1, cutoff=0.6)
    hint = f"did you mean '{guess[0]}'? " if guess else ""
    raise ScenarioError(
        f"unknown scenario '{name_or_path}'; {hint}{_available()}; or give a path to a TOML file"
    )


def parse_override(text: str) -> tuple[list[str], Any]:
    """Split ``dotted.key=value`` into the key path and the value parsed as TOML.

    A value that is not valid TOML is taken as a bare string (``scheme=tube``), unless it
    starts like a TOML array, table or quoted string, which is then malformed.
    """
    key, sep, value = text.partition("=")
    key, value = key.strip(), value.strip()
    parts = key.split(".")
    shown = text if len(text) <= 80 else text[:77] + "..."  # an excerpt, never all of it
    if not sep or not key or any(not p.strip() for p in parts):
        raise ScenarioError(
            f"override '{shown}': expected KEY=VALUE with a dotted key, e.g. design.N=12"
        )
    if len(parts) > 32:
        raise ScenarioError(
            f"override '{shown}': key nested {len(parts)} levels deep; scenario keys have a few"
        )
    parts = [p.strip() for p in parts]
    text = shown
    if not value:
        raise ScenarioError(
            f"override '{text}': no value after '='; give one, e.g. {key}=1.0 or {key}=\"text\""
        )
    try:
        return parts, tomllib.loads(f"v = {value}")["v"]
    except RecursionError:
        raise ScenarioError(f"override '{text}': value nested too deeply") from None
    except tomllib.TOMLDecodeError as exc:
        if value[0] in "[{\"'" or (value[0].isdigit() and "," in value):
            raise ScenarioError(
                f"override '{text}': value is not valid TOML ({exc}); "
                'write e.g. [1.0, 2.0] for an array or {model = "none"} for a table'
            ) from None
        return parts, value


def apply_overrides(data: Mapping[str, Any], overrides: Sequence[str]) -> dict[str, Any]:
    """Return a deep copy of ``data`` with each ``dotted.key=value`` override applied in order.

    Missing intermediate tables are created; a value replaces whatever was there (so
    ``network.sensor={model="none"}`` replaces a whole channel table).
    """
    out = copy.deepcopy(dict(data))
    if isinstance(overrides, str):
        overrides = [overrides]
    for text in overrides:
        parts, value = parse_override(text)
        node = out
        for depth, part in enumerate(parts[:-1]):
            child = node.setdefault(part, {})
            if not isinstance(child, dict):
                where = ".".join(parts[: depth + 1])
                raise ScenarioError(
                    f"override '{text}': '{where}' is not a table, so it has no key "
                    f"'{parts[depth + 1]}'; set '{where}' itself instead",
                    key=where,
                )
            node = child
        node[parts[-1]] = value
    return out


#: Scenario kinds: the top-level ``kind`` key (absent: ``"linear"``).
KINDS = ("linear", "quadrotor")
_QUADROTOR_TABLES = ("control", "wind", "plant")


def parse_any_scenario(
    data: Mapping[str, Any], source: str = "<scenario>", base_dir: str | os.PathLike | None = None
) -> Scenario | QuadrotorScenario:
    """Validate a scenario dict of either kind: ``kind = "quadrotor"`` goes to
    :func:`~lossympc.scenarios.quadrotor.parse_quadrotor_scenario`, anything else (no
    ``kind``, or ``kind = "linear"``) to :func:`~lossympc.scenarios.schema.parse_scenario`."""
    kind = data.get("kind", "linear")
    if kind == "quadrotor":
        return parse_quadrotor_scenario(data, source=source)
    if kind != "linear":
        valid = ", ".join(f"'{k}'" for k in KINDS)
        guess = difflib.get_close_matches(str(kind), KINDS, n=1, cutoff=0.6)
        hint = f"did you mean '{guess[0]}'? " if guess else ""
        raise ScenarioError(
            f"{source}: kind: unknown value {kind!r}; {hint}valid values: {valid}", key="kind"
        )
    if "kind" not in data and "system" not in data and any(t in data for t in _QUADROTOR_TABLES):
        raise ScenarioError(
            f"{source}: kind: missing; this looks like a quadrotor scenario ([control], [wind] "
            'or [plant] tables): add kind = "quadrotor" at the top',
            key="kind",
        )
    data = {k: v for k, v in data.items() if k != "kind"}
    return parse_scenario(data, source=source, base_dir=base_dir)


def load_scenario(
    name_or_path: str | os.PathLike, overrides: Sequence[str] = ()
) -> Scenario | QuadrotorScenario:
    """Load and validate a built-in scenario (by name) or a TOML file (by path).

    ``overrides`` are ``dotted.key=value`` strings (the CLI's ``--set``) applied before
    validation. A file with ``kind = "quadrotor"`` gives a
    :class:`~lossympc.scenarios.quadrotor.QuadrotorScenario`, any other a
    :class:`~lossympc.scenarios.scenario.Scenario`. Raises
    :class:`~lossympc.errors.ScenarioError` on any invalid input.
    """
    data, source, base_dir = load_scenario_data(name_or_path, overrides)
    return parse_any_scenario(data, source=source, base_dir=base_dir)


def load_scenario_data(
    name_or_path: str | os.PathLike, overrides: Sequence[str] = ()
) -> tuple[dict[str, Any], str, Path | None]:
    """The scenario's TOML dict with ``overrides`` applied, not yet validated, with its
    ``source`` (name or path, for messages) and the folder relative paths start from."""
    data, source, base_dir = _read_source(os.fspath(name_or_path))
    from lossympc.limits import split_limits  # sizes checked before any work (issue 12)

    data, _ = split_limits(apply_overrides(data, list(overrides)), source, base_dir)
    return data, source, base_dir


def list_scenarios() -> list[tuple[str, str]]:
    """``(name, one-line description)`` of every built-in scenario (linear and quadrotor),
    sorted by name."""
    out = []
    for name in builtin_names():
        text = _BUILTIN.joinpath(f"{name}.toml").read_text(encoding="utf-8")
        desc = _parse_toml(text, name).get("description", "")
        out.append((name, " ".join(str(desc).split())))
    return out
