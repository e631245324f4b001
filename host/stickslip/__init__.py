"""Host package of the stick-slip test-rig toolkit.

* :mod:`stickslip.sim`       -- typed wrapper of the C model (float and double builds);
* :mod:`stickslip.reference` -- independent double-precision reference (scipy);
* :mod:`stickslip.metrics`   -- limit-cycle metrics of speed time series.
"""

from .params import (
    C_DEFAULT,
    ChainParams,
    DS2Params,
    DSNParams,
    FrictionParams,
    RigParams,
    SimSettings,
)
from .sim import Model, ParameterError

__all__ = [
    "C_DEFAULT",
    "ChainParams",
    "DS2Params",
    "DSNParams",
    "FrictionParams",
    "Model",
    "ParameterError",
    "RigParams",
    "SimSettings",
]
