"""Build hook for the two C modules (everything else is in pyproject.toml).

Both C modules are optional: where they cannot be compiled, ``protocol.generic`` and
``protocol.net_fdm`` run on their generated Python paths (same bytes, same errors).
``tests/protocol/test_rawcodec.py`` and ``test_slotpack.py`` fail if a module is missing, so CI
notices a failed build.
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
        Extension("protocol._slotpack", ["protocol/_slotpack.c"], optional=True, extra_compile_args=["-O2"]),
    ]
)
