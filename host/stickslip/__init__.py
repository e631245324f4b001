"""Host package of the stick-slip test-rig toolkit.

* :mod:`stickslip.sim`       -- typed wrapper of the C model (float and double builds);
* :mod:`stickslip.reference` -- independent double-precision reference (scipy);
* :mod:`stickslip.metrics`   -- limit-cycle metrics of speed time series;
* :mod:`stickslip.protocol`  -- the wire format, read from firmware/protocol.h (codec);
* :mod:`stickslip.link`      -- framing over a serial port, request/response, telemetry;
* :mod:`stickslip.rig`       -- the board client (``Rig``, ``FirmwareError``);
* :mod:`stickslip.recorder`  -- crash-safe self-describing recordings and their reader;
* :mod:`stickslip.experiment` -- experiment files (set-point schedules);
* :mod:`stickslip.simboard`  -- start/stop the simulated board (the only simulator-aware module).

The board modules are imported on demand (``from stickslip.rig import Rig``).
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
