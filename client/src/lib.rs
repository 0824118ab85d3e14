//! Client library for vibroplant controllers.
