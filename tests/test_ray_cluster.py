"""On a two-node Ray cluster made on this machine (``ray.cluster_utils.Cluster``, one CPU per
node, not a plain ``ray.init()``): the scoreboard gives the local run's CSV bytes, the tuner
with two plants per generation the local run's gains file, and points land on both nodes.

The cluster runs in a child process of its own, so that it never meets the tests' shared
local Ray instance (``conftest.ray_session``)."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("ray", reason="the ray extra is not installed (pip install -e '.[ray]')")
ROOT = Path(__file__).resolve().parent.parent

CHECK = r"""
import sys, time
from pathlib import Path
import ray
from ray.cluster_utils import Cluster
from armsim.executors import make_executor
from armsim.experiments import cli

out = Path(sys.argv[1])


def node_of(spec):
    import ray
    time.sleep(1.0)  # both points at once: one CPU per node, so one on each node
    return {"node": ray.get_runtime_context().get_node_id()}


cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 1})
cluster.add_node(num_cpus=1)
cluster.wait_for_nodes()
try:
    ray.init(address=cluster.address, log_to_driver=False)
    assert len([n for n in ray.nodes() if n["Alive"]]) == 2
    nodes = {r["node"] for _, r in make_executor("ray").run(node_of, [{"i": 0}, {"i": 1}])}
    print("nodes used:", len(nodes))
    assert len(nodes) == 2, nodes
    ray.shutdown()  # the commands connect by --address themselves, as a user's would
    board = ["--controllers", "pid", "pid2dof-tuned", "--seeds", "900", "--payloads", "0",
             "1.5", "--duration", "3", "--variants", "nominal", "friction-x2", "--no-figures"]
    ray_flags = ["--executor", "ray", "--address", cluster.address]
    assert cli.run([*board, "--out", str(out / "local")], "scoreboard.py") == 0
    assert cli.run([*board, *ray_flags, "--out", str(out / "ray")], "scoreboard.py") == 0
    tune = ["--controller", "pid", "--seeds", "113", "--payloads", "0.5", "1", "--duration",
            "2.5", "--maxiter", "2", "--popsize", "3", "--shards", "2", "--name", "mine", "--quiet"]
    assert cli.run([*tune, "--out", str(out / "local.json")], "tune_pid.py") == 0
    assert cli.run([*tune, *ray_flags, "--out", str(out / "ray.json")], "tune_pid.py") == 0
finally:
    if ray.is_initialized():
        ray.shutdown()
    cluster.shutdown()
"""


@pytest.mark.slow  # not in the Ray tests' xdist group: it shares nothing with them
def test_two_node_cluster_gives_the_local_bytes(tmp_path):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        [str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])])}
    done = subprocess.run([sys.executable, "-c", CHECK, str(tmp_path)], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    assert "nodes used: 2" in done.stdout
    for name in ("scoreboard.csv", "cases.csv"):
        local = (tmp_path / "local" / name).read_bytes()
        assert local and local == (tmp_path / "ray" / name).read_bytes(), name
    assert (tmp_path / "local.json").read_bytes() == (tmp_path / "ray.json").read_bytes()
