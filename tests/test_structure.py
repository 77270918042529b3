"""The package's structure: one namespace, every folder shipped, layers that only import down.

The layers, bottom to top (drawn from the imports of every module):

0. the core: ``fslab`` itself (camera model, run directory, TOML reader,
   checks, resources) and ``fslab.scenes``;
1. ``fslab.render`` (knows Mitsuba) and ``fslab.reconstruct`` (never imports
   the renderer, so it serves real camera images), side by side;
2. ``fslab.benchmarks`` (joins rendering and reconstruction);
3. ``fslab.cli`` (the command line, above every package it drives).
"""

from __future__ import annotations

import ast
import importlib.util
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from tests._namespace import PACKAGES, ROOT, modules

_LAYERS = {"fslab.render": 1, "fslab.reconstruct": 1, "fslab.benchmarks": 2, "fslab.cli": 3}


def _layer(module: str) -> tuple[int, str]:
    for prefix, rank in _LAYERS.items():
        if module == prefix or module.startswith(prefix + "."):
            return rank, prefix
    return 0, "fslab"


#: Calls that import the module their first argument names: ``importlib.import_module``,
#: ``__import__`` and ``lazy_loader.load``.
_IMPORT_CALLS = {"import_module", "__import__"}


def _called(node: ast.Call) -> str | None:
    """The module a call with a literal first argument imports, or None."""
    func = node.func
    name = func.id if isinstance(func, ast.Name) else (
        func.attr if isinstance(func, ast.Attribute) else None)
    lazy = (isinstance(func, ast.Attribute) and func.attr == "load"
            and isinstance(func.value, ast.Name) and func.value.id in {"lazy", "lazy_loader"})
    if (name in _IMPORT_CALLS or lazy) and node.args:
        first = node.args[0]
        if isinstance(first, ast.Constant) and isinstance(first.value, str):
            return first.value
    return None


def _imports(path: Path, module: str, names: frozenset[str] = frozenset()) -> set[str]:
    """What ``module`` (the file ``path``) imports of the namespace: its import statements,
    its calls that import a literal name (:func:`_called`), the stub ``__init__.pyi`` beside
    a package's ``__init__.py`` (``lazy_loader.attach_stub`` imports what it lists), and the
    strings in a tuple, list or set that are exactly the dotted name of one of ``names`` (a
    table of modules to import by name)."""
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    sources = [path]
    if path.name == "__init__.py" and path.with_suffix(".pyi").is_file():
        sources.append(path.with_suffix(".pyi"))
    found: set[str] = set()
    for source in sources:
        tree = ast.parse(source.read_text(), filename=str(source))
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                found.update(a.name for a in node.names)
            elif isinstance(node, ast.ImportFrom):
                base = importlib.util.resolve_name("." * node.level + (node.module or ""),
                                                   package)
                found.add(base)
                found.update(f"{base}.{a.name}" for a in node.names)
            elif isinstance(node, ast.Call) and (called := _called(node)) is not None:
                found.add(called)
            elif isinstance(node, ast.Tuple | ast.List | ast.Set):
                # dotted names only: a bare "fslab" is the command's name in argv lists
                found.update(e.value for e in node.elts if isinstance(e, ast.Constant)
                             and isinstance(e.value, str) and "." in e.value
                             and e.value in names)
    return {m for m in found if m == "fslab" or m.startswith("fslab.")}


def test_every_package_folder_is_listed_in_pyproject() -> None:
    expected = {name for name, path in modules().items() if path.name == "__init__.py"}
    assert expected == set(PACKAGES), (
        "pyproject.toml [tool.setuptools] packages must list exactly the package folders: "
        f"missing {sorted(expected - set(PACKAGES))}, stale {sorted(set(PACKAGES) - expected)}"
    )


#: Upward imports that the tree still has, each with its reason, to be removed (and then
#: from here); none today.
_KNOWN_UPWARD: set[str] = set()


