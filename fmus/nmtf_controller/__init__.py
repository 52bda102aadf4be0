"""Kim & Shin's near-minimum time-fuel (NMTF) controller: the law, the averaged dynamics and the FMU."""

__version__ = "0.1.0"
