//! A machine-readable description of the wire layout, computed from the
//! types themselves (`size_of`, `align_of`, `offset_of!`) so it cannot drift.

use core::mem::{align_of, offset_of, size_of};

use iceoryx2::prelude::ZeroCopySend;
use serde::Serialize;

use crate::{
    ControlRequest, ControlResponse, ForceCommand, PlantState, SCHEMA_VERSION, ServerStatus,
    ServiceNames, VoltageCommand,
};

/// The whole contract: version, type layouts and service names.
///
/// Serializes to the pinned JSON shape
/// `{"schema_version", "types": [{"name", "type_name", "size", "align",
/// "fields": [{"name", "offset", "type", "count", "unit"}]}],
/// "services": {"force", "state", "voltage", "status", "control"}}`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SchemaLayout {
    /// [`SCHEMA_VERSION`].
    pub schema_version: u32,
    /// Every sample type, in the order of LAYOUT.md.
    pub types: Vec<TypeLayout>,
    /// The data-carrying services under the chosen prefix.
    pub services: ServiceLayout,
}

/// The byte layout of one `#[repr(C)]` type.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TypeLayout {
    /// The Rust type name, e.g. `PlantState`.
    pub name: &'static str,
    /// The iceoryx2 type name peers must register, e.g. `vibroplant::PlantState`.
    pub type_name: &'static str,
    /// `size_of`, bytes.
    pub size: usize,
    /// `align_of`, bytes.
    pub align: usize,
    /// Every field, padding included, in offset order.
    pub fields: Vec<FieldLayout>,
    /// One line on direction and service; not part of the JSON.
    #[serde(skip)]
    pub summary: &'static str,
}

/// One field of a [`TypeLayout`].
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FieldLayout {
    /// The field name, e.g. `x_m`.
    pub name: &'static str,
    /// `offset_of!`, bytes from the start of the type.
    pub offset: usize,
    /// Element type: `u8`, `u32`, `u64` or `f64` (`i*`, `f32` also possible).
    #[serde(rename = "type")]
    pub ty: &'static str,
    /// Array length; 1 for scalars.
    pub count: usize,
    /// Unit of the value, `-` for none (padding, version).
    pub unit: &'static str,
    /// `size_of` the field, bytes (= count × element size); not part of the JSON.
    #[serde(skip)]
    pub size: usize,
    /// What the field means; not part of the JSON.
    #[serde(skip)]
    pub meaning: &'static str,
}

/// The four data-carrying services (event services are wake-ups only).
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct ServiceLayout {
    /// [`ServiceNames::force`].
    pub force: String,
    /// [`ServiceNames::state`].
    pub state: String,
    /// [`ServiceNames::voltage`].
    pub voltage: String,
    /// [`ServiceNames::status`].
    pub status: String,
    /// [`ServiceNames::control`].
    pub control: String,
}

/// The layout of every wire type, with service names under `prefix`.
pub fn layout(prefix: &str) -> SchemaLayout {
    let names = ServiceNames::new(prefix);
    SchemaLayout {
        schema_version: SCHEMA_VERSION,
        types: type_layouts(),
        services: ServiceLayout {
            force: names.force,
            state: names.state,
            voltage: names.voltage,
            status: names.status,
            control: names.control,
        },
    }
}

/// [`layout`] as pretty-printed JSON (feature `json`, on by default).
#[cfg(feature = "json")]
pub fn layout_json(prefix: &str) -> String {
    serde_json::to_string_pretty(&layout(prefix)).expect("a SchemaLayout always serializes")
}

/// Element type name and array length of a wire field type.
trait WireField {
    const TYPE: &'static str;
    const COUNT: usize;
}

macro_rules! wire_scalars {
    ($($t:ty),*) => {$(
        impl WireField for $t {
            const TYPE: &'static str = stringify!($t);
            const COUNT: usize = 1;
        }
        impl<const N: usize> WireField for [$t; N] {
            const TYPE: &'static str = stringify!($t);
            const COUNT: usize = N;
        }
    )*};
}

