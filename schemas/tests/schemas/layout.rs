//! The layout description tiles every type exactly and serializes to the
//! pinned JSON shape that C++ and Python peers parse.

use serde_json::Value;
use vibroplant_schemas::{SCHEMA_VERSION, layout, layout_json};

fn element_size(ty: &str) -> usize {
    match ty {
        "u8" | "i8" => 1,
        "u16" | "i16" => 2,
        "u32" | "i32" | "f32" => 4,
        "u64" | "i64" | "f64" => 8,
        other => panic!("unexpected element type {other}"),
    }
}

#[test]
fn fields_tile_every_type_without_gaps() {
    for ty in layout("vibroplant").types {
        let mut end = 0;
        for f in &ty.fields {
            assert_eq!(
                f.offset, end,
                "{}.{}: gap or overlap (implicit padding?) before it",
                ty.name, f.name
            );
            assert_eq!(
                f.size,
                f.count * element_size(f.ty),
                "{}.{}",
                ty.name,
                f.name
            );
            assert_eq!(
                f.offset % element_size(f.ty),
                0,
                "{}.{} misaligned",
                ty.name,
                f.name
            );
            assert!(!f.unit.is_empty(), "{}.{} has no unit", ty.name, f.name);
            if f.name.starts_with("_pad") || f.name == "reserved" {
                assert_eq!(f.unit, "-", "{}.{}", ty.name, f.name);
            }
            end += f.size;
        }
        assert_eq!(end, ty.size, "{}: fields do not cover the type", ty.name);
        assert_eq!(ty.size % ty.align, 0, "{}: tail padding", ty.name);
    }
}

#[test]
fn sizes_and_type_names_are_pinned() {
    let got: Vec<_> = layout("vibroplant")
        .types
        .into_iter()
        .map(|t| (t.name, t.type_name, t.size, t.align))
        .collect();
    assert_eq!(
        got,
        [
            ("ForceCommand", "vibroplant::ForceCommand", 40, 8),
            ("VoltageCommand", "vibroplant::VoltageCommand", 48, 8),
            ("PlantState", "vibroplant::PlantState", 216, 8),
            ("ServerStatus", "vibroplant::ServerStatus", 240, 8),
            ("ControlRequest", "vibroplant::ControlRequest", 136, 4),
            ("ControlResponse", "vibroplant::ControlResponse", 200, 4),
        ]
    );
}

fn keys(value: &Value) -> Vec<&str> {
    let mut keys: Vec<_> = value
        .as_object()
        .expect("a JSON object")
        .keys()
        .map(String::as_str)
        .collect();
    keys.sort_unstable();
    keys
}

#[test]
fn json_has_the_pinned_shape() {
    let json: Value = serde_json::from_str(&layout_json("lab/rig2")).unwrap();
    assert_eq!(keys(&json), ["schema_version", "services", "types"]);
    assert_eq!(json["schema_version"], SCHEMA_VERSION);
    assert_eq!(
        keys(&json["services"]),
        ["control", "force", "state", "status", "voltage"]
    );
    assert_eq!(json["services"]["voltage"], "lab/rig2/voltage");
    assert_eq!(json["services"]["force"], "lab/rig2/force");
    assert_eq!(json["services"]["control"], "lab/rig2/control");
    for ty in json["types"].as_array().unwrap() {
        assert_eq!(keys(ty), ["align", "fields", "name", "size", "type_name"]);
        for f in ty["fields"].as_array().unwrap() {
            assert_eq!(keys(f), ["count", "name", "offset", "type", "unit"]);
        }
    }
    let state = &json["types"][2];
    assert_eq!(state["name"], "PlantState");
    assert_eq!(
        state["fields"][4],
        serde_json::json!({"name": "x_m", "offset": 24, "type": "f64", "count": 3, "unit": "m"})
    );
}
