"""Claims the docs make about the commands, checked: excite.py leaves a manifest as every
command does; the glossary defines the words the tables use and the README links it; no page
speaks of issues; the identification example's heading names the seed its body shows; the
README's run time comes from the shipped bench."""

import json
import re
from pathlib import Path

from armsim.experiments import cli
from armsim.experiments.report import run_time

ROOT = Path(__file__).resolve().parent.parent
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]


def test_excite_leaves_a_manifest_with_its_command(tmp_path):
    out = tmp_path / "plan.csv"
    assert cli.run(["--out", str(out), "--duration", "2", "--seed", "4"], "excite.py") == 0
    man = json.loads((tmp_path / "plan-manifest.json").read_text())
    assert man["command"] == "python scripts/excite.py --duration 2 --seed 4"
    assert man["config"]["excitation"]["seed"] == 4 and "git_commit" in man
    assert man["files"] == ["plan.csv"]
    assert cli.run(["--out", str(out), "--duration", "2"], "excite.py") == 2  # exists now


def test_the_glossary_defines_the_tables_words_and_the_readme_links_it():
    text = (ROOT / "docs" / "glossary.md").read_text()
    terms = [m.group(1) for m in re.finditer(r"^\| ([^|]+?) \|", text, re.M)][2:]
    for word in ("ctff", "feedback-error learning", "reference model", "ReferenceModelMSE",
                 "seen / unseen variant"):
        assert any(word in t for t in terms), word
    assert "(docs/glossary.md)" in (ROOT / "README.md").read_text()


def test_no_page_speaks_of_issues():
    for path in DOCS:
        assert not re.search(r"\bissue(s|'s)?\b", path.read_text(), re.I), path.name


def test_the_identification_example_shows_the_seed_it_names():
    text = (ROOT / "docs" / "identification.md").read_text()
    section = text.split("## An example", 1)[1].split("\n## ", 1)[0]
    heading = re.search(r"--seed (\d+)", section.splitlines()[0]).group(1)
    body = re.findall(r"--seed (\d+)", "\n".join(section.splitlines()[1:]))
    assert body and set(body) == {heading}


def test_the_readme_run_time_is_the_bench_s():
    line = run_time()
    assert line in (ROOT / "README.md").read_text()
    seconds = float(re.search(r"about (\d+) s of work", line).group(1))
    assert 2 <= seconds <= 30 and "half a minute" not in (ROOT / "README.md").read_text()
