//! Servo firmware logic and the wire protocol codec (no_std, no alloc).
#![cfg_attr(not(any(test, feature = "std")), no_std)]
