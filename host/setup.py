"""Build of the C extension modules (metadata: pyproject.toml).

``cffi_modules`` runs stickslip/_build_sim.py, which preprocesses
../sim_c/sim.h into the cdef and compiles every ../sim_c/*.c twice:
stickslip._sim_float (ss_real = float) and stickslip._sim_double;
_build_proto.py builds stickslip._proto (the wire format) from ../firmware/protocol.h;
_build_plant.py builds stickslip._plant (the virtual rig's plant, ../hil/plant).
"""

from setuptools import setup

setup(
    cffi_modules=[
        "stickslip/_build_sim.py:ffi_float",
        "stickslip/_build_sim.py:ffi_double",
        "stickslip/_build_proto.py:ffi_proto",
        "stickslip/_build_plant.py:ffi_plant",
    ],
)
