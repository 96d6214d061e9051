//! UART bus scheduler: joint angles -> servo frames; feedback; traces.
