"""The layers import one way: arm_models -> armsim (plant) -> controllers (laws) ->
armsim.experiments -> scripts. Checked on the source (every import statement, also inside
functions), so a new import that crosses a layer fails here."""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PLANT = [p for p in (ROOT / "armsim").rglob("*.py") if "experiments" not in p.parts]
EXPERIMENTS = list((ROOT / "armsim" / "experiments").rglob("*.py"))
CONTROLLERS = list((ROOT / "controllers").rglob("*.py"))


def imported(path: Path) -> set[str]:
    names = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
    return names


def offenders(files, banned: tuple[str, ...]) -> list[str]:
    return [f"{p.relative_to(ROOT)}: {m}" for p in files for m in sorted(imported(p))
            if any(m == b or m.startswith(b + ".") for b in banned)]


def test_the_plant_imports_neither_controllers_nor_experiments():
    assert PLANT and not offenders(PLANT, ("controllers", "armsim.experiments"))


def test_experiments_reach_controllers_only_through_the_registry():
    assert EXPERIMENTS and not offenders(EXPERIMENTS, ("controllers",))


def test_controllers_import_no_orchestration_plots_video_or_pools():
    banned = ("armsim.experiments", "matplotlib", "imageio", "concurrent.futures",
              "multiprocessing", "ray", "subprocess")
    assert CONTROLLERS and not offenders(CONTROLLERS, banned)


@pytest.mark.parametrize("name", ["pid", "voltage", "ann-mrc", "pid2dof", "rl", "ann"])
def test_every_registered_controller_resolves(name):
    from armsim.experiments import registry

    c = registry.make_controller(name, 1e-3, 24.0)
    assert abs(c.compute(0.0, 0.1, 0.0)) <= 24.0
