"""UAS Cooperative Control Test Bed: autonomy, simulation, messaging, training portal."""

__version__ = "0.1.0"
