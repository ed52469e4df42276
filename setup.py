"""Builds the compiled parts: the HQP cascade, dynamimic.hqp._cascade, and the numerical rows of the
control step, dynamimic.control._rows (the rest of the package is in pyproject.toml).

Eigen's headers come from cmeel-eigen, pybind11 from its wheel: both are build requirements only. daqp is
not linked: the module calls the C API of the daqp that the `daqp` package loads (native/daqp_abi.h).
"""

import sys
from pathlib import Path

from pybind11.setup_helpers import Pybind11Extension
from setuptools import setup


def eigen_include() -> str:
    for entry in sys.path:
        candidate = Path(entry) / "cmeel.prefix" / "include" / "eigen3"
        if (candidate / "Eigen" / "Dense").is_file():
            return str(candidate)
    raise RuntimeError("Eigen's headers (cmeel.prefix/include/eigen3) are on no sys.path entry: "
                       "the build needs cmeel-eigen, a build requirement in pyproject.toml")


def extension(name: str, sources: list[str], flags: tuple[str, ...] = ()) -> Pybind11Extension:
    return Pybind11Extension(name, sources, include_dirs=[eigen_include()], cxx_std=17,
                             define_macros=[("NDEBUG", None)], extra_compile_args=["-O3", "-march=native", "-g0", *flags])


# The control step's rows and balance target are written as numpy and Python evaluate them, and are the
# same to the bit only where the compiler does not fuse a * b + c into one multiply-add (gcc does by
# default where the CPU has one).
CONTROL = "src/dynamimic/control/native/"
setup(ext_modules=[extension("dynamimic.hqp._cascade", ["src/dynamimic/hqp/native/cascade.cpp"]),
                   extension("dynamimic.control._rows", [CONTROL + "rows.cpp", CONTROL + "balance.cpp"],
                             ("-ffp-contract=off",))])
