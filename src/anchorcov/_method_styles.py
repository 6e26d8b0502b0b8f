"""Each method's colour and label, the same on every face that shows methods: the figures
(:mod:`anchorcov.reports.figures.style`, which re-exports them) and the viewer
(:mod:`anchorcov.viewer`). Kept free of matplotlib, which costs the viewer's page seconds to
import for two dictionaries."""

from __future__ import annotations

__all__ = ["METHOD_COLORS", "METHOD_LABELS", "method_color", "method_label"]

METHOD_COLORS = {"cvt": "#1f77b4", "aoc-nc": "#ff7f0e", "aoc": "#2ca02c", "aoc-kf": "#9467bd"}

METHOD_LABELS = {
    "cvt": "CVT (GPS)",
    "aoc-nc": "AOC (no consensus)",
    "aoc": "AOC (consensus)",
    "aoc-kf": "AOC (filtered anchor)",
}

_UNKNOWN_COLOR = "#7f7f7f"


def method_color(method: str) -> str:
    return METHOD_COLORS.get(method, _UNKNOWN_COLOR)


def method_label(method: str) -> str:
    return METHOD_LABELS.get(method, method)
