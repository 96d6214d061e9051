//! `#[repr(C)]` zero-copy message types and service names shared by every process.
#![cfg_attr(not(any(test, feature = "std")), no_std)]
