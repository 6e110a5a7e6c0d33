"""Build hooks: the pipeline's row kernels, and the firmware sources a wheel carries.

Everything else is declared in pyproject.toml. The extension is optional: where
no C compiler or Python headers exist the install still succeeds and the
pipeline runs its numpy path (same results, slower; ``blurmeter.pipeline.backend()``
tells which one is active).

``sim://`` compiles the firmware's bm_core and ``simavr://`` builds the AVR firmware and
its harness on first use, so an installed wheel (``pip install .``, pipx) carries their
sources as ``blurmeter/_firmware/`` (Makefile + firmware/; blurmeter.rig._sources finds
them and builds into the user's cache). MANIFEST.in puts the same files in the sdist.
"""

import shutil
from pathlib import Path

from setuptools import Extension, setup
from setuptools.command.build_ext import build_ext
from setuptools.command.build_py import build_py

HERE = Path(__file__).resolve().parent
#: What sim:// and simavr:// build from (relative to the checkout; the Makefile's targets
#: `sim` and build/firmware/blurmeter.hex need no more).
FIRMWARE_FILES = ("Makefile", "firmware/include/*.h", "firmware/lib/bm_core/*",
                  "firmware/src/*.cpp", "firmware/src/*.h", "firmware/sim/*.c", "firmware/sim/*.h",
                  "firmware/test/host/fake_hal.h")


class BuildPy(build_py):
    """Copies FIRMWARE_FILES into the build as blurmeter/_firmware (never into the source tree)."""

    def run(self):
        super().run()
        if self.editable_mode:
            return  # an editable install runs from the checkout and finds firmware/ there
        out = Path(self.build_lib) / "blurmeter" / "_firmware"
        for pattern in FIRMWARE_FILES:
            for src in sorted(HERE.glob(pattern)):
                if src.is_file():
                    dest = out / src.relative_to(HERE)
                    dest.parent.mkdir(parents=True, exist_ok=True)
                    shutil.copyfile(src, dest)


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
    cmdclass={"build_ext": BuildExt, "build_py": BuildPy},
    ext_modules=[
        Extension(
            "blurmeter.pipeline._ckernels",
            ["host/blurmeter/pipeline/_ckernels.c"],
            optional=True,
        )
    ]
)
