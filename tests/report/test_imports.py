"""No report module imports the control or model layers: the report reads run results.

Every ``.py`` under ``src/lossympc/report`` is parsed with :mod:`ast`; absolute imports,
relative imports (resolved against the module's package) and ``import_module`` /
``__import__`` calls with a literal name are checked against the forbidden layers.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import lossympc.report

FORBIDDEN = ("lossympc.control", "lossympc.models")
REPORT = Path(lossympc.report.__file__).parent


def _module_name(path: Path, root: Path) -> str:
    rel = path.relative_to(root.parent.parent).with_suffix("")  # src/ -> lossympc/report/...
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def imported_modules(source: str, module: str, is_package: bool) -> list[str]:
    """Absolute names of every module ``source`` (the code of ``module``) imports."""
    package = module if is_package else module.rpartition(".")[0]
    names: list[str] = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            names += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)] if node.level > 1 else base
                prefix = ".".join(base)
                mod = f"{prefix}.{node.module}" if node.module else prefix
            else:
                mod = node.module or ""
            names.append(mod)
            names += [f"{mod}.{a.name}" for a in node.names]  # from lossympc import control
        elif isinstance(node, ast.Call):
            fn = node.func
            called = fn.attr if isinstance(fn, ast.Attribute) else getattr(fn, "id", "")
            if called in ("import_module", "__import__") and node.args and isinstance(
                node.args[0], ast.Constant) and isinstance(node.args[0].value, str):  # fmt: skip
                names.append(node.args[0].value)
    return names


def forbidden_imports(source: str, module: str, is_package: bool = False) -> list[str]:
    return [n for n in imported_modules(source, module, is_package)
            if any(n == f or n.startswith(f + ".") for f in FORBIDDEN)]  # fmt: skip


def _report_files() -> list[Path]:
    return sorted(REPORT.rglob("*.py"))


def test_every_report_module_is_checked() -> None:
    names = {p.relative_to(REPORT).as_posix() for p in _report_files()}
    # the modules this test must cover, at least (a rename must not drop one silently)
    assert {"ch2.py", "campaigns.py", "design_plot.py", "steady_wind.py", "html.py",
            "reproduce.py", "ch3/__init__.py", "ch3/claims.py", "ch3/experiments.py",
            "ch3/metrics.py", "ch3/render.py"} <= names  # fmt: skip


@pytest.mark.parametrize("path", _report_files(), ids=lambda p: p.relative_to(REPORT).as_posix())
def test_report_module_does_not_import_control_or_models(path: Path) -> None:
    module = _module_name(path, REPORT)
    assert module.startswith("lossympc.report"), module
    bad = forbidden_imports(path.read_text(), module, path.name == "__init__.py")
    assert not bad, f"{path.relative_to(REPORT)} imports {bad}: compute in the library " \
        "(control/, sim/, scenarios/) and read the results"  # fmt: skip


@pytest.mark.parametrize(("source", "module"), [
    ("from ...control.design import DesignError", "lossympc.report.ch3.claims"),
    ("from ..models.quadrotor import QuadrotorParams", "lossympc.report.ch2"),
    ("from .. import control", "lossympc.report.ch2"),
    ("import lossympc.models.lti as lti", "lossympc.report.html"),
    ("from lossympc import models", "lossympc.report.html"),
    ("def f():\n    from lossympc.control.attitude import X\n", "lossympc.report.html"),
    ("import importlib\nimportlib.import_module('lossympc.control.design')",
     "lossympc.report.html"),
])  # fmt: skip
def test_the_check_catches_each_import_form(source: str, module: str) -> None:
    assert forbidden_imports(source, module)


@pytest.mark.parametrize(("source", "module"), [
    ("from ...sim import ch3_experiments", "lossympc.report.ch3.experiments"),
    ("from ..sim.linear import simulate", "lossympc.report.ch2"),
    ("from .control_table import x", "lossympc.report.ch3.render"),  # report.ch3.control_table
    ("from ..html import Report", "lossympc.report.ch3.render"),
])  # fmt: skip
def test_the_check_allows_the_library_results(source: str, module: str) -> None:
    assert not forbidden_imports(source, module)


def test_relative_import_in_a_package_init_resolves_from_the_package() -> None:
    # in report/ch3/__init__.py, ".claims" is report.ch3.claims and "..." is lossympc
    assert forbidden_imports("from ...control import x", "lossympc.report.ch3", True)
    assert not forbidden_imports("from ..control import x", "lossympc.report.ch3", True)
