"""The package's layout, checked on its import graph (docs/architecture.md).

Every ``import`` and ``from ... import`` in every module of ``maniwav_data`` is read with
:mod:`ast`, at module level, inside functions and under ``TYPE_CHECKING`` alike: a lazy or
type-only import is still a dependency a reader has to follow. Relative imports are
resolved; ``from P import name`` is an import of ``P.name`` when that is a module, else of
``P`` (an import of a package is an import of its ``__init__``). Importing ``a.b.c`` runs
``a/__init__`` and ``a/b/__init__`` too, but those are not counted: the rules are about
what a module names, and every module would otherwise "import" the root. A package whose
public names load on first use lists them in ``__init__.pyi``; its imports count as the
package's.

The layers, bottom up (a module may import its own layer and those listed for it):

* base: ``maniwav_data.errors``, ``maniwav_data.progress`` and ``maniwav_data.version``;
  everyone may import them;
* media (reading MP4s): base;
* store (the workspace): base, media;
* execution (the task pool): base;
* config (the stages' settings, ``maniwav_data/config/``, read by the CLI at start-up): base;
* the stages (ingestion, calibrate, split, augment, export, report, tags, torch, deploy): base,
  media, store, execution, their own modules, and another stage only through its package
  (``maniwav_data.tags``, never ``maniwav_data.tags.plan``);
* top (``maniwav_data/__init__.py``, ``demo.py``, ``torch/demo.py``, ``synth/``): anything.
  Nothing else imports top.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest
from conftest import PROJECT_ROOT

PACKAGE = "maniwav_data"
PACKAGE_DIR = PROJECT_ROOT / PACKAGE

BASE = {f"{PACKAGE}.errors", f"{PACKAGE}.progress", f"{PACKAGE}.version"}
STAGES = (
    "ingestion",
    "calibrate",
    "split",
    "augment",
    "export",
    "report",
    "tags",
    "torch",
    "deploy",
)
LAYERS = ("media", "store", "execution", "config")
TOP_MODULES = {PACKAGE, f"{PACKAGE}.demo", f"{PACKAGE}.torch.demo"}
# what each layer may import besides base and itself
LAYER_MAY_IMPORT = {"base": (), "media": (), "store": ("media",), "execution": (), "config": ()}
ROOT_FILES = {
    "__init__.py",
    "__init__.pyi",
    "errors.py",
    "progress.py",
    "version.py",
    "demo.py",
    "py.typed",
}


@dataclass(frozen=True)
class Import:
    importer: str
    target: str
    names: tuple[str, ...]  # the names of a `from` import, () for `import x`
    line: int

    def __str__(self) -> str:
        path = module_path(self.importer).relative_to(PROJECT_ROOT)
        # relative imports are shown resolved
        if self.names:
            what = f"from {self.target} import {', '.join(self.names)}"
        else:
            what = f"import {self.target}"
        return f"{path}:{self.line}: {what}"


def module_path(module: str) -> Path:
    parts = module.split(".")[1:]
    folder = PACKAGE_DIR.joinpath(*parts)
    return folder / "__init__.py" if folder.is_dir() else folder.with_suffix(".py")


def all_modules() -> dict[str, Path]:
    modules = {}
    for path in sorted(PACKAGE_DIR.rglob("*.py")):
        parts = path.relative_to(PROJECT_ROOT).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        modules[".".join(parts)] = path
    return modules


MODULES = all_modules()


def is_package(module: str) -> bool:
    return MODULES[module].name == "__init__.py"


def imports_of(module: str) -> list[Import]:
    path = MODULES[module]
    stub = path.with_suffix(".pyi")
    nodes = [n for p in (path, stub) if p.exists() for n in ast.walk(ast.parse(p.read_text()))]
    found = []
    for node in nodes:
        if isinstance(node, ast.Import):
            found += [
                Import(module, alias.name, (), node.lineno)
                for alias in node.names
                if alias.name == PACKAGE or alias.name.startswith(PACKAGE + ".")
            ]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                # a package's __init__ is its own package; a module's is its parent
                package = module.split(".") if is_package(module) else module.split(".")[:-1]
                base = package[: len(package) - (node.level - 1)]
                source = ".".join(base + ([node.module] if node.module else []))
            else:
                source = node.module or ""
            if source != PACKAGE and not source.startswith(PACKAGE + "."):
                continue
            plain = []
            for alias in node.names:
                if f"{source}.{alias.name}" in MODULES:  # `from pkg import submodule`
                    found.append(Import(module, f"{source}.{alias.name}", (), node.lineno))
                else:
                    plain.append(alias.name)
            if plain:
                found.append(Import(module, source, tuple(plain), node.lineno))
    return found


GRAPH = {module: imports_of(module) for module in MODULES}


def layer_of(module: str) -> str:
    """``base``, ``top``, a layer name, or ``stage:<name>``."""
    if module in BASE:
        return "base"
    if module in TOP_MODULES or module.startswith(f"{PACKAGE}.synth"):
        return "top"
    first = module.split(".")[1]
    if first in LAYERS:
        return first
    if first in STAGES:
        return f"stage:{first}"
    raise AssertionError(f"{module} is in no layer or stage: add it to tests/test_layout.py")


def allowed(imp: Import) -> bool:
    source, target = layer_of(imp.importer), layer_of(imp.target)
    if target == "base" or source == "top":
        return True
    if target == "top":
        return False
    if source == target:
        return True
    if source.startswith("stage:"):
        if target in LAYERS:
            return True
        # another stage: only its public package, not its internals
        return target.startswith("stage:") and imp.target == f"{PACKAGE}.{target[6:]}"
    return target in LAYER_MAY_IMPORT[source]


def test_every_module_is_placed_and_every_import_resolves() -> None:
    unresolved = [
        str(imp) for imports in GRAPH.values() for imp in imports if imp.target not in MODULES
    ]
    assert not unresolved, "imports of modules that do not exist:\n" + "\n".join(unresolved)
    for module in MODULES:
        layer_of(module)  # raises naming the module


def test_no_module_imports_a_higher_layer_or_another_stages_internals() -> None:
    bad = [
        f"{imp}  ({layer_of(imp.importer)} -> {layer_of(imp.target)})"
        for imports in GRAPH.values()
        for imp in imports
        if not allowed(imp)
    ]
    assert not bad, (
        "imports against the layering (docs/architecture.md; another stage is imported through "
        "its package's public names):\n" + "\n".join(bad)
    )


def strongly_connected(graph: dict[str, set[str]]) -> list[list[str]]:
    """Tarjan's algorithm, iterative; the components of more than one module (or a self-loop)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    components = []
    counter = 0
    for root in graph:
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on_stack.add(root)
        while work:
            node, children = work[-1]
            for child in children:
                if child not in index:
                    index[child] = low[child] = counter
                    counter += 1
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(graph[child]))))
                    break
                if child in on_stack:
                    low[node] = min(low[node], index[child])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[node])
                if low[node] == index[node]:
                    component = []
                    while True:
                        member = stack.pop()
                        on_stack.discard(member)
                        component.append(member)
                        if member == node:
                            break
                    if len(component) > 1 or node in graph[node]:
                        components.append(sorted(component))
    return components


