"""README parameter tables generated from the nodes' ParamSpecs, so the docs cannot drift.

``python -m lff_bringup.params.docs --write`` rewrites every block between
``<!-- params:NODE -->`` and ``<!-- /params:NODE -->`` in README.md; ``--check`` exits 1 when the README
is out of date (the test suite runs the check).
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

from lff_common.paramspec import markdown_table

from ..config import NODE_SPECS

__all__ = ["README", "render", "main"]

README = Path(__file__).resolve().parents[3] / "README.md"


def render(text: str) -> str:
    """``text`` with every parameter block regenerated."""
    for node, specs in NODE_SPECS.items():
        pattern = re.compile(rf"(<!-- params:{node} -->\n).*?(<!-- /params:{node} -->)", re.S)
        text = pattern.sub(lambda m: m.group(1) + markdown_table(specs) + "\n" + m.group(2), text)
    return text


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--readme", type=Path, default=README)
    mode = ap.add_mutually_exclusive_group(required=True)
    mode.add_argument("--write", action="store_true")
    mode.add_argument("--check", action="store_true")
    args = ap.parse_args(argv)
    text = args.readme.read_text()
    new = render(text)
    missing = [n for n in NODE_SPECS if f"<!-- params:{n} -->" not in text]
    if args.check:
        if missing:
            print(f"README has no parameter block for: {', '.join(missing)}", file=sys.stderr)
            return 1
        if new != text:
            print("README parameter tables are out of date: run python -m lff_bringup.params.docs --write", file=sys.stderr)
            return 1
        return 0
    args.readme.write_text(new)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
