"""The typed boundary of the compiled kernels: each stub (``.pyi``) says what its module
holds, no more and no less, with the same parameters; the enums the Python side passes
are the kernel's own."""

from __future__ import annotations

import ast
import importlib
import inspect
import re
from enum import IntEnum
from pathlib import Path

import pytest

import vsqp_link
from vsqp_link.kernels import KERNELS

PACKAGE = Path(vsqp_link.__file__).parent  # (the installed package: its stubs ship)
TREE = Path(__file__).resolve().parents[1] / "src" / "vsqp_link"  # (the .pyx sources)


def _stub(name: str) -> ast.Module:
    path = PACKAGE.joinpath(*name.split(".")[1:]).with_suffix(".pyi")
    return ast.parse(path.read_text(), str(path))


def _defined(module) -> dict[str, object]:
    """What the compiled module itself defines (not what it imports)."""
    return {
        k: v
        for k, v in vars(module).items()
        if not k.startswith("_") and getattr(v, "__module__", None) == module.__name__
    }


def _parameters(node: ast.FunctionDef) -> list[str]:
    a = node.args
    return [p.arg for p in (*a.posonlyargs, *a.args, *a.kwonlyargs)]


def _pyx_init(name: str, cls: str) -> list[str]:
    """The parameter names of ``cls.__init__`` as the Cython source declares them (a
    cdef class's ``__init__`` has no signature at run time)."""
    source = TREE.joinpath(*name.split(".")[1:]).with_suffix(".pyx").read_text()
    body = source[source.index(f"cdef class {cls}") :]
    match = re.search(r"    def __init__\((.*?)\):\n", body, re.S)
    assert match, f"{cls}.__init__ not found in {name}"
    params = []
    for part in match.group(1).replace("\n", " ").split(","):
        part = part.split("=")[0].strip()
        if part and part != "*":
            params.append(part.split()[-1])
    return params


@pytest.mark.parametrize("name", KERNELS)
def test_each_stub_holds_what_its_compiled_module_defines(name):
    module = importlib.import_module(name)
    stub = _stub(name)
    runtime = _defined(module)
    stubbed = {
        n.name: n
        for n in stub.body
        if isinstance(n, ast.FunctionDef | ast.ClassDef)
        and not any(getattr(b, "id", "") == "TypedDict" for b in getattr(n, "bases", []))
    }
    assert set(stubbed) == set(runtime)
    for key, node in stubbed.items():
        obj = runtime[key]
        if isinstance(node, ast.FunctionDef):
            assert _parameters(node) == list(inspect.signature(obj).parameters), key
            continue
        if isinstance(obj, type) and issubclass(obj, IntEnum):
            members = {
                t.id: v.value
                for s in node.body
                if isinstance(s, ast.Assign)
                for t, v in [(s.targets[0], s.value)]
            }
            assert members == {m.name: m.value for m in obj}, key
            continue
        for method in (s for s in node.body if isinstance(s, ast.FunctionDef)):
            if method.name == "__init__":
                assert _parameters(method) == _pyx_init(name, key), f"{key}.__init__"
            elif any(getattr(d, "id", "") == "property" for d in method.decorator_list):
                assert hasattr(obj, method.name), f"{key}.{method.name}"
            else:
                runtime_method = getattr(obj, method.name)
                assert _parameters(method) == list(inspect.signature(runtime_method).parameters)
        public = {m for m in vars(obj) if not m.startswith("_")}
        assert public == {s.name for s in node.body if isinstance(s, ast.FunctionDef)} - {
            "__init__"
        }, key


def test_the_control_kernels_typed_arguments_are_its_constructors_keywords():
    """The three typed structures the designers hand the control kernel (pipeline, law,
    outer loops) name every keyword of its constructor once."""
    stub = _stub("vsqp_link.control._kernel")
    keys: list[str] = []
    for node in stub.body:
        if isinstance(node, ast.ClassDef) and node.name.endswith("Arguments"):
            keys += [s.target.id for s in node.body if isinstance(s, ast.AnnAssign)]
    keywords = _pyx_init("vsqp_link.control._kernel", "ControlKernel")[1:]  # (after self)
    assert sorted(keys) == sorted(keywords)
    assert len(keys) == len(set(keys))


def test_the_python_side_passes_the_kernels_own_enums(vsqp):
    """The law, the form and the allocator reach the kernel as its own enum members (the
    values are defined once, in ``control/_kernel.pyx``)."""
    from vsqp_link.control import _kernel
    from vsqp_link.control.laws import Allocation, ControllerKind, InnerLoop, LawConfig
    from vsqp_link.control.pipeline import FilterForm, PipelineConfig

    for kind in ControllerKind:
        for allocation in Allocation:
            for form in FilterForm:
                law = LawConfig(
                    kind=kind, allocation=allocation, pipeline=PipelineConfig(form=form)
                )
                inner = InnerLoop(vsqp, law)
                args = {**inner.pipeline.kernel_arguments(), **inner.kernel_arguments()}
                assert type(args["kind"]) is _kernel.Law
                assert (args["kind"] is _kernel.Law.ANDI) == (kind is ControllerKind.ANDI)
                assert args["allocation"] is _kernel.Allocator[allocation.name]
                assert args["form"] is _kernel.Form[form.name]


def test_the_registry_s_kernel_laws_are_the_kernel_s():
    """A law of the registry names the right-hand side it computes by the kernel's own
    enum member (``control/_kernel.pyx`` ``Law``); the registry refuses any other."""
    from vsqp_link.control import LAWS, _kernel
    from vsqp_link.control.laws import _KERNEL_LAWS

    assert _KERNEL_LAWS == tuple(m.name for m in _kernel.Law)
    assert {law.kernel for law in LAWS.values()} <= set(_KERNEL_LAWS)