def test_no_import_cycles() -> None:
    # Every edge counts, a package's __init__ importing its own submodules included: a
    # submodule that imports its own package's __init__ back runs against a half-initialised
    # package (the order of first imports decides what works), so that is a cycle too.
    graph = {module: {imp.target for imp in imports} for module, imports in GRAPH.items()}
    cycles = strongly_connected(graph)
    lines = []
    for component in cycles:
        members = set(component)
        lines.append("cycle: " + ", ".join(component))
        lines += [f"  {imp}" for m in component for imp in GRAPH[m] if imp.target in members]
    assert not cycles, "import cycles:\n" + "\n".join(lines)


def test_the_root_holds_only_the_public_api_errors_progress_and_the_demo() -> None:
    extra = sorted(
        p.name
        for p in PACKAGE_DIR.iterdir()
        if p.is_file() and p.name not in ROOT_FILES and not p.name.startswith(".")
    )
    assert not extra, (
        f"files at the root of {PACKAGE}/ beyond {sorted(ROOT_FILES)} (put them in a stage or "
        f"layer package): {extra}"
    )
    folders = sorted(
        p.name for p in PACKAGE_DIR.iterdir() if p.is_dir() and p.name != "__pycache__"
    )
    unknown = [f for f in folders if f not in (*STAGES, *LAYERS, "synth")]
    assert not unknown, f"packages of {PACKAGE}/ in no layer or stage: {unknown}"


