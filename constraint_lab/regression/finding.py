"""One compared value of a check (:class:`Finding`): what :mod:`.compare`, :mod:`.snapshot`
and :mod:`.theory` produce and :mod:`.render` shows.  Its own module so that the modules
producing findings need nothing else of one another."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

__all__ = ["Finding"]


@dataclass(frozen=True)
class Finding:
    """One compared value: ``metric`` of ``constraint`` in ``dim``, baseline against now.

    ``allowed`` is the accepted range as text (``<= 1e-09``); ``regressed`` whether ``now``
    is outside it; ``improved`` whether it beat the baseline by more than the tolerance (a
    hint to re-baseline and lock the gain in).  ``baseline`` may be a label (``theory``,
    ``exact 3``) when the finding compares with something other than a baseline.
    """

    constraint: str
    dim: int
    metric: str
    baseline: Any
    now: Any
    allowed: str
    regressed: bool
    improved: bool = False
    note: str = ""
