"""The five layers import one way: armsim core <- controllers <- armsim.training <-
armsim.experiments <- scripts. Checked on the source: every import statement (also inside
functions), every string import (``importlib.import_module("...")``, ``__import__``) and
every entry-point string ``"package.module:Attr"`` the code holds, so a new import that crosses
a layer fails here, by statement or by string; pyproject's entry points name real objects."""

import ast
import re
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
LAYERS = {  # layer -> its files
    "core": [p for p in (ROOT / "armsim").rglob("*.py")
             if not {"experiments", "training"} & set(p.relative_to(ROOT).parts)],
    "controllers": list((ROOT / "controllers").rglob("*.py")),
    "training": list((ROOT / "armsim" / "training").rglob("*.py")),
    "experiments": list((ROOT / "armsim" / "experiments").rglob("*.py")),
}
MODULES = {"core": "armsim", "controllers": "controllers", "training": "armsim.training",
           "experiments": "armsim.experiments"}
ORDER = list(LAYERS)
ENTRY_POINT = re.compile(r"([A-Za-z_]\w*(?:\.[A-Za-z_]\w*)*):([A-Za-z_]\w*(?:\.[A-Za-z_]\w*)*)")
IMPORTERS = {"import_module", "__import__"}


def _string_import(node: ast.Call) -> str | None:
    """The module an ``import_module("...")`` / ``__import__("...")`` call names: its text, or
    an f-string's constant head up to its last dot (``f"armsim.envs.{name}"``)."""
    f = node.func
    name = f.attr if isinstance(f, ast.Attribute) else getattr(f, "id", None)
    if name not in IMPORTERS or not node.args:
        return None
    arg = node.args[0]
    if isinstance(arg, ast.Constant) and isinstance(arg.value, str):
        return arg.value
    if isinstance(arg, ast.JoinedStr) and arg.values and isinstance(arg.values[0], ast.Constant):
        return arg.values[0].value.rpartition(".")[0] or None
    return None


def imported(path: Path) -> set[str]:
    """Every module ``path`` imports: by statement, by ``import_module``/``__import__`` and by
    an entry-point string ``"package.module:Attr"`` naming one of the project's modules."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
        elif isinstance(node, ast.Call) and (m := _string_import(node)):
            names.add(m)
        elif isinstance(node, ast.Constant) and isinstance(node.value, str):
            hit = ENTRY_POINT.fullmatch(node.value)
            if hit and layer_of(hit.group(1)):
                names.add(hit.group(1))
    return names


def layer_of(module: str) -> str | None:
    for layer in reversed(ORDER):  # the most specific first
        m = MODULES[layer]
        if module == m or module.startswith(m + "."):
            return layer
    return None


def crossings(layer: str, paths) -> list[str]:
    """``path: module`` for every import in ``paths`` (files of ``layer``) of a layer above."""
    above = set(ORDER[ORDER.index(layer) + 1:])
    return [f"{p}: {m}" for p in paths for m in sorted(imported(p)) if layer_of(m) in above]


@pytest.mark.parametrize("layer", ORDER)
def test_a_layer_imports_only_the_layers_below_it(layer):
    assert LAYERS[layer] and not crossings(layer, LAYERS[layer])


def test_controllers_import_no_orchestration_plots_video_or_pools():
    """No plots, video, pools or processes in the control laws; the one process a controller
    may start is the C compiler of the C-in-the-loop controller (controllers/cloop.py), which
    lives beside the code generator it compiles."""
    banned = ("matplotlib", "imageio", "concurrent.futures", "multiprocessing", "ray",
              "subprocess")
    allowed = {("controllers/cloop.py", "subprocess")}
    bad = [f"{p.relative_to(ROOT)}: {m}" for p in LAYERS["controllers"]
           for m in sorted(imported(p)) if any(m == b or m.startswith(b + ".") for b in banned)
           and (str(p.relative_to(ROOT)), m) not in allowed]
    assert not bad


@pytest.mark.parametrize("line", [
    "from armsim.training.tuning import tune_gains",
    "import armsim.experiments.cli",
    "def f():\n    import importlib\n    return importlib.import_module('armsim.training.ann')",
    "import importlib\nm = importlib.import_module(f'armsim.experiments.commands.{1}')",
    "m = __import__('armsim.experiments')",
    "ENTRY = 'armsim.training.tuning:tune_gains'",
])
def test_the_layer_test_catches_a_crossing(tmp_path, line):
    """The checker itself, given a controller module that crosses upward (by statement, by
    string import, by entry-point string), reports it; the same file without it passes."""
    bad = tmp_path / "crossing.py"
    bad.write_text(f"x = 'tab:red'\n{line}\n")
    assert [c.split(": ")[0] for c in crossings("controllers", [bad])] == [str(bad)]
    good = tmp_path / "clean.py"
    good.write_text("import numpy\nimport armsim.plant\nENTRY = 'controllers.pid:PID'\n")
    assert crossings("controllers", [good]) == []
    assert crossings("experiments", [bad]) == []  # nothing above the experiments here


def test_pyproject_entry_points_name_real_objects():
    """Every entry point pyproject declares (console scripts, plug-in groups) names a module
    of the project's own files that defines the attribute."""
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    groups = {"scripts": project.get("scripts", {}), **project.get("entry-points", {})}
    targets = [t for g in groups.values() for t in g.values()]
    assert targets
    for target in targets:
        hit = ENTRY_POINT.fullmatch(target)
        assert hit and layer_of(hit.group(1)), target
        base = ROOT.joinpath(*hit.group(1).split("."))
        path = base.with_suffix(".py") if base.with_suffix(".py").exists() else base / "__init__.py"
        tree = ast.parse(path.read_text())
        defined = {n.name for n in tree.body if isinstance(n, ast.FunctionDef | ast.ClassDef)}
        defined |= {t.id for n in tree.body if isinstance(n, ast.Assign) for t in n.targets
                    if isinstance(t, ast.Name)}
        assert hit.group(2).split(".")[0] in defined, target


def test_no_string_lookup_of_the_project_s_own_code():
    text = "\n".join(p.read_text() for layer in LAYERS.values() for p in layer)
    assert "registry.trainer" not in text


@pytest.mark.parametrize("name", ["pid", "voltage", "ann-mrc", "pid2dof", "rl", "ann"])
def test_every_registered_controller_resolves(name):
    from controllers import registry

    c = registry.make_controller(name, 1e-3, 24.0)
    assert abs(c.compute(0.0, 0.1, 0.0)) <= 24.0
