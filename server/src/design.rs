//! Design calculator, eq. (12)–(20).
