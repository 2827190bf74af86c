"""The README's Python code blocks run as tests (Sybil), beside `tests/`; a block that takes
minutes is skipped unless BAYESLAB_EXPENSIVE=1."""

import os

from sybil import Sybil
from sybil.parsers.markdown import PythonCodeBlockParser, SkipParser


def _setup(namespace: dict) -> None:
    namespace["EXPENSIVE"] = os.environ.get("BAYESLAB_EXPENSIVE") == "1"


pytest_collect_file = Sybil(parsers=[PythonCodeBlockParser(), SkipParser()],
                            patterns=["README.md"], setup=_setup).pytest()
