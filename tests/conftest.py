import os
import sys
from pathlib import Path

if not os.environ.get("MUJOCO_GL", "").strip():
    os.environ["MUJOCO_GL"] = "egl"
ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import pytest  # noqa: E402


@pytest.fixture
def armsim_run(capsys):
    """Run a command line in this process: ``armsim_run("run_arm.py", "--payload", 1)`` ->
    (exit code, stdout, stderr)."""
    from armsim.experiments import cli

    def call(prog: str, *argv):
        capsys.readouterr()
        code = cli.run([str(a) for a in argv], prog)
        out = capsys.readouterr()
        return code, out.out, out.err

    return call


@pytest.fixture(scope="session")
def ray_session():
    """One local Ray instance for every test that needs Ray (Ray's start takes seconds); they
    share the xdist group "sweep", so one worker runs them all. Executors given it use it and
    leave it running."""
    ray = pytest.importorskip("ray", reason="the ray extra is not installed "
                                            "(pip install -e '.[ray]')")
    started = not ray.is_initialized()
    if started:
        ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield ray
    if started:
        ray.shutdown()
