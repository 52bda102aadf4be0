"""The controller's enumerations and limits, in one place: what each coded parameter's values mean and the least
sample period it accepts. The FMU declares them, a scenario checks against them and the mapping codes them."""

from __future__ import annotations

LAWS = ("nmtf", "nmtf+")  # the FMU's `law` codes 0 and 1: the paper's law, or NMTF+ (the re-planned coupled optimum)
NMTF, NMTF_PLUS = LAWS
VARIANTS = ("stated", "paper")  # the FMU's `variant` codes 0 and 1: the law optimal for its cost, or as printed
COUPLINGS = ("gauss-seidel", "jacobi")  # how a master couples the FMUs; index = the controller's `input_delay`
MIN_SAMPLE_PERIOD = 1e-5  # s: the shortest sample period (and re-plan period) the controller accepts
SAMPLE_PERIOD = 1e-3  # s: the default sample period (the paper's 1 ms), of the FMU, the scenario and the law


def check_coupling(coupling: str) -> str:
    """``coupling`` if it is one of :data:`COUPLINGS`, else ValueError naming it.

    Parameters
    ----------
    coupling : str
        How the master couples the FMUs: ``"gauss-seidel"`` or ``"jacobi"``.

    Returns
    -------
    str
        ``coupling``.

    Raises
    ------
    ValueError
        ``coupling`` is not one of :data:`COUPLINGS`.
    """
    if coupling not in COUPLINGS:
        raise ValueError(f"coupling must be one of {', '.join(COUPLINGS)}, got {coupling!r}")
    return coupling
