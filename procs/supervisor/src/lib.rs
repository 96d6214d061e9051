//! Supervisor: launches, watches, restarts and hot-swaps the processes.

pub mod engine;
pub mod policy;
pub mod spec;
