//! The `hexapod` program built inside this package, so that the input-to-wire bench can
//! launch the real process set through `CARGO_BIN_EXE_hexapod-under-bench` (Cargo gives benches
//! the paths of their own package's binaries only). Same code as `procs/hexapod`.

fn main() -> std::process::ExitCode {
    hexapod::main()
}