def _upward(found: dict[str, Path]) -> list[tuple[str, str]]:
    """Every import ``(module, imported)`` of ``found``'s modules that does not point down."""
    names = frozenset(found)
    upward = []
    for name, path in sorted(found.items()):
        if name.endswith("__main__"):
            continue  # `python -m` entry points sit above everything by definition
        rank, layer = _layer(name)
        for imported in sorted(_imports(path, name, names)):
            irank, ilayer = _layer(imported)
            if irank > rank or (irank == rank and ilayer != layer):
                upward.append((name, imported))
    return upward


def test_layers_only_import_downward() -> None:
    found = modules()
    assert len(found) > 50  # the walk found the namespace
    upward = [f"{name} ({_layer(name)[1]}) imports {imported} ({_layer(imported)[1]})"
              for name, imported in _upward(found)
              if f"{name} imports {imported}" not in _KNOWN_UPWARD]
    assert not upward, "imports that do not point down:\n" + "\n".join(upward)


def test_the_layer_test_sees_imports_by_name(tmp_path: Path) -> None:
    """An upward import through importlib, ``__import__``, ``lazy_loader``, a lazy stub or a
    table of module names fails the layer test as an import statement does."""
    ways = {
        "by_importlib": 'import importlib\nimportlib.import_module("fslab.cli.app")\n',
        "by_dunder": '__import__("fslab.benchmarks.suite")\n',
        "by_lazy": 'import lazy_loader as lazy\nlazy.load("fslab.render.scene")\n',
        "by_table": 'STARTUP = ("fslab.camera", "fslab.cli.app")\n',
        "peer": 'import importlib\nimportlib.import_module("openpiv")\n',
    }
    found: dict[str, Path] = {"fslab.cli.app": tmp_path / "app.py",
                              "fslab.camera": tmp_path / "camera.py"}
    for stem, code in ways.items():
        (tmp_path / f"{stem}.py").write_text(code)
        found[f"fslab.{stem}"] = tmp_path / f"{stem}.py"
    stub = tmp_path / "pkg"
    stub.mkdir()
    (stub / "__init__.py").write_text("")
    (stub / "__init__.pyi").write_text("from fslab.benchmarks.cases import run_case\n")
    found["fslab.pkg"] = stub / "__init__.py"
    for p in ("app", "camera"):
        (tmp_path / f"{p}.py").write_text("")
    upward = {name for name, _ in _upward(found)}
    assert upward == {"fslab.by_importlib", "fslab.by_dunder", "fslab.by_lazy", "fslab.by_table",
                      "fslab.pkg"}


#: The modules over 600 lines, and what each holds (docs/architecture.md, "Rules of the
#: house"); a module that grows past 600 lines is split by topic or named here.
_LONG_MODULES = {
    "fslab.reconstruct.piv": "one algorithm: the multi-pass PIV",
    "fslab.sections": "every plain-data scene section",
    "fslab.reconstruct.labimport": "a lab's images into a run",
    "fslab.reconstruct.fsss_run": "the FS-SS method at the run directory",
    "fslab.reconstruct.stereo_run": "the Stereo-PIV-SS method at the run directory",
    "fslab.reconstruct.fcd": "one algorithm: Fourier demodulation of a checkerboard",
    "fslab.reconstruct.calibration.calibrate": "the calibration of one camera",
}

#: The modules that draw with matplotlib (docs/architecture.md); ``fsss_run`` takes only
#: ``matplotlib.path``, for geometry.
_DRAWING = {
    "fslab.reconstruct.figures", "fslab.reconstruct.stereo_run",
    "fslab.benchmarks.report.figures", "fslab.benchmarks.report.budget_figures",
    "fslab.benchmarks.report.studies", "fslab.benchmarks.report.cost_figures",
}
_GEOMETRY = {"matplotlib.path"}


