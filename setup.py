"""Builds the compiled integrator, ``rocket_env._kernel`` (everything else is in
pyproject.toml; setuptools reads both): ``rocket_env/_kernel.c``, one translation unit that
includes its parts from ``rocket_env/csrc/`` in order. NumPy's headers come from the build
environment.

No multiply and add is fused, in the functions compiled for vector instructions too, so every
env's arithmetic is the same wherever it runs: gcc and clang (MinGW's included) get
``-ffp-contract=off``; MSVC reads ``#pragma fp_contract(off)`` in the source. ``-O3``: the
vector env's lane loops are vectorized at that level (some interpreters are built with
``-O2``). ``-fno-trapping-math`` (clang's default): nothing reads the floating-point
exception flags, so a lane loop's comparisons and selects may be evaluated for every lane,
which lets gcc vectorize them for AVX2 as well as AVX-512; it changes no result."""

from pathlib import Path

import numpy
from setuptools import Extension, setup
from setuptools.command.build_ext import build_ext


class BuildExt(build_ext):
    """``build_ext`` with the compiler's flags (optimisation, no contraction)."""

    def build_extensions(self) -> None:
        if self.compiler.compiler_type != "msvc":
            for ext in self.extensions:
                ext.extra_compile_args = [
                    *ext.extra_compile_args,
                    "-O3",
                    "-ffp-contract=off",
                    "-fno-trapping-math",
                ]
        super().build_extensions()


setup(
    cmdclass={"build_ext": BuildExt},
    ext_modules=[
        Extension(
            "rocket_env._kernel",
            sources=["rocket_env/_kernel.c"],
            # the parts it includes: a change to one rebuilds it, and the sdist holds them
            depends=sorted(str(c) for c in Path("rocket_env/csrc").glob("*.c")),
            include_dirs=[numpy.get_include()],
            define_macros=[("NPY_TARGET_VERSION", "NPY_1_25_API_VERSION")],
        )
    ],
)
