"""The compiled kernels, built with Cython at install time; everything else about the
package is in pyproject.toml.

The plant's step (``plant/_step4.h``) is written with GCC's vector extensions, which
GCC and Clang compile and MSVC does not: on Windows the build uses ``clang-cl`` (LLVM's
drop-in for MSVC's compiler, installed with Visual Studio's "C++ Clang tools"), and
says so in one line when it is not there.
"""

import shutil
import sys

import numpy
from Cython.Build import cythonize
from setuptools import Extension, setup
from setuptools.command.build_ext import build_ext

# the kernels take their arrays through numpy's C API (cheaper per call than memoryviews)
_numpy = {
    "include_dirs": [numpy.get_include()],
    "define_macros": [("NPY_NO_DEPRECATED_API", "NPY_1_7_API_VERSION")],
}


class BuildKernels(build_ext):
    """``build_ext``, with clang-cl in place of MSVC's ``cl.exe`` on Windows."""

    def build_extensions(self) -> None:
        if self.compiler.compiler_type == "msvc":
            clang = shutil.which("clang-cl")
            if clang is None:
                sys.exit(
                    "vsqp-link: building the kernels on Windows needs clang-cl (Visual "
                    "Studio's 'C++ Clang tools for Windows', or LLVM) on PATH"
                )
            self.compiler.initialize()
            self.compiler.cc = clang
        else:
            # no multiply and add contracted into an FMA (where the instruction set has
            # one): the batch's lanes (plant/_step4.h, control/_inner4.h) and a vehicle
            # alone then compute the same bits, on every machine. And no note that the
            # ABI of passing 32-byte vectors changed in GCC 4.6: the lanes' helpers that
            # take them are static and inlined, so no call crosses an ABI (GCC's pragma
            # in the headers does not reach that note; the flag does)
            for ext in self.extensions:
                flags = ["-ffp-contract=off", "-Wno-psabi"]
                ext.extra_compile_args = [*ext.extra_compile_args, *flags]
        super().build_extensions()


setup(
    cmdclass={"build_ext": BuildKernels},
    ext_modules=cythonize(
        [
            Extension(
                "vsqp_link.plant._kernel",
                ["src/vsqp_link/plant/_kernel.pyx"],
                depends=["src/vsqp_link/plant/_step4.h", "src/vsqp_link/plant/_plant.h"],
                **_numpy,
            ),
            Extension(
                "vsqp_link.control._kernel",
                ["src/vsqp_link/control/_kernel.pyx"],
                # four vehicles' inner loop, in C
                depends=["src/vsqp_link/control/_inner4.h", "src/vsqp_link/control/_law.h"],
                **_numpy,
            ),
            Extension("vsqp_link._wire", ["src/vsqp_link/_wire.pyx"], **_numpy),
            Extension(
                # a tick of loopback in one call: the kernels above, called from C (their
                # .pxd declare them; the headers give their C structures)
                "vsqp_link.hil._crossing",
                ["src/vsqp_link/hil/_crossing.pyx"],
                depends=["src/vsqp_link/plant/_plant.h", "src/vsqp_link/control/_law.h"],
                include_dirs=[
                    *_numpy["include_dirs"],
                    "src/vsqp_link/plant",
                    "src/vsqp_link/control",
                ],
                define_macros=_numpy["define_macros"],
            ),
            Extension(
                "vsqp_link.analysis._kernel", ["src/vsqp_link/analysis/_kernel.pyx"], **_numpy
            ),
        ],
        compiler_directives={"language_level": "3"},
    ),
)
