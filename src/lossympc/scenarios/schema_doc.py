"""The scenario schema reference (``docs/scenario-schema.md``), generated from the source.

Every row comes from a key table: :data:`lossympc.scenarios.schema.SCHEMA` (linear
scenarios), :data:`lossympc.network.spec.CHANNEL_MODELS` (channel tables) and
:data:`lossympc.scenarios.quadrotor.QUADROTOR_SCHEMA` (``kind = "quadrotor"``). Regenerate the
file with ``lossympc scenarios --schema > docs/scenario-schema.md``; a test fails when the file
and :func:`render_markdown` differ.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from lossympc.network.spec import CHANNEL_MODELS, ChannelKey
from lossympc.scenarios.schema import SCHEMA, SCHEMES, SET_FORMS, Key

__all__ = ["REGENERATE", "render_markdown"]

#: The command that writes the reference.
REGENERATE = "lossympc scenarios --schema > docs/scenario-schema.md"


def _cell(text: Any) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def _code(text: str) -> str:
    return f"`{text}`" if text else ""


def _type(key: Key) -> str:
    shape = " x ".join(key.shape) if key.shape else ""
    if key.kind == "matrix":
        return f"matrix {shape}"
    if key.kind == "vector":
        return f"vector of {shape} numbers"
    if key.kind == "set":
        return f"set in R^{shape}"
    if key.kind == "choice":
        return "one of " + ", ".join(f"`{c}`" for c in key.choices)
    if key.kind == "int":
        return "integer" + (f" >= {key.minimum}" if key.minimum is not None else "")
    if key.kind == "prob":
        return "number in [0, 1]"
    if key.kind == "period":
        return "number > 0"
    if key.kind == "channel":
        return "channel table"
    if key.kind == "str":
        return "string"
    return key.kind


def _default(key: Key) -> str:
    if key.required:
        return "required"
    if key.default_text:
        return _cell(key.default_text)
    if key.default is not None:
        return _code(repr(key.default).replace("'", '"'))
    return "absent"


def _schemes(key: Key) -> str:
    return ", ".join(key.schemes) if key.schemes else "all"


def _section(path: str, key: Key) -> list[str]:
    rows = [
        "| key | type | default | units | schemes | meaning |",
        "|---|---|---|---|---|---|",
    ]
    for name, k in key.fields.items():
        meaning = k.meaning + (f" (e.g. `{k.hint}`)" if k.kind not in ("set", "channel") else "")
        if k.prop == "psd":
            meaning += "; symmetric positive semidefinite"
        elif k.prop == "pd":
            meaning += "; symmetric positive definite"
        rows.append(
            f"| `{path}.{name}` | {_cell(_type(k))} | {_default(k)} | {_cell(k.units)} | "
            f"{_schemes(k)} | {_cell(meaning)} |"
        )
    return rows


def _channel_type(key: ChannelKey) -> str:
    if key.kind == "int":
        return f"integer >= {key.minimum}"
    if key.kind == "prob":
        return "number in [0, 1]"
    if key.kind == "file":
        return "path string"
    return "array of 0/1"


def _channel_default(key: ChannelKey) -> str:
    if key.required:
        return "required"
    if key.default is not None:
        return f"`{key.default!r}`"
    return "absent"


def _quadrotor_rows(schema: Mapping[str, Any], prefix: str = "") -> list[str]:
    rows: list[str] = []
    for name, k in schema.items():
        path = f"{prefix}{name}"
        if k.kind == "table":
            rows.extend(_quadrotor_rows(k.fields, f"{path}."))
            continue
        kind = k.kind
        if k.choices:
            kind = "one of " + ", ".join(f"`{c}`" for c in k.choices)
        elif kind == "vec3":
            kind = "vector of 3 numbers"
        bounds = []
        if k.low is not None:
            bounds.append(f"{'>' if k.low_open else '>='} {k.low:g}")
        if k.high is not None:
            bounds.append(f"<= {k.high:g}" if kind != "vector of 3 numbers" else
                          f"entries within ±{k.high:g}")
        if bounds:
            kind += (", " if kind == "vector of 3 numbers" else " ") + ", ".join(bounds)
        default = "required" if k.required else (
            f"`{k.default!r}`".replace("'", '"') if k.default is not None else "see the notes below"
        )
        meaning = getattr(k, "meaning", "") or "see the notes below"
        rows.append(f"| `{path}` | {_cell(kind)} | {default} | {_cell(getattr(k, 'units', ''))} "
                    f"| {_cell(meaning)} (e.g. `{_cell(k.hint)}`) |")
    return rows


def render_markdown() -> str:
    """The schema reference as Markdown (the content of ``docs/scenario-schema.md``)."""
    from lossympc.scenarios import quadrotor

    out = [
        "<!-- Generated from the key tables in src/lossympc/scenarios/schema.py, "
        "src/lossympc/network/spec.py and src/lossympc/scenarios/quadrotor.py; "
        f"do not edit. Regenerate: {REGENERATE} -->",
        "",
        "# Scenario schema",
        "",
        "A scenario is a TOML file (or a built-in name, `lossympc scenarios` lists them); "
        "`--set dotted.key=value` overrides any key, the value in TOML syntax. A linear "
        "scenario (no `kind`, or `kind = \"linear\"`) has the keys below; a quadrotor scenario "
        "(`kind = \"quadrotor\"`) has those of the last section. Unknown keys, wrong types or "
        "shapes are refused with one line naming the key and the fix.",
        "",
        "Shapes use `n` (states: rows of `system.A`), `m` (inputs: columns of `system.B`) and "
        "`p` (outputs: rows of `system.C`). The system is discrete time: one step is one "
        "sampling period, and `steps` count them. Sign conventions: `u = K x` and the observer "
        "error dynamics `A + L C` (python-control's `dlqr` returns the gain of `u = -K x`).",
        "",
        "Schemes: " + ", ".join(
            f"`{s}` ({'output feedback' if of else 'state feedback'})" for s, of in SCHEMES.items()
        ) + ". The *schemes* column names the schemes that read a key (all: every scheme).",
        "",
        "## Top level",
        "",
        "| key | type | default | units | schemes | meaning |",
        "|---|---|---|---|---|---|",
    ]
    for name, k in SCHEMA.items():
        if k.kind != "table":
            meaning = f"{k.meaning} (e.g. `{k.hint}`)"
            out.append(f"| `{name}` | {_cell(_type(k))} | {_default(k)} | {_cell(k.units)} | "
                       f"{_schemes(k)} | {_cell(meaning)} |")
    for name, k in SCHEMA.items():
        if k.kind == "table":
            req = "required" if k.required else f"optional; absent: {k.default_text or 'empty'}"
            text = k.meaning[0].upper() + k.meaning[1:]
            out += ["", f"## [{name}]", "", f"{text} ({req}).", "", *_section(name, k)]
    out += [
        "",
        "## Sets",
        "",
        "Each set is a table in one of two forms (the dimension is the one the key requires):",
        "",
        "| form | keys | meaning |",
        "|---|---|---|",
    ]
    forms = {
        "box": "{x : lower <= x <= upper}, every lower bound <= its upper bound",
        "halfspace": "{x : A x <= b} (A is k x d, b has k entries), non-empty and bounded",
    }
    for form, keys in SET_FORMS.items():
        out.append(f"| {form} | {', '.join(f'`{k}`' for k in keys)} | {forms[form]} |")
    out += ["", "Example: `W = { lower = [-0.001, -0.001], upper = [0.001, 0.001] }`."]
    out += [
        "",
        "## Channel models",
        "",
        "`network.sensor` and `network.actuator` are channel tables: `model` names one of the "
        "models below and the other keys are that model's. The same tables are accepted by "
        "`lossympc risk --channel` and by `lossympc.network.ChannelSpec.parse` in Python. "
        "Design bounds follow Assumption 1 of the thesis: `tau` is the minimum length of a run "
        "of consecutive received packets (every received run followed by a dropout), `T` the "
        "maximum length of a run of consecutive dropouts, both in steps. The "
        "dropout-output-feedback design needs bounds for both links: `none`, `bounded`, `dos` "
        "and `trace` guarantee theirs; `bernoulli` and `gilbert-elliott` may break any "
        "bounds, so give the `tau`, `T` the design assumes (the guarantee holds on the "
        "realizations that respect them; `lossympc risk` and `DIR/risk.json` say how often "
        "they do not).",
        "",
    ]
    for model in CHANNEL_MODELS.values():
        aliases = f" (aliases: {', '.join(f'`{a}`' for a in model.aliases)})" if model.aliases \
            else ""
        out += [f"### `{model.name}`{aliases}", "", f"{model.summary[0].upper()}"
                f"{model.summary[1:]}.", ""]
        if not model.keys:
            out += [f"No keys besides `model`: `{{ model = \"{model.name}\" }}`.", ""]
            continue
        out += ["| key | type | default | units | meaning |", "|---|---|---|---|---|"]
        for key in model.keys:
            default = _channel_default(key)
            if key.bound:
                default = "absent (no design bounds)"
            out.append(f"| `{key.name}` | {_channel_type(key)} | {default} | {key.units} | "
                       f"{_cell(key.meaning)} (e.g. `{_cell(key.example)}`) |")
        out.append("")
    out += [
        "## Quadrotor scenarios (`kind = \"quadrotor\"`)",
        "",
        "| key | type | default | units | meaning |",
        "|---|---|---|---|---|",
        *_quadrotor_rows(quadrotor.QUADROTOR_SCHEMA),
        "",
        "From `lossympc.scenarios.quadrotor`:",
        "",
        "```text",
        *(line.rstrip() for line in (quadrotor.__doc__ or "").strip().splitlines()),
        "```",
        "",
    ]
    return "\n".join(out)
