//! The generated part of `schemas/LAYOUT.md`.

use core::fmt::Write;

use crate::{DEFAULT_PREFIX, ServiceNames, flags, layout, op, run_state};

/// A named `u32` constant of the contract, for the tables of LAYOUT.md.
struct Named {
    name: &'static str,
    value: u32,
    meaning: &'static str,
}

const FLAGS: &[Named] = &[
    Named {
        name: "INPUT_STALE",
        value: flags::INPUT_STALE,
        meaning: "no fresh command for this tick; force_applied_n is the fallback, applied_seq names the older command",
    },
    Named {
        name: "INPUT_REJECTED",
        value: flags::INPUT_REJECTED,
        meaning: "a command taken this tick was rejected, not applied (wrong schema_version, non-finite force_n, lockstep target_tick past or missing)",
    },
    Named {
        name: "INPUT_SATURATED",
        value: flags::INPUT_SATURATED,
        meaning: "commanded force_n clamped to the force limit",
    },
    Named {
        name: "OVERRUN",
        value: flags::OVERRUN,
        meaning: "this tick started one period or more after its deadline",
    },
    Named {
        name: "FAULTED",
        value: flags::FAULTED,
        meaning: "server faulted: state frozen, no force applied until RESET",
    },
    Named {
        name: "PAUSED",
        value: flags::PAUSED,
        meaning: "paused by the control plane: tick and sim_time_s do not advance",
    },
    Named {
        name: "INPUT_LOST",
        value: flags::INPUT_LOST,
        meaning: "controller lost (command older than input_timeout_ms, or node dead): on_input_loss applies until a valid command arrives",
    },
    Named {
        name: "RESET",
        value: flags::RESET,
        meaning: "plant reset to initial conditions on this tick",
    },
];

const RUN_STATES: &[Named] = &[
    Named {
        name: "RUNNING",
        value: run_state::RUNNING,
        meaning: "stepping the plant every tick",
    },
    Named {
        name: "PAUSED",
        value: run_state::PAUSED,
        meaning: "loop running, plant frozen",
    },
    Named {
        name: "FAULTED",
        value: run_state::FAULTED,
        meaning: "fault detected, plant frozen until RESET",
    },
    Named {
        name: "STOPPING",
        value: run_state::STOPPING,
        meaning: "shutting down; last status",
    },
];

const OPS: &[Named] = &[
    Named {
        name: "PAUSE",
        value: op::PAUSE,
        meaning: "freeze the plant",
    },
    Named {
        name: "RESUME",
        value: op::RESUME,
        meaning: "continue after PAUSE",
    },
    Named {
        name: "RESET",
        value: op::RESET,
        meaning: "initial conditions, clear a fault",
    },
    Named {
        name: "SET",
        value: op::SET,
        meaning: "set config key `key` to text `value`",
    },
    Named {
        name: "STATUS",
        value: op::STATUS,
        meaning: "one-line status summary in the response message",
    },
];

/// The tables of `schemas/LAYOUT.md`: every type's byte layout, the flag
/// bits, run states, control ops and the service names under
/// [`DEFAULT_PREFIX`]. Ends with a newline.
pub fn layout_markdown() -> String {
    let layout = layout(DEFAULT_PREFIX);
    let mut md = String::new();
    // Writing to a String cannot fail.
    let _ = write_markdown(&mut md, &layout);
    md
}

fn write_markdown(md: &mut String, layout: &crate::SchemaLayout) -> core::fmt::Result {
    writeln!(md, "`SCHEMA_VERSION` = {}", layout.schema_version)?;
    for ty in &layout.types {
        writeln!(md)?;
        writeln!(md, "### `{}`", ty.name)?;
        writeln!(md)?;
        writeln!(md, "{}", ty.summary)?;
        writeln!(
            md,
            "iceoryx2 type name `{}`, size {} bytes, alignment {} bytes.",
            ty.type_name, ty.size, ty.align
        )?;
        writeln!(md)?;
        writeln!(md, "| offset | field | type | count | unit | meaning |")?;
        writeln!(md, "|---:|---|---|---:|---|---|")?;
        for f in &ty.fields {
            writeln!(
                md,
                "| {} | `{}` | {} | {} | {} | {} |",
                f.offset, f.name, f.ty, f.count, f.unit, f.meaning
            )?;
        }
    }
    write_named(md, "`PlantState.flags` bits", "bit", FLAGS, |v| {
        format!("{} (`{v:#06x}`)", v.trailing_zeros())
    })?;
    write_named(
        md,
        "`ServerStatus.run_state` values",
        "value",
        RUN_STATES,
        |v| v.to_string(),
    )?;
    write_named(md, "`ControlRequest.op` values", "value", OPS, |v| {
        v.to_string()
    })?;
    let names = ServiceNames::new(DEFAULT_PREFIX);
    writeln!(md)?;
    writeln!(md, "### Services (prefix `{DEFAULT_PREFIX}`)")?;
    writeln!(md)?;
    writeln!(md, "| service | pattern | payload |")?;
    writeln!(md, "|---|---|---|")?;
    for (name, pattern, payload) in [
        (&names.force, "publish–subscribe", "`ForceCommand`"),
        (&names.state, "publish–subscribe", "`PlantState`"),
        (
            &names.voltage,
            "publish–subscribe",
            "`VoltageCommand` (electromagnet plant)",
        ),
        (&names.status, "publish–subscribe", "`ServerStatus`"),
        (
            &names.control,
            "request–response",
            "`ControlRequest` → `ControlResponse`",
        ),
        (
            &names.state_event,
            "event",
            "notified after each `state` sample",
        ),
        (
            &names.force_event,
            "event",
            "notified after each `force` or `voltage` sample",
        ),
    ] {
        writeln!(md, "| `{name}` | {pattern} | {payload} |")?;
    }
    write_zenoh_keys(md, layout, &names)
}

