"""climbgen's application layer: the ``climbgen`` command (climbgen.cli) over the generator
(codegen/), the simulator and the targets (sim/); docs/architecture.md maps the layers."""

# source tree: the generator (codegen/), the simulator (sim/) and the package data (templates/,
# docs/) are folders beside this one; an install maps them below climbgen/ (pyproject.toml
# package-dir).  In a checkout, the checkout's root joins this package's search path, so
# climbgen.codegen is ../codegen there too (docs/architecture.md, "Import names").
import os as _os

_here = _os.path.dirname(_os.path.abspath(__file__))
_root = _os.path.dirname(_here)
if not _os.path.isdir(_os.path.join(_here, "codegen")) and \
        _os.path.isfile(_os.path.join(_root, "codegen", "pipeline.py")):
    __path__.append(_root)
del _os, _here, _root
