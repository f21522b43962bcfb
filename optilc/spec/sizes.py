"""Fixed size limits the schema checks, in a module that loads no pydantic (``import optilc`` stays light).

The limits that follow from the machine (memory, time) are estimated on the validated spec by
:mod:`optilc.design.limits`; docs/spec.md, "Size limits", documents both.
"""

from __future__ import annotations

__all__ = ["MAX_MARKOV", "MAX_ORDER"]

#: States of a plant or controller, and so the degree of a polynomial: the compiled loop step
#: grows with the square of the order (a larger model wants a reduced one).
MAX_ORDER = 200

#: Markov parameters h_0 .. h_{K-1} of a ``kind: markov`` plant (K), and the states of its FIR
#: realisation ((K-1) x inputs). The shift register is built sparse, so the compiled loop step
#: grows with K, not K^2 (and MAX_ORDER does not apply); what grows faster is the analysis of
#: the state-space model: its zeros take O(states^3), measured here ~5 s at 1000 states and
#: ~50 s at 2000.
MAX_MARKOV = 2000
