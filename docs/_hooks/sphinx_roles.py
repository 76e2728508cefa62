"""Griffe extension: render the Sphinx roles of lossympc's docstrings as cross-references.

The docstrings write ``:func:`~lossympc.sim.results.write_results```, ``:class:`Polytope```
and the like (reStructuredText roles). mkdocstrings renders Markdown, where these would show
literally; this extension rewrites each role, before the docstring is parsed, into an
*optional* autorefs cross-reference: a link when the target is on the site, plain code text
when it is not (so an undocumented target never breaks the strict build). ``~`` shows the
last component only, as in Sphinx. A name without dots is looked up beside the object (its
class or module) first.

The docstrings themselves are not changed; only what the site shows.
"""

from __future__ import annotations

import re
from typing import Any

from griffe import Extension, Object

ROLE = re.compile(r":(?:py:)?(func|class|meth|mod|data|attr|exc|obj|const):`(~?)([\w.]+)(\(\))?`")


def _target(name: str, obj: Object) -> str:
    if "." in name:
        return name
    scope = obj if obj.is_class or obj.is_module else obj.parent
    while scope is not None:
        if name in scope.members:
            return f"{scope.path}.{name}"
        scope = scope.parent
    return name


def rewrite(text: str, obj: Object) -> str:
    """``text`` with every Sphinx role replaced by an optional autorefs reference."""

    def one(m: re.Match[str]) -> str:
        short, name, call = m.group(2), m.group(3), m.group(4) or ""
        shown = name.rsplit(".", 1)[-1] if short else name
        return (f'<autoref identifier="{_target(name, obj)}" optional>'
                f"<code>{shown}{call}</code></autoref>")

    return ROLE.sub(one, text)


class SphinxRoles(Extension):
    """Rewrite the roles of every docstring once the object tree is complete."""

    def on_object(self, *, obj: Object, **kwargs: Any) -> None:
        doc = obj.docstring
        if doc is not None and ":" in doc.value:
            doc.value = rewrite(doc.value, obj)
