//! Network input: TCP server -> teleop commands; the PC remote client.
