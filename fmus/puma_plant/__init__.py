"""PUMA 600 joints 1-3: parameters, closed-form Lagrangian dynamics and the plant FMU."""

__version__ = "0.1.0"
