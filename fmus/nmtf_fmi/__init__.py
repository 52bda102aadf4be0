"""FMI 2.0 support shared by our pythonfmu FMUs: variable tables, complete model descriptions, exact FMU state.

Shipped inside every FMU (``resources/nmtf_fmi``) next to the model packages; see :mod:`nmtf_fmi.slave`.
"""

from pythonfmu import DefaultExperiment
from pythonfmu.enums import Fmi2Status

from .description import complete_model_description
from .shipping import shipped_code_problem
from .slave import TableSlave
from .variables import (
    Causality,
    Initial,
    Scalar,
    Variability,
    Variable,
    expand,
    fmi_index,
    fmi_name,
    parse_fmi_name,
)

__version__ = "0.1.0"

__all__ = [
    "Causality",
    "DefaultExperiment",
    "Fmi2Status",
    "Initial",
    "Scalar",
    "TableSlave",
    "Variability",
    "Variable",
    "complete_model_description",
    "expand",
    "fmi_index",
    "fmi_name",
    "parse_fmi_name",
    "shipped_code_problem",
]
