"""Run cppcheck's MISRA C:2012 addon several times in one Python process.

cppcheck runs the addon as ``python3 runaddon.py misra.py --cli ARGS``: once per source file
(ARGS: the file's dump) and once at the end of each cppcheck run (ARGS: every file's ctu-info,
for the rules across translation units).  Each of those runs starts Python and compiles
misra.py (4,700 lines) again.  This script reads such argument lists, one JSON list per line of
stdin, and calls misra.py's own ``main()`` with each as its command line, in order: the same
checker on the same input, so the same output (JSON lines on stdout, as cppcheck reads them),
each run's followed by the line ``END``.

usage: python3 misra_batch.py MISRA_PY < runs

Run it with the interpreter cppcheck would use (static_tools.addon_python()); it imports
nothing but the addon.
"""

import importlib.util
import json
import sys
from pathlib import Path

END = "END"


def main() -> int:
    misra_py = sys.argv[1]
    sys.path.insert(0, str(Path(misra_py).parent))      # cppcheckdata, misra_9 (as runaddon.py)
    spec = importlib.util.spec_from_file_location("misra", misra_py)
    assert spec is not None and spec.loader is not None, misra_py
    misra = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(misra)
    for line in sys.stdin:
        # main() builds a new checker from sys.argv each time (misra.py's own state is per run)
        sys.argv = [misra_py, "--cli", *json.loads(line)]
        misra.main()
        print(END, flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