wire_scalars!(u8, u16, u32, u64, i8, i16, i32, i64, f32, f64);

impl FieldLayout {
    /// Describes the field that `get` borrows; its type gives element type,
    /// count and size.
    fn of<S, F: WireField>(
        name: &'static str,
        offset: usize,
        _get: fn(&S) -> &F,
        unit: &'static str,
        meaning: &'static str,
    ) -> Self {
        Self {
            name,
            offset,
            ty: F::TYPE,
            count: F::COUNT,
            unit,
            size: size_of::<F>(),
            meaning,
        }
    }
}

/// `fields! { Type { name: unit, meaning; ... } }`: the [`FieldLayout`]s of
/// `Type`, each measured from the type itself.
macro_rules! fields {
    ($s:ty { $($name:ident: $unit:expr, $meaning:expr;)* }) => {
        vec![$(
            FieldLayout::of::<$s, _>(
                stringify!($name),
                offset_of!($s, $name),
                |s: &$s| &s.$name,
                $unit,
                $meaning,
            )
        ),*]
    };
}

fn type_layout<T: ZeroCopySend>(
    name: &'static str,
    summary: &'static str,
    fields: Vec<FieldLayout>,
) -> TypeLayout {
    TypeLayout {
        name,
        // SAFETY: the obligation of `type_name` (peers of this name share
        // the layout) is what LAYOUT.md and this description exist for;
        // reading the name has no other precondition.
        type_name: unsafe { <T as ZeroCopySend>::type_name() },
        size: size_of::<T>(),
        align: align_of::<T>(),
        fields,
        summary,
    }
}

const VERSION: &str = "wire contract version, must equal SCHEMA_VERSION";
const PAD: &str = "explicit padding, send 0, ignore on receipt";

