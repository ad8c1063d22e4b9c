//! The fused path's dispatch and scratch budget, in a test binary of its own: it sets
//! `HUMANFLOW_FUSED=always` for the whole process, which would change the path every other
//! engine test takes.

#[path = "../common/mod.rs"]
mod common;

mod dispatch_budget;
