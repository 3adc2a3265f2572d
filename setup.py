"""The compiled kernels, built with Cython at install time (``pip install -e .``);
everything else about the package is in pyproject.toml."""

import numpy
from Cython.Build import cythonize
from setuptools import Extension, setup

# the kernels take their arrays through numpy's C API (cheaper per call than memoryviews)
_numpy = {
    "include_dirs": [numpy.get_include()],
    "define_macros": [("NPY_NO_DEPRECATED_API", "NPY_1_7_API_VERSION")],
}

setup(
    ext_modules=cythonize(
        [
            Extension(
                "vsqp_link.plant._kernel",
                ["vsqp_link/plant/_kernel.pyx"],
                depends=["vsqp_link/plant/_step4.h"],  # the step of four vehicles, in C
                **_numpy,
            ),
            Extension("vsqp_link.control._kernel", ["vsqp_link/control/_kernel.pyx"], **_numpy),
            Extension("vsqp_link.hil._wire", ["vsqp_link/hil/_wire.pyx"], **_numpy),
            Extension("vsqp_link.analysis._kernel", ["vsqp_link/analysis/_kernel.pyx"], **_numpy),
        ],
        compiler_directives={"language_level": "3"},
    )
)
