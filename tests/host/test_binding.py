"""The binding: both precisions load, the dataclasses mirror the C structs read
from the preprocessed header, defaults come from the C defaults functions."""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest

import stickslip
from stickslip import _binding, _build_sim
from stickslip.params import C_STRUCTS, FIELD_SETS
from stickslip.sim import field_name


def test_both_precisions_load(precision: str) -> None:
    b = _binding.load(precision)
    assert b.ffi.sizeof("ss_real") == (4 if precision == "float" else 8)
    assert b.lib.SS_LIMIT_NX == 2 * b.lib.SS_LIMIT_MAX_DOF + 4
    m = stickslip.Model(stickslip.RigParams(), precision=precision)
    assert m.precision == precision and m.n == 3 and m.nx == 10


def test_cdef_is_the_preprocessed_header() -> None:
    for prec in ("float", "double"):
        text = _build_sim.preprocessed_header(prec)
        real = "double" if prec == "double" else "float"
        assert f"typedef {real} ss_real;" in text
        assert "#define" not in text and "#include" not in text
        assert "ss_model_step" in text and "enum ss_limits" in text


@pytest.mark.parametrize("cls", list(C_STRUCTS))
def test_dataclass_fields_equal_c_struct_fields(cls: type, precision: str) -> None:
    ffi = _binding.load(precision).ffi
    c_fields = [name for name, _ in ffi.typeof(C_STRUCTS[cls]).fields]
    assert [f.name for f in dataclasses.fields(cls)] == c_fields
    # nested sets too
    for name, fld in ffi.typeof(C_STRUCTS[cls]).fields:
        if fld.type.kind == "struct":
            sub = cls._nested[name]
            assert C_STRUCTS[sub] == fld.type.cname


def test_struct_sizes_follow_the_header_limits(precision: str) -> None:
    ffi, lib = _binding.load(precision)[1:]
    r = ffi.sizeof("ss_real")
    assert ffi.sizeof(dict(ffi.typeof("ss_model").fields)["x"].type) == r * lib.SS_LIMIT_NX
    fric = dict(ffi.typeof("ss_fric_params").fields)
    assert fric["pw_w"].type.length == lib.SS_LIMIT_PWL_MAX
    assert lib.SS_LIMIT_TABLE_N >= 2
    assert dict(ffi.typeof("ss_chain_params").fields)["J"].type.length == lib.SS_LIMIT_MAX_DOF


@pytest.mark.parametrize(
    "cls, fn",
    [
        (stickslip.RigParams, "ss_rig_defaults"),
        (stickslip.DS2Params, "ss_ds2_defaults"),
        (stickslip.DSNParams, "ss_dsn_defaults"),
        (stickslip.SimSettings, "ss_sim_defaults"),
    ],
)
def test_defaults_come_from_c(cls: type, fn: str) -> None:
    b = _binding.load("double")
    p = b.ffi.new(f"{C_STRUCTS[cls]} *")
    getattr(b.lib, fn)(p)
    c = _binding.struct_to_dict(b.ffi, p[0])
    obj = cls()
    for name, v in c.items():
        mine = getattr(obj, name)
        if isinstance(v, dict):
            for k2, v2 in v.items():
                assert np.array_equal(getattr(mine, k2), v2), (name, k2)
        else:
            assert np.array_equal(mine, v), name
    # an explicit value wins, the rest stays default
    first, second = (f.name for f in dataclasses.fields(cls)[:2])
    mixed = cls(**{second: 7})
    assert getattr(mixed, second) == 7 and getattr(mixed, first) == c[first]


def test_friction_defaults_follow_the_law() -> None:
    b = _binding.load("double")
    p = b.ffi.new("ss_fric_params *")
    b.lib.ss_fric_defaults(p, b.lib.SS_FRIC_COULOMB)
    f = stickslip.FrictionParams(law="coulomb")
    assert f.law == b.lib.SS_FRIC_COULOMB and f.mu_s == p.mu_s
    assert stickslip.FrictionParams().law == b.lib.SS_FRIC_STRIBECK


def test_every_field_enum_names_a_dataclass_member() -> None:
    """SS_F_<SET>_<NAME>: NAME must be a member of the set's dataclass."""
    ffi = _binding.load("double").ffi
    for name in ffi.typeof("ss_field").relements:
        if name in ("SS_F_NONE", "SS_F_COUNT"):
            assert field_name(name) is None
            continue
        dotted = field_name(name)
        assert dotted is not None
        set_name, member = dotted.split(".")
        if set_name == "input":
            assert member in ("u", "normal", "play")
        else:
            assert member in [f.name for f in dataclasses.fields(FIELD_SETS[set_name])], name
    assert field_name("SS_F_RIG_J_MOTOR") == "rig.J_motor"
    assert field_name("SS_F_RIG_MOTOR_KE") == "rig.motor_Ke"
    assert field_name("SS_F_DSN_N_DOF") == "dsn.n_dof"


def test_missing_module_gives_a_clear_error(monkeypatch: pytest.MonkeyPatch) -> None:
    import importlib

    real = importlib.import_module

    def fake(name: str, *a: object) -> object:
        if name.startswith("stickslip._sim_"):
            raise ImportError("No module named " + name)
        return real(name, *a)

    monkeypatch.setattr(importlib, "import_module", fake)
    with pytest.raises(ImportError, match="pip install --no-build-isolation -e host"):
        _binding.load("float")
    with pytest.raises(ValueError):
        _binding.load("quad")


def test_build_is_current(precision: str) -> None:
    """The compiled module matches the sim_c sources in the tree (else the
    tests would check an old build: rerun `pip install --no-build-isolation -e host`)."""
    b = _binding.load(precision)
    assert _binding.build_is_current(b.ffi, b.lib) in (True, None)


def test_stale_build_warns_once_per_process(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(_build_sim, "source_hash", lambda *a: "not the built sources")
    monkeypatch.setattr(_binding, "_CHECKED", set())
    with pytest.warns(RuntimeWarning, match="older sim_c sources"):
        _binding.load("double")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        _binding.load("double")        # models are built often: the sources are hashed once
