"""Atomic file writes for ``cvip_sim``: :func:`ident.atomic.atomic_target`.

A temporary name in the target's directory, then ``os.replace``; spec files, closed-loop
runs and controllers are written through it. The helper is ``ident``'s, which must not
import ``cvip_sim``, so both packages share one.
"""

from ident.atomic import atomic_target

__all__ = ["atomic_target"]
