"""visnav: color-invariant visual navigation for mobile robots."""

__all__ = ["__version__"]

__version__ = "0.1.0"
