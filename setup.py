"""Build of the compiled kernels — Lemke's pivoting loop (backends/pinocchio/lemke_kernel.pyx),
the Pinocchio backend's rigid-ground step around it (backends/pinocchio/step_kernel.pyx), the row
assembly and solve of `wang2012` (controllers/_wang2012_kernel.pyx) and the reference gait's
per-tick query (controllers/_gait_kernel.pyx); all other metadata and the package layout are in
pyproject.toml.

The extensions are optional: where they cannot be compiled (no C compiler) the install still
succeeds, controllers/wang2012.py assembles its rows with numpy, the reference gait answers in
Python, and backends/pinocchio/lcp.py falls back to its numpy pivoting loop
(tests/test_lcp_kernel.py and the kernel test of tests/test_wang2012.py fail then, unless
STRIDELAB_ALLOW_NUMPY_LEMKE=1, so CI notices).
``-ffp-contract=off`` keeps ``x - d * xr`` two roundings, as in numpy, so the pivots are
those of the numpy path.
"""

import sys

from Cython.Build import cythonize
from setuptools import Extension, setup

args = [] if sys.platform == "win32" else ["-O2", "-ffp-contract=off"]
kernel = Extension(
    "stridelab.backends.pinocchio.lemke_kernel",
    ["backends/pinocchio/lemke_kernel.pyx"],
    extra_compile_args=args,
)
step = Extension(
    "stridelab.backends.pinocchio.step_kernel",
    ["backends/pinocchio/step_kernel.pyx"],
    extra_compile_args=args,
)
rows = Extension(
    "stridelab.controllers._wang2012_kernel",
    ["controllers/_wang2012_kernel.pyx"],
    extra_compile_args=args,
)
gait = Extension(
    "stridelab.controllers._gait_kernel",
    ["controllers/_gait_kernel.pyx"],
    extra_compile_args=args,
)
extensions = cythonize([kernel, step, rows, gait], language_level=3)
for ext in extensions:  # cythonize's copies drop `optional`
    ext.optional = True
setup(ext_modules=extensions)
