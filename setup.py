"""Build of the optional C kernels (the rest of the metadata is in pyproject.toml).

All three extensions are optional: where no C compiler is found, `pip install .` still succeeds and
the package runs its numpy implementation of the same computations (ins_gnss/compiled.py).
They use only the Python C API and the buffer protocol, so they need no numpy headers.
"""
import sys

from setuptools import Extension, setup

# -ffp-contract=off: no fused multiply-add contraction, so the results do not depend on the
# CPU (the CSV formatter's exact rounding relies on separately rounded products).
FLAGS = [] if sys.platform == "win32" else ["-O3", "-ffp-contract=off"]

setup(ext_modules=[
    Extension("ins_gnss._navkernels", ["ins_gnss/_navkernels.c"], optional=True,
              extra_compile_args=FLAGS),
    Extension("ins_gnss._csvformat", ["ins_gnss/_csvformat.c"], optional=True,
              extra_compile_args=FLAGS),
    Extension("ins_gnss._csvparse", ["ins_gnss/_csvparse.c"], optional=True,
              extra_compile_args=FLAGS),
])
