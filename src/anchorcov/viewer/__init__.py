"""The interactive viewer: a run in the browser, from a results directory or live.

``anchorcov view RESULTS_DIR`` writes one self-contained HTML page (:func:`export_view`; no
network, it opens from a ``file://`` URL) with a time slider, the sweep point, method and seed
to show, the world from truth, robot *i*'s own view of its partition, and H(t) and r(t) with a
cursor. ``anchorcov launch SCENARIO --view`` serves the same page and streams the world's
states to it over a websocket (:mod:`anchorcov.runtime.live_view`). The page's data is
:mod:`.data`'s, its HTML :mod:`.page`'s; docs/viewing.md shows it. Names load on first use,
so the command line imports none of it until ``view`` runs.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from .. import _lazy

_HOMES = {"export_view": ".export", "page_html": ".page"}

__all__ = ["export_view", "page_html"]

if TYPE_CHECKING:
    from .export import export_view
    from .page import page_html

__getattr__, __dir__ = _lazy.exports(__name__, _HOMES, globals())
