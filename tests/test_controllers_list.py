"""``armsim controllers``: every name a user can type, with its family, its artifact and the
command that made it."""

import csv
import io

from controllers import codegen, registry


def test_the_list_holds_every_name_and_each_artifact_s_command(armsim_run):
    rc, out, err = armsim_run("armsim", "controllers", "--csv")
    assert rc == 0 and not err
    rows = {r["name"]: r for r in csv.DictReader(io.StringIO(out))}
    typed = registry.choices() + [f"c:{n}" for n in codegen.EXPORTABLE]
    assert set(typed) <= set(rows)
    for name in rows:  # each listed name builds a controller
        registry.choice(name)
    assert rows["ann"]["artifact"] == "controllers/ann/checkpoints/default.json"
    assert rows["ann"]["made by"].startswith("python scripts/train_ann.py")
    assert rows["pid-tuned"]["family"] == "pid"
    assert rows["pid-tuned"]["made by"] == ("python scripts/tune_pid.py --controller pid "
                                            "--name pid-tuned --out "
                                            "controllers/gains/pid-tuned.json --overwrite")
    assert rows["ctff-adaptive-tuned"]["exports to C"] == "yes"
    assert rows["c:ctff-adaptive-tuned"]["exports to C"] == "yes"
    assert rows["rl"]["exports to C"] == "no"
    assert rows["c:pid2dof-ff-tuned"]["exports to C"] == "yes"


def test_the_markdown_table_and_the_script(armsim_run):
    rc, out, _ = armsim_run("list_controllers.py")
    assert rc == 0 and out.startswith("| name | family | artifact | made by | exports to C |")
    assert len(out.strip().splitlines()) == 2 + len(registry.catalogue())
