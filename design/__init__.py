"""Design stages of the fail-safe micro-orbiting toolchain (one module per stage).

The science is the KTH thesis in ``shared/seed``; readings of its typos and
unreproducible numbers are listed in ``design/READINGS.md`` and cited as
``READINGS <id>`` in the code.
"""

TOOL_VERSION = "0.1.0"
