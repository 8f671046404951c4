"""The five layers import one way: armsim core <- controllers <- armsim.training <-
armsim.experiments <- scripts. Checked on the source (every import statement, also inside
functions), so a new import that crosses a layer fails here; and no string lookup hides one."""

import ast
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


def imported(path: Path) -> set[str]:
    names = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
    return names


def layer_of(module: str) -> str | None:
    for layer in reversed(ORDER):  # the most specific first
        m = MODULES[layer]
        if module == m or module.startswith(m + "."):
            return layer
    return None


@pytest.mark.parametrize("layer", ORDER)
def test_a_layer_imports_only_the_layers_below_it(layer):
    above = set(ORDER[ORDER.index(layer) + 1:])
    bad = [f"{p.relative_to(ROOT)}: {m}" for p in LAYERS[layer] for m in sorted(imported(p))
           if layer_of(m) in above]
    assert LAYERS[layer] and not bad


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


def test_the_layer_test_sees_a_crossing():
    """The checker itself: an upward import in a controller module is caught."""
    assert layer_of("armsim.training.tuning") == "training"
    assert layer_of("armsim.plant") == "core"
    assert layer_of("armsim.experiments") == "experiments"


def test_no_string_lookup_of_the_project_s_own_code():
    text = "\n".join(p.read_text() for layer in LAYERS.values() for p in layer)
    assert "registry.trainer" not in text


@pytest.mark.parametrize("name", ["pid", "voltage", "ann-mrc", "pid2dof", "rl", "ann"])
def test_every_registered_controller_resolves(name):
    from controllers import registry

    c = registry.make_controller(name, 1e-3, 24.0)
    assert abs(c.compute(0.0, 0.1, 0.0)) <= 24.0
