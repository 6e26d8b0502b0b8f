"""anchorcov: anchor-oriented multi-robot coverage without a global frame.

Implements Munir, Latif & Parasuraman, *Anchor-Oriented Localized Voronoi Partitioning for
GPS-denied Multi-Robot Coverage*: robots agree on a square workspace around a commonly observed
anchor by consensus, partition it with Voronoi cells computed in their own frames, and move to
their cells' centroids (Lloyd's algorithm).
"""

__version__ = "0.1.0"

__all__ = ["__version__", "lloyd"]


def __getattr__(name: str) -> object:
    # ``anchorcov.lloyd`` on first use: importing the package (and so the command line) stays
    # free of numba until a command needs a kernel (see _jitcache.prepare).
    if name == "lloyd":
        from .geometry import lloyd

        return lloyd
    raise AttributeError(f"module 'anchorcov' has no attribute {name!r}")
