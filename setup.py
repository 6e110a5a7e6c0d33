"""Build hook for the one compiled piece: the pipeline's row kernels.

Everything else is declared in pyproject.toml. The extension is optional: where
no C compiler or Python headers exist the install still succeeds and the
pipeline runs its numpy path (same results, slower; ``blurmeter.pipeline.backend()``
tells which one is active).
"""

from setuptools import Extension, setup
from setuptools.command.build_ext import build_ext


class BuildExt(build_ext):
    """``-ffp-contract=off`` for GCC and Clang: no fused multiply-adds.

    Compilers fuse ``a * b + c`` into one FMA where the target has it (aarch64,
    or x86-64 with ``-march=native``), which rounds once instead of twice. The
    kernels must round exactly as the numpy path does, so fusion stays off.
    (MSVC does not fuse unless asked to with ``/fp:contract``.)
    """

    def build_extensions(self):
        if self.compiler.compiler_type == "unix":
            for ext in self.extensions:
                ext.extra_compile_args = [*ext.extra_compile_args, "-ffp-contract=off"]
        super().build_extensions()


setup(
    cmdclass={"build_ext": BuildExt},
    ext_modules=[
        Extension(
            "blurmeter.pipeline._ckernels",
            ["host/blurmeter/pipeline/_ckernels.c"],
            optional=True,
        )
    ]
)
