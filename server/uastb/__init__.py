"""UAS Cooperative Control Test Bed: autonomy, simulation, STANAG 4586 messaging, training portal."""

__version__ = "0.1.0"
