"""The C loops of `sim.physics` (`sim/_chipmunk_loops.c`); the rest is in pyproject.toml.

Optional: without a C compiler the install goes on and `sim.physics` runs the same calls in
Python, with the same bits, more slowly.
"""

from setuptools import Extension, setup

setup(ext_modules=[Extension("sim._chipmunk_loops", ["sim/_chipmunk_loops.c"], optional=True)])
