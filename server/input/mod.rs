//! Operator input devices. `mapping` is the pure gamepad mapping (deadman, deadzone, expo,
//! scales, buttons); the gilrs thread that feeds it lands with the gamepad issue.

pub mod mapping;
