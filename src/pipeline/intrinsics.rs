//! Intrinsics estimation from windows of sharp frames (being built).
