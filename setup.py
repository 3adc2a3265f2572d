"""The compiled kernels, built with Cython at install time (``pip install -e .``);
everything else about the package is in pyproject.toml."""

from Cython.Build import cythonize
from setuptools import Extension, setup

setup(
    ext_modules=cythonize(
        [Extension("vsqp_link.plant._kernel", ["vsqp_link/plant/_kernel.pyx"])],
        compiler_directives={"language_level": "3"},
    )
)
