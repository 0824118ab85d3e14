//! The plant crate's integration tests, one binary: the electromagnet against
//! references (a quasi-static gap, DOP853, stability margins) and extreme parameters.

mod conveying;
mod exciter_quasi_static;
mod exciter_reference;
mod exciter_stability;
mod extreme_params;
