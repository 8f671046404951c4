"""A controller from outside the package, exactly as docs/controllers.md prints it, runs
through run_arm.py and an evaluation; the registry finds it by entry point."""

import json
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def readme_example() -> tuple[str, list[str]]:
    """The docs' plug-in controller (its python block) and the commands shown with it."""
    text = (ROOT / "docs" / "controllers.md").read_text()
    section = text.split("## Your own controller", 1)[1].split("\n## ", 1)[0]
    code = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    commands = re.search(r"```bash\n(.*?)```", section, re.S).group(1).strip().splitlines()
    return code, commands


def test_the_docs_controller_runs_as_printed(tmp_path, armsim_run, monkeypatch):
    code, commands = readme_example()
    (tmp_path / "my_controller.py").write_text(code)
    run_arm = next(c for c in commands if "run_arm.py" in c)
    args = run_arm.split()[2:]  # after "python scripts/run_arm.py"
    monkeypatch.chdir(tmp_path)
    rc, _, err = armsim_run("run_arm.py", *args, "--duration", "3", "--no-video", "--out",
                            tmp_path / "out")
    assert rc == 0, err
    metrics = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert metrics["SteadyStateError"] < 0.02  # it does control the arm
    man = json.loads((tmp_path / "out" / "manifest.json").read_text())
    assert man["config"]["controller"] == "my_controller.py:PDGravity"
    assert man["controller"]["name"] == "pd-gravity"


def test_a_plugin_runs_in_an_evaluation_batched(tmp_path, armsim_run, monkeypatch):
    code, _ = readme_example()
    (tmp_path / "my_controller.py").write_text(code)
    monkeypatch.chdir(tmp_path)
    rc, _, err = armsim_run("eval_load.py", "--controllers", "pid", "my_controller.py:PDGravity",
                            "--payloads", "0", "1", "--grid-duration", "2", "--change-duration",
                            "3", "--pick-up", "1", "1", "--drop-at", "2", "--no-video", "--out",
                            tmp_path / "load")
    assert rc == 0, err
    rows = json.loads((tmp_path / "load" / "payload_grid.json").read_text())
    assert [r["controller"] for r in rows] == ["pid", "pid", "pd-gravity", "pd-gravity"]  # its name


def test_the_registry_builds_a_plugin_for_many_arms(tmp_path):
    from controllers import registry

    code, _ = readme_example()
    path = tmp_path / "my_controller.py"
    path.write_text(code)
    name = f"{path}:PDGravity"
    assert "kp" in registry.options_of(name)
    c = registry.make_controller(name, 1e-3, 24.0, n_arms=3, options={"kp": 10.0})
    c.reset()
    out = c.compute(0.0, [0.1, 0.2, 0.3], [0.0, 0.0, 0.0])
    assert len(out) == 3 and out[2] > out[0] > 0


def test_the_docs_step_api_example_runs():
    text = (ROOT / "docs" / "plant.md").read_text()
    section = text.split("## The plant in a loop of your own", 1)[1]
    code = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    scope: dict = {}
    exec(compile(code, "plant.md", "exec"), scope)  # noqa: S102 - the docs' own example
    obs = scope["obs"]
    assert obs.time_s == 2.0 and 0.3 < obs.angle_rad < 0.5  # P-only: below 0.5 rad (gravity)
