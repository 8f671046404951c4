"""scripts/bench.py runs end to end on tiny sizes: the threads scaling table and the peer rows
(or the note that gym-electric-motor is not installed)."""

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_bench_scaling_and_peers_tables(tmp_path):
    out = tmp_path / "bench"  # a results folder, as for every script
    p = subprocess.run([sys.executable, str(ROOT / "scripts" / "bench.py"), "--only",
                        "scaling", "peers", "--steps", "1000", "--repeats", "1",
                        "--scaling-sizes", "4", "10", "--threads", "2", "--out", str(out)],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    results = json.loads((out / "bench.json").read_text())["results"]
    for n in (4, 10):
        for t in (1, 2):
            assert results[f"scaling: batched PID, N={n}, {t} thread(s)"]["value"] > 0
        assert results[f"scaling: speed-up, N={n}, 2 threads / 1 thread"]["unit"] == "ratio"
        assert results[f"scaling: batched PID, N={n}, 2 worker processes"]["value"] > 0
        assert results[f"scaling: speed-up, N={n}, 2 worker processes / 1 thread"]["unit"] \
            == "ratio"
    # the ceiling at the first size: two independent processes against one
    ceiling = results["ceiling: N=4, 2 independent processes / 1 (summed arm-steps/s)"]
    assert 0 < ceiling["value"] < 4  # at most two cores' worth, with timing noise
    share = results["scaling: N=4, 2 threads' speed-up / the 2-process ceiling"]
    speedup = results["scaling: speed-up, N=4, 2 threads / 1 thread"]["value"]
    assert share["value"] == speedup / ceiling["value"]
    assert "ceiling: N=10" not in p.stdout
    assert "| scaling: batched PID, N=10, 2 thread(s) |" in p.stdout
    if importlib.util.find_spec("gym_electric_motor") is None:
        assert "gym-electric-motor is not installed" in p.stdout
    else:
        assert results["ours / gym-electric-motor, simulated time"]["value"] > 0
    # the folder carries its manifest, so the documented command can replace it
    assert json.loads((out / "manifest.json").read_text())["config"]["only"] == ["scaling",
                                                                                "peers"]
    again = subprocess.run([sys.executable, str(ROOT / "scripts" / "bench.py"), "--only",
                            "peers", "--steps", "1000", "--repeats", "1", "--out", str(out),
                            "--overwrite"], capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr
