"""Build hook for the one compiled piece: the pipeline's row kernels.

Everything else is declared in pyproject.toml. The extension is optional: where
no C compiler or Python headers exist the install still succeeds and the
pipeline runs its numpy path (same results, slower; ``blurmeter.pipeline.backend()``
tells which one is active).
"""

from setuptools import Extension, setup

setup(
    ext_modules=[
        Extension(
            "blurmeter.pipeline._ckernels",
            ["host/blurmeter/pipeline/_ckernels.c"],
            optional=True,
        )
    ]
)
