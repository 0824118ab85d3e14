//! Real-time building blocks: clock, timing strategies, opt-in OS knobs.
