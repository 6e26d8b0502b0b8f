"""anchorcov: anchor-oriented multi-robot coverage without a global frame.

Implements Munir, Latif & Parasuraman, *Anchor-Oriented Localized Voronoi Partitioning for
GPS-denied Multi-Robot Coverage*: robots agree on a square workspace around a commonly observed
anchor by consensus, partition it with Voronoi cells computed in their own frames, and move to
their cells' centroids (Lloyd's algorithm).
"""

from .geometry import lloyd

__version__ = "0.1.0"

__all__ = ["__version__", "lloyd"]
