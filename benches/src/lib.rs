//! Latency and throughput benches; see `benches/` in this package.
