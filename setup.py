"""Build of the optional C kernels (the rest of the metadata is in pyproject.toml).

The extension is optional: where no C compiler is found, `pip install .` still succeeds and the
package runs its Python implementation of the same algorithm (ins_gnss/compiled.py). It uses only
the public Python C API and the buffer protocol, so it needs no numpy headers.
"""
import sys

from setuptools import Extension, setup

# -ffp-contract=off: no fused multiply-add contraction, so the results do not depend on the
# CPU and agree with the Python implementation to rounding.
FLAGS = [] if sys.platform == "win32" else ["-O3", "-ffp-contract=off"]
# one extension in five translation units (ins_gnss/_navkernels.c: the module; the header
# _navkernels_common.h what they share)
SOURCES = ["ins_gnss/_navkernels.c", "ins_gnss/_navkernels_common.c",
           "ins_gnss/_navkernels_strapdown.c", "ins_gnss/_navkernels_covariance.c",
           "ins_gnss/_navkernels_update.c"]

setup(ext_modules=[
    Extension("ins_gnss._navkernels", SOURCES, depends=["ins_gnss/_navkernels_common.h"],
              optional=True, extra_compile_args=FLAGS),
])
