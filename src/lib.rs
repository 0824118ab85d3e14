//! vibroplant facade.
pub use vibroplant_server::*;