fn type_layouts() -> Vec<TypeLayout> {
    vec![
        type_layout::<ForceCommand>(
            "ForceCommand",
            "Controller → server on the `force` service: the force p(t) of eq. (7).",
            fields! {
                ForceCommand {
                    schema_version: "-", VERSION;
                    _pad0: "-", PAD;
                    seq: "count", "controller sequence number, from 1; 0 = no command";
                    sent_at_ns: "ns", "send time, CLOCK_MONOTONIC";
                    force_n: "N", "p(t) of eq. (7): −p on the frame, +p on the armature";
                    target_tick: "tick", "tick to apply at (lockstep; in real time a later tick waits for it); u64::MAX = apply on arrival";
                }
            },
        ),
        type_layout::<VoltageCommand>(
            "VoltageCommand",
            "Controller → server on the `voltage` service: coil voltages of an electromagnet plant.",
            fields! {
                VoltageCommand {
                    schema_version: "-", VERSION;
                    _pad0: "-", PAD;
                    seq: "count", "controller sequence number, from 1; 0 = no command";
                    sent_at_ns: "ns", "send time, CLOCK_MONOTONIC";
                    voltage_v: "V", "coil voltages of magnet groups A (+x) and B (−x), held over the tick";
                    target_tick: "tick", "tick to apply at (lockstep; in real time a later tick waits for it); u64::MAX = apply on arrival";
                }
            },
        ),
        type_layout::<PlantState>(
            "PlantState",
            "Server → controllers on the `state` service, once per tick. Arrays are [tray, frame, armature].",
            fields! {
                PlantState {
                    schema_version: "-", VERSION;
                    flags: "bits", "flags of this tick, see the flags table";
                    tick: "tick", "step index since the last reset";
                    sim_time_s: "s", "simulated time since the last reset, tick · dt";
                    x_m: "m", "displacements x1, x2, x3";
                    v_m_s: "m/s", "velocities";
                    a_m_s2: "m/s^2", "accelerations";
                    force_applied_n: "N", "force p actually applied this tick";
                    applied_seq: "count", "seq of the applied command; 0 = none";
                    applied_sent_at_ns: "ns", "sent_at_ns of the applied command; 0 = none";
                    published_at_ns: "ns", "publish time, CLOCK_MONOTONIC";
                    coil_voltage_v: "V", "electromagnet: coil voltages applied from this tick (A, B); 0 otherwise";
                    coil_current_a: "A", "electromagnet: coil currents (A, B)";
                    flux_linkage_wb: "Wb", "electromagnet: flux linkages (A, B)";
                    gap_m: "m", "electromagnet: air gaps δ0 ∓ (x3 − x2) (A, B)";
                    accel_sensor_v: "V", "tray accelerometer output";
                    coil_current_sensed_a: "A", "electromagnet: coil currents as sensed (A, B)";
                }
            },
        ),
        type_layout::<ServerStatus>(
            "ServerStatus",
            "Server → monitors on the `status` service, a few times per second.",
            fields! {
                ServerStatus {
                    schema_version: "-", VERSION;
                    run_state: "enum", "run state, see the run_state table";
                    ticks: "count", "ticks stepped";
                    overruns: "count", "ticks that started one period or more late";
                    missed_ticks: "count", "periods skipped because of overruns";
                    rejected_inputs: "count", "commands rejected";
                    saturated_inputs: "count", "commands clamped to the force limit";
                    input_loss_events: "count", "times the controller was lost";
                    telemetry_drops: "count", "tick samples and events the telemetry thread lost";
                    connected_controllers: "count", "force publishers connected";
                    _pad0: "-", PAD;
                    lateness_p50_ns: "ns", "wake-up lateness, median";
                    lateness_p99_ns: "ns", "wake-up lateness, 99th percentile";
                    lateness_p999_ns: "ns", "wake-up lateness, 99.9th percentile";
                    lateness_max_ns: "ns", "wake-up lateness, maximum";
                    step_p50_ns: "ns", "work per tick, median";
                    step_p99_ns: "ns", "work per tick, 99th percentile";
                    step_max_ns: "ns", "work per tick, maximum";
                    period_p50_ns: "ns", "interval between tick starts, median";
                    period_p99_ns: "ns", "interval between tick starts, 99th percentile";
                    input_age_p50_ns: "ns", "age of the applied command, median";
                    input_age_p99_ns: "ns", "age of the applied command, 99th percentile";
                    published_at_ns: "ns", "publish time, CLOCK_MONOTONIC";
                    sim_time_s: "s", "simulated time at publication";
                    compute_p50_ns: "ns", "computation time per tick (TET: wake-up to hand-off, notification included), median";
                    compute_p99_ns: "ns", "computation time per tick, 99th percentile";
                    compute_max_ns: "ns", "computation time per tick, maximum";
                    notify_p50_ns: "ns", "the state_event notification's part of it, median";
                    notify_p99_ns: "ns", "the state_event notification's part of it, 99th percentile";
                    idle_p50_ns: "ns", "idle time per tick (hand-off to next wake-up), median";
                    idle_min_ns: "ns", "idle time per tick, minimum";
                    period_max_ns: "ns", "interval between tick starts (real step size), maximum";
                }
            },
        ),
        type_layout::<ControlRequest>(
            "ControlRequest",
            "Client → server on the `control` request–response service.",
            fields! {
                ControlRequest {
                    schema_version: "-", VERSION;
                    op: "enum", "operation, see the op table";
                    key: "utf8", "config key for SET, e.g. plant.m_a; NUL-padded";
                    value: "utf8", "value for SET as text; NUL-padded";
                }
            },
        ),
        type_layout::<ControlResponse>(
            "ControlResponse",
            "Server → client on the `control` request–response service.",
            fields! {
                ControlResponse {
                    schema_version: "-", VERSION;
                    ok: "bool", "1 = carried out, 0 = refused";
                    message: "utf8", "result or error text; NUL-padded";
                }
            },
        ),
    ]
}
