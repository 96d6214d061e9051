//! Workspace integration tests; see `tests/` beside this crate's `src/`.