def test_the_graph_is_read_from_the_real_tree() -> None:
    # the checks above pass on an empty graph; make sure the parse sees what is there
    by_importer = {imp.target for imp in GRAPH[f"{PACKAGE}.export.common"]}
    assert f"{PACKAGE}.store.workspace" in by_importer
    assert f"{PACKAGE}.errors" in by_importer
    # a relative import in a package __init__ resolves against the package itself
    assert f"{PACKAGE}.split.run" in {imp.target for imp in GRAPH[f"{PACKAGE}.split"]}
    # imports inside functions count
    assert f"{PACKAGE}.export.sharded" in {imp.target for imp in GRAPH[f"{PACKAGE}.export.run"]}


@pytest.mark.parametrize(
    ("module", "not_loaded"),
    [
        # other stages import the tags package for widths; its names load on first use
        ("maniwav_data.tags", ("zarr", "av", "cv2", "maniwav_data.store.workspace")),
        ("maniwav_data.tags.config", ("zarr", "av", "cv2", "numpy")),
        # opening a workspace needs the chapter layout of the media layer, not FFmpeg
        ("maniwav_data.store.workspace", ("av", "scipy", "pandas", "matplotlib")),
    ],
)
def test_importing_a_light_module_loads_no_heavy_one(module: str, not_loaded: tuple[str, ...]):
    code = f"import sys, {module}; print(','.join(m for m in {not_loaded!r} if m in sys.modules))"
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert done.stdout.strip() == "", f"importing {module} loaded {done.stdout.strip()}"


def test_no_module_below_the_top_imports_the_root_package() -> None:
    upward = [
        str(imp)
        for imports in GRAPH.values()
        for imp in imports
        if imp.target == PACKAGE and layer_of(imp.importer) != "top"
    ]
    assert not upward, "imports of the root package from below it:\n" + "\n".join(upward)
    # the check reads stubs too: the root's stub names every stage
    assert f"{PACKAGE}.store.workspace" in {imp.target for imp in GRAPH[PACKAGE]}


def test_every_module_imports_in_every_ordinary_form() -> None:
    """``import a.b.c as x``, ``from a.b import c`` and ``a.b.c`` reach the module, and the
    public names stay what they are documented to be whatever was imported before."""
    code = r"""
import importlib, sys, types
import maniwav_data
public = {name: getattr(maniwav_data, name) for name in maniwav_data.__all__}
bad, skipped = [], []
for name in sys.argv[1:]:
    try:
        importlib.import_module(name)
    except ImportError as error:  # an optional dependency this machine lacks
        if (getattr(error, "name", "") or "").startswith("maniwav_data"):
            raise
        skipped.append(name)
        continue
    head, _, leaf = name.rpartition(".")
    forms = {}
    try:
        exec(f"import {name} as x", forms)
        exec(f"from {head} import {leaf} as y" if head else f"import {name} as y", forms)
        exec(f"import {name}", forms)
        chained = eval(name, forms)
    except Exception as error:
        bad.append(f"{name}: {error!r}")
        continue
    if not (forms["x"] is forms["y"] is chained is sys.modules[name]):
        bad.append(f"{name}: another object than the module")
for name, value in public.items():
    if getattr(maniwav_data, name) is not value or isinstance(value, types.ModuleType):
        bad.append(f"maniwav_data.{name} is now {getattr(maniwav_data, name)!r}")
print(len(skipped), *bad, sep="\n")
"""
    names = list(MODULES)
    done = subprocess.run(
        [sys.executable, "-c", code, *names], capture_output=True, text=True, timeout=600
    )
    assert done.returncode == 0, done.stderr[-3000:]
    skipped, *bad = done.stdout.splitlines()
    assert not bad, "modules an ordinary import form does not reach:\n" + "\n".join(bad)
    assert int(skipped) < len(names) // 4  # the check ran on most of the tree
