//! Supervisor: launches, watches, restarts and hot-swaps the processes.

pub mod child;
pub mod control;
pub mod engine;
pub mod paths;
pub mod policy;
pub mod shell;
pub mod spec;
pub mod telemetry;
