"""The one exception of ``climbgen identify``: a log or a fit that cannot be used."""

from __future__ import annotations


class IdentifyError(ValueError):
    """An expected failure: what is wrong (with which log) and which experiment would fix it.

    The CLI prints it as one line, ``climbgen: error: <source>: <problem>; <remedy>``.
    """

    def __init__(self, source: str, problem: str, remedy: str = "") -> None:
        self.source = source
        self.problem = problem
        self.remedy = remedy
        text = f"{source}: {problem}" if source else problem
        if remedy:
            text += f"; {remedy}"
        super().__init__(" ".join(text.split()))
