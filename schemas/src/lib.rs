//! The vibroplant wire contract: the zero-copy sample types every process
//! exchanges over iceoryx2, their service names and their byte layout.
//!
//! ```
//! use vibroplant_schemas::{ForceCommand, PlantState, SCHEMA_VERSION, ServiceNames, mass};
//!
//! let names = ServiceNames::default();
//! assert_eq!(names.force, "vibroplant/force");
//!
//! // A controller asks for 12.5 N, applied as soon as it arrives.
//! let command = ForceCommand::new(1, 0, 12.5);
//! assert_eq!(command.schema_version, SCHEMA_VERSION);
//! assert!(!command.is_lockstep());
//!
//! // The server answers with the state of all three masses.
//! let state = PlantState::default();
//! assert_eq!(state.x_m[mass::TRAY], 0.0);
//! ```
//!
//! Every type is a plain `#[repr(C)]` struct of fixed-size integers and
//! floats with explicit padding, registered under an explicit iceoryx2 type
//! name (`vibroplant::PlantState`, …) so C++ and Python peers can match it.
//! `schemas/LAYOUT.md` lists every byte; [`layout`] gives the same as data.
//!
//! # Publishing with iceoryx2
//!
//! ```
//! use iceoryx2::prelude::*;
//! use vibroplant_schemas::{PlantState, ServiceNames};
//!
//! # fn main() -> Result<(), Box<dyn core::error::Error>> {
//! let names = ServiceNames::new("doc/example");
//! let node = NodeBuilder::new().create::<local::Service>()?;
//! let service = node
//!     .service_builder(&names.state.as_str().try_into()?)
//!     .publish_subscribe::<PlantState>()
//!     .open_or_create()?;
//! let publisher = service.publisher_builder().create()?;
//! let subscriber = service.subscriber_builder().create()?;
//!
//! let state = PlantState { tick: 1, ..PlantState::default() };
//! publisher.send_copy(state)?;
//! assert_eq!(subscriber.receive()?.map(|s| *s), Some(state));
//! # Ok(())
//! # }
//! ```
//!
//! Timestamps (`sent_at_ns`, `published_at_ns`, …) are [`monotonic_ns`].
//!
//! # Features
//!
//! - `json` (default): [`layout_json`], the layout as JSON (`vibroplant schema --json`);
//!   it brings `serde_json`, which processes that only exchange samples do not need.
//!
//! # Compatibility
//!
//! [`SCHEMA_VERSION`] is carried in every sample; receivers drop samples of
//! another version. Any change to a field's name, type, offset or meaning
//! bumps it and regenerates LAYOUT.md (see its header).

mod clock;
mod control_messages;
mod layout;
mod markdown;
mod services;
mod types;

pub use clock::monotonic_ns;
pub use control_messages::{ControlRequest, ControlResponse, TextError, op};
#[cfg(feature = "json")]
pub use layout::layout_json;
pub use layout::{FieldLayout, SchemaLayout, ServiceLayout, TypeLayout, layout};
pub use markdown::layout_markdown;
pub use services::{DEFAULT_PREFIX, ServiceNames};
pub use types::{
    ForceCommand, PlantState, SCHEMA_VERSION, ServerStatus, VoltageCommand, flags, mass, run_state,
};
