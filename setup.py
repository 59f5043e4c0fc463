"""Builds the compiled integrator, ``rocket_env._kernel`` (everything else is in
pyproject.toml; setuptools reads both). NumPy's headers come from the build environment.

``-ffp-contract=off``: no multiply and add is fused, in the functions compiled for vector
instructions too, so every env's arithmetic is the same wherever it runs (gcc and clang)."""

import sys

import numpy
from setuptools import Extension, setup

setup(
    ext_modules=[
        Extension(
            "rocket_env._kernel",
            sources=["rocket_env/_kernel.c"],
            include_dirs=[numpy.get_include()],
            define_macros=[("NPY_TARGET_VERSION", "NPY_1_25_API_VERSION")],
            extra_compile_args=[] if sys.platform == "win32" else ["-ffp-contract=off"],
        )
    ]
)
