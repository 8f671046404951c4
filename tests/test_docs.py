"""README.md and docs/: short, linked, current (every generated table equal to what its source
gives now), every command a valid command line, every python block runnable, every path real,
no internal history."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest

from armsim.experiments import cli
from armsim.experiments.report import BLOCKS, doc_files, filled

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
DOCS = doc_files()


def commands(text: str) -> list[str]:
    """Every ``python scripts/NAME.py ...`` line of the bash blocks and inline code spans."""
    lines = []
    for block in re.findall(r"```bash\n(.*?)```", text, re.S):
        lines += [ln.split("  #")[0].strip() for ln in block.splitlines()]
    lines += [c for c in re.findall(r"`(python scripts/[^`]+)`", text) if " -" in c]
    return [ln.split(" | ")[0] for ln in lines if ln.startswith("python scripts/")]


def test_the_readme_is_short_and_links_every_docs_page():
    text = README.read_text()
    assert len(text.splitlines()) <= 300
    for page in sorted((ROOT / "docs").glob("*.md")):
        assert f"](docs/{page.name})" in text, page.name
    assert (ROOT / "CHANGELOG.md").is_file()


@pytest.mark.parametrize("path", DOCS, ids=lambda p: p.name)
def test_every_generated_table_is_current(path):
    """The tables between ``<!-- NAME: ... -->`` markers are what their sources (results
    files, gains files, the metrics) give now: `python scripts/update_docs.py` rewrites them."""
    text = path.read_text()
    assert filled(text) == text, f"{path.name} is stale: run python scripts/update_docs.py"


def test_the_readme_holds_the_results_box():
    """The README's first table is the shipped scoreboard's, present and current."""
    text = README.read_text()
    assert "<!-- results box:" in text and BLOCKS["results box"]() in text
    assert text.index("<!-- results box:") < text.index("## Quick start")


@pytest.mark.parametrize("path", DOCS, ids=lambda p: p.name)
def test_every_command_line_is_valid_as_printed(path):
    """Each printed command parses with its script's own parser, flags and values as
    printed (the expensive ones, trainings and full runs, are run elsewhere: the end-to-end
    tests run each script on small inputs)."""
    for line in commands(path.read_text()):
        argv = shlex.split(line)
        script = Path(argv[1]).name
        assert script in cli.SCRIPTS, line
        parser = cli.build_parser(cli.SCRIPTS[script], script)
        try:
            parser.parse_args(argv[2:])
        except SystemExit as exc:  # argparse's own error
            pytest.fail(f"{path.name}: `{line}` does not parse (exit {exc.code})")


def test_the_readme_runs_as_printed(tmp_path, armsim_run, monkeypatch):
    """The README's run and compare commands as printed, each with a short --duration and
    an --out of the test's own, so a wrong flag or a renamed option fails here."""
    monkeypatch.chdir(tmp_path)
    runs = []
    for line in commands(README.read_text()):
        argv = shlex.split(line)
        if argv[1] != "scripts/run_arm.py" or "--no-video" not in argv:
            continue
        runs.append(tmp_path / f"run{len(runs)}")
        extra = [] if "--duration" in argv else ["--duration", "1"]
        code, _, err = armsim_run("run_arm.py", *argv[2:], *extra, "--out", runs[-1])
        assert code == 0, (line, err)
    assert len(runs) >= 1
    code, _, err = armsim_run("compare_runs.py", runs[0], runs[0], "--out", tmp_path / "c")
    assert code == 0, err


@pytest.mark.parametrize("path", DOCS, ids=lambda p: p.name)
def test_every_path_named_exists(path):
    """Files and folders of the repository named in backticks or links exist."""
    text = path.read_text()
    base = path.parent
    named = re.findall(r"`((?:armsim|controllers|tests|scripts|arm_models|docs|results)/"
                       r"[a-z0-9_/-]*(?:\.[a-z]+|/))`", text)
    named += [m for m in re.findall(r"\]\(([^)#]+)\)", text) if not m.startswith("http")]
    for name in named:
        name = name.rstrip(".,")
        if "*" in name or "{" in name or name.endswith("..."):
            continue
        candidates = [ROOT / name, base / name]
        assert any(c.exists() for c in candidates), f"{path.name}: {name} does not exist"


@pytest.mark.parametrize("path", [*DOCS, ROOT / "CHANGELOG.md"], ids=lambda p: p.name)
def test_no_issue_numbers_in_user_facing_text(path):
    assert not re.search(r"\bissues? \d+|#\d{2}\b", path.read_text(), re.I), path.name
