"""Loading of the compiled C model and conversion between dataclasses and C structs.

Internal module: the public API is :mod:`stickslip.sim`.
"""

from __future__ import annotations

import dataclasses
import importlib
import os
import warnings
from types import ModuleType
from typing import Any, Literal, NamedTuple

import numpy as np

Precision = Literal["float", "double"]
PRECISIONS: tuple[str, ...] = ("float", "double")


class Binding(NamedTuple):
    """The cffi ``ffi`` and ``lib`` objects of one precision."""

    precision: str
    ffi: Any
    lib: Any


def load(precision: str = "double") -> Binding:
    """The compiled module ``stickslip._sim_<precision>`` (float or double).

    Raises ImportError with build instructions when it is missing.
    """
    if precision not in PRECISIONS:
        raise ValueError(f"precision must be 'float' or 'double', not {precision!r}")
    name = f"stickslip._sim_{precision}"
    try:
        mod: ModuleType = importlib.import_module(name)
    except ImportError as exc:
        raise ImportError(
            f"the compiled C model {name} is missing or cannot be loaded ({exc}). "
            "Build it with `pip install --no-build-isolation -e host` from the repository "
            "root (or `python host/stickslip/_build_sim.py` for an in-place build)."
        ) from exc
    check_current(mod.ffi, mod.lib, name)
    return Binding(precision, mod.ffi, mod.lib)


def build_is_current(ffi: Any, lib: Any) -> bool | None:
    """True if the module was built from the sim_c sources now in the tree,
    None when those sources are not there (an installed wheel)."""
    from . import _build_sim  # cheap: the FFI objects are built on demand

    if not os.path.isdir(_build_sim.SIM_C):
        return None
    built = ffi.string(lib.ss_host_source_hash()).decode()
    return built == _build_sim.source_hash()


_CHECKED: set[str] = set()


def check_current(ffi: Any, lib: Any, name: str) -> None:
    """Warn (once per process and module) when the module is older than sim_c."""
    if name in _CHECKED:
        return
    _CHECKED.add(name)
    if build_is_current(ffi, lib) is False:
        warnings.warn(
            f"{name} was built from older sim_c sources; rebuild with "
            "`pip install --no-build-isolation -e host` (or `python host/stickslip/_build_sim.py`)",
            RuntimeWarning,
            stacklevel=3,
        )


def enum_elements(ffi: Any, ctype: str) -> dict[str, int]:
    """Name -> value of a C enum, read from the binding (not re-typed)."""
    return dict(ffi.typeof(ctype).relements)


def enum_name(ffi: Any, ctype: str, value: int) -> str:
    return str(ffi.typeof(ctype).elements.get(int(value), f"{ctype}({int(value)})"))


def resolve_enum(ffi: Any, ctype: str, prefix: str, value: int | str) -> int:
    """Value of an enum given as int or as a (case-insensitive) name, with or
    without its prefix: ``"stribeck"``, ``"SS_FRIC_STRIBECK"`` -> 2."""
    if isinstance(value, str):
        elements = enum_elements(ffi, ctype)
        key = value.strip().upper()
        for cand in (key, prefix + key):
            if cand in elements:
                return elements[cand]
        names = ", ".join(n[len(prefix) :].lower() for n in elements if n.startswith(prefix))
        raise ValueError(f"unknown {ctype} {value!r}; one of: {names}")
    return int(value)


def struct_fields(ffi: Any, ctype: str) -> list[tuple[str, Any]]:
    """(name, field) pairs of a C struct, in declaration order."""
    return list(ffi.typeof(ctype).fields)


def struct_to_dict(ffi: Any, cdata: Any, ctype: str | None = None) -> dict[str, Any]:
    """Copy a C struct into a dict; nested structs become dicts, arrays numpy arrays."""
    t = ffi.typeof(cdata) if ctype is None else ffi.typeof(ctype)
    if t.kind == "pointer":
        t = t.item
    out: dict[str, Any] = {}
    for name, fld in t.fields:
        v = getattr(cdata, name)
        ft = fld.type
        if ft.kind == "struct":
            out[name] = struct_to_dict(ffi, v, ft.cname)
        elif ft.kind == "array":
            out[name] = np.array([v[i] for i in range(ft.length)], dtype=np.float64)
        else:
            out[name] = v
    return out


def fill_struct(ffi: Any, cdata: Any, obj: Any, where: str = "") -> None:
    """Write the fields of dataclass ``obj`` into the C struct ``cdata``.

    Field names are the C member names; arrays may be shorter than the C array
    (the rest is zeroed). Enum-valued members may be given as names.
    """
    t = ffi.typeof(cdata)
    if t.kind == "pointer":
        t = t.item
    for name, fld in t.fields:
        if not hasattr(obj, name):
            raise TypeError(f"{type(obj).__name__} has no field {name!r} of C struct {t.cname}")
        v = getattr(obj, name)
        ft = fld.type
        label = f"{where}{name}"
        if ft.kind == "struct":
            fill_struct(ffi, getattr(cdata, name), v, label + ".")
        elif ft.kind == "array":
            arr = np.asarray(v, dtype=np.float64).ravel()
            if arr.size > ft.length:
                raise ValueError(f"{label}: {arr.size} values, at most {ft.length}")
            dest = getattr(cdata, name)
            for i in range(ft.length):
                dest[i] = float(arr[i]) if i < arr.size else 0.0
        else:
            if isinstance(v, (bool, np.bool_)):
                v = int(v)
            try:
                setattr(cdata, name, v)
            except OverflowError as exc:
                raise ValueError(f"{label} = {v!r} does not fit the C type {ft.cname}") from exc
            except TypeError as exc:
                raise TypeError(f"{label} = {v!r}: {exc}") from exc


def dataclass_from_dict(cls: type, values: dict[str, Any]) -> Any:
    """Build dataclass ``cls`` from a struct_to_dict() result (nested dataclasses too)."""
    kwargs: dict[str, Any] = {}
    hints = {f.name: f for f in dataclasses.fields(cls)}
    for name, v in values.items():
        if name not in hints:
            continue
        sub = getattr(cls, "_nested", {}).get(name)
        kwargs[name] = dataclass_from_dict(sub, v) if sub is not None else v
    return cls(**kwargs)
