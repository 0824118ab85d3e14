"""The ctypes mirrors must not drift from the Rust wire types: every field's name,
offset, size, element type, count and unit is compared with `vibroplant schema
--json`, and the flag/enum tables with schemas/LAYOUT.md."""

from __future__ import annotations

import ctypes
import json
import re
import subprocess

import pytest

import vibroplant as vp
from vibroplant._iox import iox2

from conftest import REPO

ELEMENT_TYPES = {
    ctypes.c_uint8: "u8",
    ctypes.c_uint16: "u16",
    ctypes.c_uint32: "u32",
    ctypes.c_uint64: "u64",
    ctypes.c_int8: "i8",
    ctypes.c_int16: "i16",
    ctypes.c_int32: "i32",
    ctypes.c_int64: "i64",
    ctypes.c_float: "f32",
    ctypes.c_double: "f64",
}
ELEMENT_SIZES = {"u8": 1, "u16": 2, "u32": 4, "u64": 8, "i8": 1, "i16": 2, "i32": 4, "i64": 8, "f32": 4, "f64": 8}


def schema(vibroplant_bin, prefix=None):
    cmd = [str(vibroplant_bin), "schema", "--json"]
    if prefix is not None:
        cmd += ["--prefix", prefix]
    return json.loads(subprocess.run(cmd, check=True, capture_output=True, text=True).stdout)


def python_layout(cls):
    """The mirror's layout in the JSON shape of `vibroplant schema --json`."""
    units = cls.units()
    fields = []
    for name, ctype in cls._fields_:
        descriptor = getattr(cls, name)
        if issubclass(ctype, ctypes.Array):
            element, count = ctype._type_, ctype._length_
        else:
            element, count = ctype, 1
        fields.append(
            {
                "name": name,
                "offset": descriptor.offset,
                "type": ELEMENT_TYPES[element],
                "count": count,
                "unit": units[name],
                "size": descriptor.size,
            }
        )
    return {
        "name": cls.__name__,
        "type_name": cls.type_name(),
        "size": ctypes.sizeof(cls),
        "align": ctypes.alignment(cls),
        "fields": fields,
    }


def test_schema_version_matches_the_server(vibroplant_bin):
    assert vp.SCHEMA_VERSION == schema(vibroplant_bin)["schema_version"]


def test_every_rust_type_has_a_python_mirror_and_back(vibroplant_bin):
    rust = [t["name"] for t in schema(vibroplant_bin)["types"]]
    assert rust == [cls.__name__ for cls in vp.WIRE_TYPES]


@pytest.mark.parametrize("cls", vp.WIRE_TYPES, ids=lambda c: c.__name__)
def test_mirror_layout_equals_rust_field_for_field(vibroplant_bin, cls):
    rust = {t["name"]: t for t in schema(vibroplant_bin)["types"]}[cls.__name__]
    py = python_layout(cls)
    for key in ("type_name", "size", "align"):
        assert py[key] == rust[key], f"{cls.__name__}.{key}: python {py[key]!r}, rust {rust[key]!r}"
    py_names = [f["name"] for f in py["fields"]]
    rust_names = [f["name"] for f in rust["fields"]]
    assert py_names == rust_names, f"{cls.__name__}: fields differ"
    for pf, rf in zip(py["fields"], rust["fields"]):
        for key in ("offset", "type", "count", "unit"):
            assert pf[key] == rf[key], (
                f"{cls.__name__}.{pf['name']}.{key}: python {pf[key]!r}, rust {rf[key]!r}"
            )
        assert pf["size"] == rf["count"] * ELEMENT_SIZES[rf["type"]], f"{cls.__name__}.{pf['name']} size"
    # No hidden padding: the fields tile the type exactly.
    end = 0
    for f in py["fields"]:
        assert f["offset"] == end, f"{cls.__name__}: gap before {f['name']}"
        end += f["size"]
    assert end == py["size"]


@pytest.mark.parametrize("cls", vp.WIRE_TYPES, ids=lambda c: c.__name__)
def test_iceoryx2_sees_the_rust_type_name(cls):
    assert iox2.get_type_name(cls) == cls.type_name()
    assert cls.type_name().startswith("vibroplant::")


@pytest.mark.parametrize("prefix", [None, "lab/rig2", "lab/rig2/", ""])
def test_service_names_equal_the_servers(vibroplant_bin, prefix):
    rust = schema(vibroplant_bin, prefix)["services"]
    names = vp.ServiceNames.for_prefix(vp.DEFAULT_PREFIX if prefix is None else prefix)
    assert rust == {
        "force": names.force,
        "state": names.state,
        "voltage": names.voltage,
        "status": names.status,
        "control": names.control,
    }


def layout_md_table(title: str):
    """(value, name) rows of one of LAYOUT.md's value tables."""
    text = (REPO / "schemas" / "LAYOUT.md").read_text()
    section = text.split(f"### {title}", 1)[1].split("\n### ", 1)[0]
    rows = re.findall(r"^\|\s*(\d+)[^|]*\|\s*`(\w+)`\s*\|", section, flags=re.M)
    assert rows, f"no rows in LAYOUT.md section {title}"
    return [(int(v), n) for v, n in rows]


def test_flag_bits_equal_layout_md():
    rows = layout_md_table("`PlantState.flags` bits")
    assert [(1 << bit, name) for bit, name in rows] == [(f.value, f.name) for f in vp.Flags]


def test_run_state_values_equal_layout_md():
    assert layout_md_table("`ServerStatus.run_state` values") == [(s.value, s.name) for s in vp.RunState]


def test_control_ops_equal_layout_md():
    assert layout_md_table("`ControlRequest.op` values") == [(o.value, o.name) for o in vp.Op]


def test_force_command_defaults_to_not_lockstep():
    command = vp.ForceCommand.new(7, 123, -2.5)
    assert command.schema_version == vp.SCHEMA_VERSION
    assert command._pad0 == 0
    assert not command.is_lockstep()
    assert command.target_tick == 2**64 - 1
    assert vp.ForceCommand.new(1, 0, 0.0, target_tick=42).is_lockstep()


def test_control_text_round_trips_and_is_nul_padded():
    request = vp.ControlRequest.new(vp.Op.SET, "plant.m_a", "12.5")
    assert request.key_text() == "plant.m_a"
    assert request.value_text() == "12.5"
    assert bytes(request.key)[9:] == bytes(64 - 9)
    full = vp.ControlRequest.new(vp.Op.SET, "k" * 64, "")
    assert full.key_text() == "k" * 64


def test_control_text_too_long_or_with_nul_is_refused():
    with pytest.raises(ValueError, match="text is 65 bytes, the field holds 64"):
        vp.ControlRequest.new(vp.Op.SET, "k" * 65, "1")
    with pytest.raises(ValueError, match="NUL byte at byte 1"):
        vp.ControlRequest.new(vp.Op.SET, "plant.m_a", "1\0x")


def test_response_message_is_cut_at_a_character_boundary():
    message = "x" + "é" * 100  # 201 bytes; 191 fit without splitting a character
    response = vp.ControlResponse.new(False, message)
    assert not response.is_ok()
    got = response.message_text()
    assert len(got.encode()) == 191
    assert message.startswith(got)
    assert vp.ControlResponse.new(True, "done\0garbage").message_text() == "done"


def test_states_compare_by_bytes_and_copy():
    a = vp.PlantState(schema_version=1, tick=3)
    b = a.copy()
    assert a == b and a is not b
    b.x_m[0] = 1e-3
    assert a != b
    assert b.to_dict()["x_m"] == [1e-3, 0.0, 0.0]
