"""The C text of the PIL programs' generated parts (drivers, vector): templates/pil/*.j2,
rendered by the firmware's own Jinja environment (:func:`climbgen.codegen.render.environment`), so C
is written one way in the project."""

from __future__ import annotations

from typing import Any

from climbgen.codegen.render import environment


def driver_text(template: str, **values: Any) -> str:
    """The text of ``templates/pil/<template>.j2`` rendered with ``values``."""
    return environment().get_template(f"pil/{template}.j2").render(**values)
