"""The viewer's page: one self-contained HTML file, its script, style and data inline.

The page (``static/page.html``) carries its script (``static/viewer.js``, hand-written, no
library: canvas 2D and half-plane clipping), its style and its data (:mod:`.data`) inline, so
it opens from a ``file://`` URL with no network: nothing is fetched. The live server
(:mod:`anchorcov.runtime.live_view`) serves the same page with a live track and no blob.
"""

from __future__ import annotations

import html
import json
import re
from importlib import resources
from typing import Any

from .. import __version__

__all__ = ["page_html"]

_PLACEHOLDER = re.compile(r"__(TITLE|VERSION|CSS|JS|DATA)__")


def _asset(name: str) -> str:
    return resources.files("anchorcov.viewer").joinpath("static", name).read_text("utf-8")


def _script_json(data: Any) -> str:
    """``data`` as JSON that is safe inside ``<script type="application/json">``: ``</`` (the
    only way out of a script element) written ``<\\/``, which JSON reads as ``</``."""
    text = json.dumps(data, separators=(",", ":"), ensure_ascii=True, allow_nan=False)
    return text.replace("</", "<\\/")


def page_html(data: dict[str, Any], title: str) -> str:
    """The page for ``data`` (:mod:`.data`'s format) with ``title``, as text."""
    replacements = {
        "__TITLE__": html.escape(title),
        "__VERSION__": html.escape(__version__),
        "__CSS__": _asset("viewer.css"),
        # The script cannot hold "</script": it is ours, and checked by the test of the page.
        "__JS__": _asset("viewer.js"),
        "__DATA__": _script_json(data),
    }
    # One pass over the template: a placeholder's name inside the data or script stays as it is.
    return _PLACEHOLDER.sub(lambda m: replacements[m.group(0)], _asset("page.html"))
