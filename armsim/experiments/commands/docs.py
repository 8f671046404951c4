"""Write the generated tables of README.md and docs/*.md anew from their sources.

    python scripts/update_docs.py            # rewrite every stale table
    python scripts/update_docs.py --check    # exit 1 if any table is stale, change nothing

A generated table sits between ``<!-- NAME: ... -->`` and ``<!-- /NAME -->``: the results box
(from ``results/scoreboard``, written by ``python scripts/scoreboard.py --out
results/scoreboard --overwrite``), the tuned gains (from ``controllers/gains/*.json``) and the
metrics (from ``armsim.metrics``). No figure in them is copied by hand.
"""

from __future__ import annotations

import argparse


def arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--check", action="store_true",
                   help="only say which files are stale (exit 1 if any), write nothing")
    p.add_argument("--rank-by-metric", action="store_true",
                   help="the results box ranks each family by the metric alone (default: a "
                        "controller that limit-cycles on an unseen variant is passed over)")


def main(args) -> int:
    from armsim.errors import UserError, cut
    from armsim.experiments.report import RESULTS, doc_files, filled
    from armsim.io import atomic_write_text

    stale = []
    for path in doc_files():
        text = path.read_text()
        try:
            new = filled(text, args.rank_by_metric)
        except UserError:
            raise
        except (KeyError, TypeError, IndexError, AttributeError, ValueError) as exc:
            raise UserError(f"{path.name}: a table's source under {cut(RESULTS)} is not as "
                            f"its writer leaves it ({type(exc).__name__}: {cut(exc, 80)}); "
                            f"rewrite it with its command") from None
        if new != text:
            stale.append(path)
            if not args.check:
                atomic_write_text(path, new)
    names = ", ".join(p.name for p in stale) or "none"
    print(f"{'stale' if args.check else 'rewritten'}: {names}")
    return 1 if args.check and stale else 0
