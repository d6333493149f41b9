//! Operator input devices. `mapping` is the pure gamepad mapping (deadman, deadzone, expo,
//! scales, buttons); `gamepad` is the gilrs thread that feeds it and rumbles.

pub mod gamepad;
pub mod mapping;
