"""The package's public surface (issue 16, item 6): every public function, class, method and
attribute of the compiled module has a typed stub in ``_cplsync.pyi`` (and the stub nothing
the module lacks), and every public callable of the package has a docstring."""

import ast
import importlib
import inspect
import pkgutil
import types
from pathlib import Path

import cplsync
import cplsync._cplsync as ext

# The pure-Python modules of the package (batch, study, gtsam, ...): typed inline (py.typed).
SUBMODULES = [
    importlib.import_module(f"cplsync.{m.name}")
    for m in pkgutil.iter_modules(cplsync.__path__)
    if not m.name.startswith("_")
]

STUB = Path(cplsync.__file__).with_name("_cplsync.pyi")
# Python's own members of every class, not part of our API.
INHERITED = set(dir(object)) | {"__getstate__", "__reduce__", "__reduce_ex__", "__module__", "__dict__", "__weakref__"}


def public(names):
    return {n for n in names if not n.startswith("_")}


def stub_tree():
    return ast.parse(STUB.read_text())


def stub_members():
    """Top-level names of the stub, and per class its member names."""
    top, classes = set(), {}
    for node in stub_tree().body:
        if isinstance(node, (ast.FunctionDef, ast.ClassDef)):
            top.add(node.name)
        elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            top.add(node.target.id)
        if isinstance(node, ast.ClassDef):
            members = set()
            for item in node.body:
                if isinstance(item, ast.FunctionDef):
                    members.add(item.name)
                elif isinstance(item, ast.AnnAssign) and isinstance(item.target, ast.Name):
                    members.add(item.target.id)
            classes[node.name] = members
    return top, classes


def test_the_stub_lists_every_public_name_of_the_module():
    top, classes = stub_members()
    module = public(dir(ext)) | {"__version__"}
    assert public(top) | {"__version__"} == module, "stub vs module: " + str(public(top) ^ module)
    for name in public(dir(ext)):
        obj = getattr(ext, name)
        if isinstance(obj, type):
            have = public(set(dir(obj)) - INHERITED)
            assert public(classes[name]) == have, f"{name}: stub vs class: {public(classes[name]) ^ have}"


def test_every_stub_function_is_typed():
    untyped = []
    for node in ast.walk(stub_tree()):
        if isinstance(node, ast.FunctionDef) and not node.name.startswith("__"):
            arguments = node.args.posonlyargs + node.args.args + node.args.kwonlyargs
            for a in arguments:
                if a.annotation is None and a.arg not in ("self", "cls"):
                    untyped.append(f"{node.name}({a.arg})")
            for a in (node.args.vararg, node.args.kwarg):
                if a is not None and a.annotation is None:
                    untyped.append(f"{node.name}(*{a.arg})")
            if node.returns is None:
                untyped.append(f"{node.name} -> ?")
    assert not untyped, untyped


def test_the_stubs_all_is_the_modules():
    for node in stub_tree().body:
        if isinstance(node, ast.Assign) and any(getattr(t, "id", None) == "__all__" for t in node.targets):
            assert ast.literal_eval(node.value) == ext.__all__
            break
    else:
        raise AssertionError("the stub has no __all__")
    # The package re-exports every public name.
    assert set(cplsync.__all__) >= public(ext.__all__) | {"__version__"}
    for name in cplsync.__all__:
        assert hasattr(cplsync, name), name


def documented(obj):
    return bool((inspect.getdoc(obj) or "").strip())


def test_every_public_callable_has_a_docstring():
    missing = []
    modules = [cplsync, ext, *SUBMODULES]
    for module in modules:
        assert documented(module), module.__name__
        names = getattr(module, "__all__", None) or public(dir(module))
        for name in names:
            obj = getattr(module, name)
            if isinstance(obj, types.ModuleType) or not callable(obj):
                continue
            if not documented(obj):
                missing.append(f"{module.__name__}.{name}")
            if isinstance(obj, type):
                for member in public(set(dir(obj)) - INHERITED):
                    attribute = inspect.getattr_static(obj, member)
                    if isinstance(attribute, (staticmethod, classmethod)):
                        attribute = attribute.__func__
                    if not documented(attribute):
                        missing.append(f"{module.__name__}.{name}.{member}")
    assert not missing, missing


def test_the_python_modules_are_typed_inline():
    assert {m.__name__ for m in SUBMODULES} >= {"cplsync.batch", "cplsync.study", "cplsync.gtsam"}
    untyped = []
    for module in SUBMODULES:
        for name, obj in vars(module).items():
            if name.startswith("_") or not inspect.isfunction(obj) or obj.__module__ != module.__name__:
                continue
            signature = inspect.signature(obj)
            for p in signature.parameters.values():
                if p.annotation is inspect.Parameter.empty:
                    untyped.append(f"{module.__name__}.{name}({p.name})")
            if signature.return_annotation is inspect.Signature.empty:
                untyped.append(f"{module.__name__}.{name} -> ?")
    assert not untyped, untyped
