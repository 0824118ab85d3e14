//! The vibroplant wire contract.
