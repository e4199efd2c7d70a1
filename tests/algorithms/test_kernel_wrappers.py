"""Which kernels numba builds a Python wrapper for: those Python code calls, and no others.

A wrapper unboxes every argument and is compiled and optimised with its kernel (the matcher's
climb takes 31), so a kernel only other kernels call is compiled with ``INNER``
(``algorithms/kernels/_jit.py``). Read from the sources: a kernel Python code names outside a
kernel (imports aside) needs its wrapper; one nothing but kernels (and the tests' own entry points,
``kernel_calls.py``) calls goes without. Reading a kernel's ``py_func`` (its Python source, as
``scripts/match_evaluations.py`` replays the matcher) or replacing the module's attribute calls no
compiled kernel."""
import ast
import importlib
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
KERNELS = REPO / "algorithms" / "kernels"
# where Python code that calls kernels lives; the tests call the wrapperless ones through kernel_calls.py
CALLERS = ("algorithms", "bench", "scenes", "scripts", "tests")


def _is_jit(dec) -> bool:
    f = dec.func if isinstance(dec, ast.Call) else dec
    return (f.attr if isinstance(f, ast.Attribute) else getattr(f, "id", "")) in ("njit", "jit")


def _inner(dec) -> bool:
    return isinstance(dec, ast.Call) and any(k.arg is None and getattr(k.value, "id", "") == "INNER"
                                             for k in dec.keywords)


def _kernels() -> dict:
    """{name: (module, compiled with INNER)} of every kernel in algorithms/kernels."""
    out = {}
    for f in sorted(KERNELS.glob("*.py")):
        for node in ast.parse(f.read_text()).body:
            if isinstance(node, ast.FunctionDef):
                jit = [d for d in node.decorator_list if _is_jit(d)]
                if jit:
                    out[node.name] = (f.stem, any(_inner(d) for d in jit))
    return out


def _named_from_python(names) -> dict:
    """{kernel name: files} where Python code (not a kernel's body, not an import) names it."""
    found: dict = {}

    class Visitor(ast.NodeVisitor):
        def __init__(self, where):
            self.where, self.in_kernel = where, [False]

        def visit_FunctionDef(self, node):
            self.in_kernel.append(any(_is_jit(d) for d in node.decorator_list))
            self.generic_visit(node)
            self.in_kernel.pop()

        visit_AsyncFunctionDef = visit_FunctionDef

        def _named(self, name):
            if name in names and not self.in_kernel[-1]:
                found.setdefault(name, set()).add(self.where)

        def visit_Name(self, node):
            self._named(node.id)

        def visit_Attribute(self, node):
            if node.attr == "py_func":  # its Python source, not the compiled kernel
                if isinstance(node.value, ast.Attribute):  # module.kernel.py_func: the module may be named
                    self.generic_visit(node.value)
                elif not isinstance(node.value, ast.Name):
                    self.generic_visit(node)
                return
            if not isinstance(node.ctx, ast.Store):  # a module attribute replaced is not a call
                self._named(node.attr)
            self.generic_visit(node)

    for d in CALLERS:
        for f in (REPO / d).rglob("*.py"):
            if "__pycache__" in f.parts or f.name == "kernel_calls.py":
                continue
            Visitor(str(f.relative_to(REPO))).visit(ast.parse(f.read_text()))
    return found


def test_a_kernel_only_kernels_call_has_no_wrapper_and_one_python_calls_has_one():
    kernels = _kernels()
    assert len(kernels) > 40 and any(inner for _, inner in kernels.values())
    named = _named_from_python(set(kernels))
    called_without = {k: sorted(named[k]) for k, (_, inner) in kernels.items() if inner and k in named}
    assert not called_without, f"Python calls these INNER kernels (they have no wrapper): {called_without}"
    wrapped_for_nothing = sorted(k for k, (_, inner) in kernels.items() if not inner and k not in named)
    assert not wrapped_for_nothing, f"only kernels call these: compile them with **INNER: {wrapped_for_nothing}"


@pytest.mark.parametrize("name", ["_climb", "score_one", "_nearest_d2", "dda_step", "_wrap"])
def test_an_inner_kernel_is_compiled_without_its_wrappers(name):
    module, inner = _kernels()[name]
    assert inner
    dispatcher = getattr(importlib.import_module(f"algorithms.kernels.{module}"), name)
    assert dispatcher.targetoptions.get("no_cpython_wrapper") and dispatcher.targetoptions.get("no_cfunc_wrapper")
