//! Supervisor: launches, watches, restarts and hot-swaps the processes.
