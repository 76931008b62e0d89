"""The fixed C runtime's files and versions (templates/runtime/): one home, imported by the case
package (design/codegen/stage.py), the NMPC data (nmpc.py) and the fault library (library.py)."""
from pathlib import Path

TEMPLATES = Path(__file__).resolve().parents[2] / "templates"
RUNTIME = TEMPLATES / "runtime"
RUNTIME_HEADERS = ("fsmpc_types.h", "fsmpc_runtime.h", "fsmpc_rt_util.h")
RUNTIME_SOURCES = ("fsmpc_kfb.c", "fsmpc_alloc.c", "fsmpc_alloc_qp.c", "fsmpc_empc.c", "fsmpc_empc_path.c", "fsmpc_terminal.c")
RUNTIME_EXAMPLE = "example_main.c"        # fixed example program (not linked into libraries)
TYPES_VERSION = 2         # FSMPC_TYPES_VERSION of templates/runtime/fsmpc_types.h
RUNTIME_VERSION = 5       # FSMPC_RUNTIME_VERSION of templates/runtime/fsmpc_runtime.h
