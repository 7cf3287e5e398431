"""Build hook for the optional C module (everything else is in pyproject.toml).

``protocol.generic._rawcodec`` is optional: where it cannot be compiled, ``protocol.generic`` runs
on its generated Python path (same bytes, same errors). ``tests/protocol/test_rawcodec.py`` fails
if the module is missing, so CI notices a failed build.
"""

from setuptools import Extension, setup

setup(
    ext_modules=[
        Extension(
            "protocol.generic._rawcodec",
            ["protocol/generic/_rawcodec.c"],
            optional=True,
            extra_compile_args=["-O2", "-fno-fast-math", "-ffp-contract=off"],
        ),
    ]
)
