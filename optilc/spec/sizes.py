"""Fixed size limits the schema checks, in a module that loads no pydantic (``import optilc`` stays light).

The limits that follow from the machine (memory, time) are estimated on the validated spec by
:mod:`optilc.design.limits`; docs/spec.md, "Size limits", documents both.
"""

from __future__ import annotations

__all__ = ["MAX_ORDER"]

#: States of a plant or controller, and so the degree of a polynomial: the compiled loop step
#: grows with the square of the order (a larger model wants a reduced one).
MAX_ORDER = 200
