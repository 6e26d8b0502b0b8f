"""One run of a results directory, written for other tools: MCAP for Foxglove (docs/export.md).

:mod:`.states` picks one finished, verified task of a results directory (scenario, method,
sweep point, seed) and derives what is drawn at each of its states from the stored truth: the
true Voronoi cells of the workspace the metrics are measured on, and each robot's own workspace
square. :mod:`.mcap_file` writes those states as an MCAP file with Foxglove's well-known
schemas; it imports the ``mcap`` extra's packages only when called, so that nothing else pays
for them (and a missing extra is one line naming the install command).
"""

from __future__ import annotations
