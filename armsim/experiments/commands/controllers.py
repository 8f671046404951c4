"""Every controller name you can type: its family, its artifact and the command that made it.

    armsim controllers
    python scripts/list_controllers.py --csv

A name is a registered controller (its law in code; ann, ann-adaptive, ann-mrc and rl read a
shipped checkpoint or policy), a shipped gains file (a tuner's output: a family and its
options), ``c:NAME`` (NAME exported to C and compiled; only the exportable ones), or a
plug-in found under the entry-point group ``armsim.controllers``. Also accepted anywhere a
name is: a gains file path ``FILE.json`` and ``file.py:Class`` (docs/controllers.md).
"""

from __future__ import annotations

import argparse


def arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--csv", action="store_true", help="comma-separated values instead of a "
                                                      "markdown table")


def main(args) -> int:
    import csv
    import sys

    from armsim.results import markdown_table
    from controllers import registry

    rows = [{"name": r["name"], "family": r["family"],
             "artifact": r["artifact"] or "none (its defaults are in the code)",
             "made by": r["made_by"] or ("" if not r["artifact"] or r["name"].startswith(
                 registry.COMPILED_PREFIX) else "(not recorded in the file)"),
             "exports to C": "yes" if r["exportable"] else "no"}
            for r in registry.catalogue()]
    if args.csv:
        w = csv.DictWriter(sys.stdout, fieldnames=list(rows[0]), lineterminator="\n")
        w.writeheader()
        w.writerows(rows)
    else:
        print(markdown_table(rows))
    return 0
