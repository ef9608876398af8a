"""``climbgen identify``: A, B and static friction of a wheel from experiment logs.

The paper's section 3.4 in code: an open-loop PWM ramp gives the static friction
(:mod:`.friction`); closed-loop P-controller step logs give A and B of the reduced model
``G(s) = A/(s(s+B))`` by nonlinear least squares of the simulated experiment (:mod:`.simulate`,
:mod:`.fit`).  :mod:`.logs` parses and validates logs, :mod:`.report` formats results and
:mod:`.command` is the click command.  Units: rad, s, PWM fraction in [-1, 1].
"""

from .errors import IdentifyError

__all__ = ["IdentifyError"]
