"""`python -m learning train OUT [...]` and `python -m learning evaluate LIBRARY [...]`."""

from __future__ import annotations

import importlib
import sys

USAGE = "usage: python -m learning {train,evaluate} ... (--help after the command for more)"


def main(argv: list[str] | None = None) -> int:
    """Dispatch to `learning.train.main` or `learning.evaluate.main`."""
    args = sys.argv[1:] if argv is None else argv
    if not args or args[0] not in ("train", "evaluate"):
        print(USAGE, file=sys.stderr)
        return 2
    # importlib: the package attribute `learning.train` is the function train(), not the module.
    return importlib.import_module(f"learning.{args[0]}").main(args[1:])


if __name__ == "__main__":
    sys.exit(main())
