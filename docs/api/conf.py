"""Sphinx configuration of vsqp-link's API reference (``docs/api``).

Built from the installed package's docstrings (numpy style, through napoleon), with
warnings as errors (``sphinx-build -W``, as ``.ci/run`` builds it): a reference that
does not resolve, a docstring Sphinx cannot read, or a parameter of a public callable
that its docstring leaves out fails the build: a function or method names each of its
parameters under ``Parameters``, a dataclass each of its fields under ``Attributes``
(or ``Parameters``). Enums are exempt: their signature is the enum machinery's, and
their members document themselves.
"""

from __future__ import annotations

import enum
import inspect
from typing import Any

from sphinx.application import Sphinx
from sphinx.util import logging

import vsqp_link

project = "vsqp-link"
release = vsqp_link.__version__
extensions = ["sphinx.ext.autodoc", "sphinx.ext.napoleon"]
napoleon_numpy_docstring = True
napoleon_google_docstring = False
autodoc_member_order = "bysource"
autodoc_typehints = "description"
autodoc_typehints_description_target = "documented"
autodoc_default_options = {"members": True, "show-inheritance": True}
nitpicky = False
html_theme = "alabaster"
exclude_patterns = ["_build"]

_log = logging.getLogger("vsqp_link.api")


def _documented(lines: list[str]) -> set[str]:
    """The parameters and attributes a docstring (as napoleon wrote it) documents."""
    names: set[str] = set()
    for line in lines:
        if line.startswith(":param "):
            spec = line[len(":param ") :].split(":", 1)[0]
            names.update(n.split()[-1].lstrip("*") for n in spec.split(",") if n.strip())
        elif line.startswith(".. attribute:: "):
            spec = line[len(".. attribute:: ") :]
            names.update(n.strip().lstrip("*") for n in spec.split(",") if n.strip())
    return names


def _parameters(obj: Any) -> list[str]:
    try:
        signature = inspect.signature(obj)
    except (TypeError, ValueError):
        return []
    return [
        p.name
        for p in signature.parameters.values()
        if p.name not in ("self", "cls") and p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD)
    ]


def _check_parameters(
    app: Sphinx, what: str, name: str, obj: Any, options: Any, lines: list[str]
) -> None:
    """A public callable's docstring names every parameter of its signature."""
    if what not in ("function", "method", "class"):
        return
    if isinstance(obj, type) and issubclass(obj, enum.Enum):
        return
    documented = _documented(lines)
    missing = [p for p in _parameters(obj) if p not in documented]
    if missing:
        _log.warning(f"{name}: parameters not in its docstring: {', '.join(missing)}")


def setup(app: Sphinx) -> None:
    app.connect("autodoc-process-docstring", _check_parameters, priority=900)
