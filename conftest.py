"""The Python code blocks of the README and the docs run as tests (Sybil), beside `tests/`,
each document in a fresh temporary folder; a block that takes minutes is skipped unless
BAYESLAB_EXPENSIVE=1, and one that needs the pettingzoo extra without it."""

import importlib.util
import os
import shutil
import tempfile

from sybil import Sybil
from sybil.parsers.markdown import PythonCodeBlockParser, SkipParser


def _setup(namespace: dict) -> None:
    namespace["EXPENSIVE"] = os.environ.get("BAYESLAB_EXPENSIVE") == "1"
    namespace["PETTINGZOO"] = importlib.util.find_spec("pettingzoo") is not None
    namespace["_cwd"], namespace["_tmp"] = os.getcwd(), tempfile.mkdtemp(prefix="bayeslab-doc-")
    os.chdir(namespace["_tmp"])


def _teardown(namespace: dict) -> None:
    os.chdir(namespace["_cwd"])
    shutil.rmtree(namespace["_tmp"], ignore_errors=True)


pytest_collect_file = Sybil(parsers=[PythonCodeBlockParser(), SkipParser()],
                            patterns=["README.md", "docs/*.md"], setup=_setup,
                            teardown=_teardown).pytest()
