"""The C loops of `sim.physics` (`sim/_chipmunk_loops.c`) and of the agents' input features
(`learning/_feature_loops.c`); the rest is in pyproject.toml.

Optional: without a C compiler the install goes on and `sim.physics` and `learning.agent` run
the same operations in Python and numpy, with the same bits, more slowly.
"""

from setuptools import Extension, setup

setup(ext_modules=[
    Extension("sim._chipmunk_loops", ["sim/_chipmunk_loops.c"], optional=True),
    # no fused multiply-add: the features round each operation as numpy does
    Extension("learning._feature_loops", ["learning/_feature_loops.c"],
              extra_compile_args=["-ffp-contract=off"], optional=True),
])
