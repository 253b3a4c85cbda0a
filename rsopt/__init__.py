"""rsopt: compare ride-sharing dispatch methods on real road networks and taxi demand."""

__version__ = "0.1.0"
