"""visnav: color-invariant visual navigation for mobile robots."""

__version__ = "0.1.0"