def test_a_module_over_600_lines_is_a_listed_one() -> None:
    long = {name: n for name, path in modules().items()
            if (n := len(path.read_text().splitlines())) > 600}
    assert set(long) <= set(_LONG_MODULES), (
        "modules over 600 lines that docs/architecture.md does not list: "
        + ", ".join(f"{name} ({n})" for name, n in sorted(long.items())
                    if name not in _LONG_MODULES))


def _matplotlib(path: Path) -> set[str]:
    """The matplotlib modules ``path`` imports (a statement or a literal name)."""
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            found.add(node.module)
        elif isinstance(node, ast.Call) and (called := _called(node)) is not None:
            found.add(called)
    return {m for m in found if m == "matplotlib" or m.startswith("matplotlib.")}


def test_matplotlib_draws_only_in_the_figure_modules(tmp_path: Path) -> None:
    drawing = {name for name, path in modules().items() if _matplotlib(path) - _GEOMETRY}
    assert drawing == _DRAWING, (
        f"draw outside the figure modules: {sorted(drawing - _DRAWING)}; "
        f"listed but no longer drawing: {sorted(_DRAWING - drawing)}")
    # the check sees each way of importing it
    for code in ("import matplotlib.pyplot as plt\n", "from matplotlib.figure import Figure\n",
                 'import importlib\nimportlib.import_module("matplotlib.pyplot")\n'):
        (tmp_path / "m.py").write_text(code)
        assert _matplotlib(tmp_path / "m.py") - _GEOMETRY, code


def test_stereo_and_fsss_share_code_through_common_modules() -> None:
    """Neither method imports the other: what both use lives in a module of its own."""
    found = modules()
    pairs = []
    for name, path in found.items():
        leaf = name.rsplit(".", 1)[-1]
        for imported in _imports(path, name):
            ileaf = imported.rsplit(".", 1)[-1]
            if ({leaf.split("_")[0], ileaf.split("_")[0]} == {"stereo", "fsss"}
                    and imported in found):
                pairs.append(f"{name} imports {imported}")
    assert not pairs, pairs


def test_bare_folder_names_are_not_importable_from_elsewhere(tmp_path: Path) -> None:
    """Outside the source tree only ``fslab`` is importable (no top-level ``render`` etc.)."""
    code = ("import importlib.util as u; "
            "print([n for n in ('render', 'reconstruct', 'benchmarks', 'scenes') "
            "if u.find_spec(n) is not None])")
    res = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True,
                         text=True, check=True)
    assert res.stdout.strip() == "[]"


@pytest.fixture(scope="module")
def wheel(tmp_path_factory: pytest.TempPathFactory) -> zipfile.ZipFile:
    out = tmp_path_factory.mktemp("wheel")
    subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps",
                    "--no-build-isolation", "-w", str(out), str(ROOT)], check=True,
                   capture_output=True)
    (whl,) = out.glob("fslab-*.whl")
    return zipfile.ZipFile(whl)


def test_wheel_is_one_namespace_with_its_data(wheel: zipfile.ZipFile) -> None:
    names = wheel.namelist()
    tops = {n.split("/")[0] for n in names}
    assert {t for t in tops if not t.endswith(".dist-info")} == {"fslab"}
    shipped = {n.removeprefix("fslab/") for n in names if not n.endswith(".py")}
    scenes = {f"scenes/{p.name}" for p in (ROOT / "scenes").glob("*.toml")}
    sweeps = {f"benchmarks/sweeps/{p.name}" for p in (ROOT / "benchmarks/sweeps").glob("*.toml")}
    budgets = {f"benchmarks/budgets/{p.name}"
               for p in (ROOT / "benchmarks/budgets").glob("*.toml")}
    assert budgets and scenes | sweeps | budgets | {"benchmarks/thresholds.toml"} <= shipped
    # the typing marker and the stubs the lazy public names are read from
    assert {"py.typed", "reconstruct/__init__.pyi", "render/__init__.pyi"} <= shipped
    assert not any("results/" in n or "tests/" in n for n in names)
    assert any(n.endswith("licenses/LICENSE") for n in names)
