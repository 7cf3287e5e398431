"""One run of ``testbed up`` and the work behind ``testbed eval``, ``plot`` and ``bench``."""