/// The first chunk of every zenoh key of `vibroplant-bridge`.
const ZENOH_ROOT: &str = "vibroplant";

/// The zenoh keys of `vibroplant-bridge`: `vibroplant/` + the service name.
fn write_zenoh_keys(
    md: &mut String,
    layout: &crate::SchemaLayout,
    names: &ServiceNames,
) -> core::fmt::Result {
    let ty = |name: &str| {
        layout
            .types
            .iter()
            .find(|t| t.name == name)
            .map(|t| format!("`{name}` ({} bytes)", t.size))
            .unwrap_or_default()
    };
    let base = names.state.trim_end_matches("/state");
    writeln!(md)?;
    writeln!(
        md,
        "### zenoh keys of `vibroplant-bridge` (prefix `{DEFAULT_PREFIX}`)"
    )?;
    writeln!(md)?;
    writeln!(
        md,
        "Key = `{ZENOH_ROOT}/` + the service name. Each payload is exactly one sample's bytes \
         as in the tables above (little-endian), with its `schema_version`; a payload of \
         another size or version is refused and counted, never forwarded. Encoding \
         (advisory, not checked): `application/octet-stream;<iceoryx2 type name>;v={}`.",
        layout.schema_version
    )?;
    writeln!(md)?;
    writeln!(md, "| key | zenoh | direction | payload |")?;
    writeln!(md, "|---|---|---|---|")?;
    let rows = [
        (
            format!("{ZENOH_ROOT}/{}", names.force),
            "put",
            "controllers → expose → server",
            ty("ForceCommand"),
        ),
        (
            format!("{ZENOH_ROOT}/{}", names.voltage),
            "put",
            "controllers → expose → server (an electromagnet plant; expose notifies `force_event` after each, as for `force`)",
            ty("VoltageCommand"),
        ),
        (
            format!("{ZENOH_ROOT}/{}", names.state),
            "put; queryable (expose)",
            "server → expose → controllers; a `get` answers the newest state expose forwarded (zenoh keeps no history: attach seeds its local state history with it, so a lockstep controller finds the server's tick)",
            ty("PlantState"),
        ),
        (
            format!("{ZENOH_ROOT}/{}", names.status),
            "put",
            "server → expose → monitors",
            ty("ServerStatus"),
        ),
        (
            format!("{ZENOH_ROOT}/{}", names.control),
            "queryable (expose)",
            "query → server → reply",
            format!(
                "query {}, reply {}; a request the bridge cannot deliver is answered with `ok` = 0 and a message",
                ty("ControlRequest"),
                ty("ControlResponse")
            ),
        ),
        (
            format!("{ZENOH_ROOT}/{base}/alive/expose"),
            "liveliness token",
            "expose",
            "held while the expose bridge holds a live server".to_owned(),
        ),
        (
            format!("{ZENOH_ROOT}/{base}/alive/controller/<zenoh id>"),
            "liveliness token",
            "attach bridges, zenoh controllers",
            "when the last one goes, expose releases its `force` and `voltage` publishers (the server sees its controller leave)".to_owned(),
        ),
    ];
    for (key, kind, direction, payload) in rows {
        writeln!(md, "| `{key}` | {kind} | {direction} | {payload} |")?;
    }
    Ok(())
}

fn write_named(
    md: &mut String,
    title: &str,
    value_header: &str,
    table: &[Named],
    value: impl Fn(u32) -> String,
) -> core::fmt::Result {
    writeln!(md)?;
    writeln!(md, "### {title}")?;
    writeln!(md)?;
    writeln!(md, "| {value_header} | name | meaning |")?;
    writeln!(md, "|---:|---|---|")?;
    for n in table {
        writeln!(md, "| {} | `{}` | {} |", value(n.value), n.name, n.meaning)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flag_table_covers_every_known_bit_once() {
        let union = FLAGS.iter().fold(0, |acc, f| {
            assert_eq!(acc & f.value, 0, "{} listed twice", f.name);
            acc | f.value
        });
        assert_eq!(union, flags::KNOWN);
    }

    #[test]
    fn run_state_and_op_values_are_distinct_and_nonzero() {
        for table in [RUN_STATES, OPS] {
            for (i, a) in table.iter().enumerate() {
                assert_ne!(a.value, 0, "{}", a.name);
                assert!(table[i + 1..].iter().all(|b| b.value != a.value));
            }
        }
    }
}
