//! The gamepad mapping, pure and testable: pad events in, operator actions and the command
//! out. No gilrs here; `input::gamepad` turns gilrs events into [`PadEvent`]s.
//!
//! The scheme follows ROS teleop_twist_joy: a deadman button must be held to drive; the left
//! stick gives speed (up = forward) and turn rate (left = counter-clockwise); a deadzone and
//! an expo curve shape the stick; a button switches between slow and fast scales.
//!
//! A reset never moves the robot (DESIGN.md, Safety invariants): after the e-stop reset or
//! take-control button, the stick is held off (the pad commands a stop) until it has been
//! back inside the deadzone, so a stick held through a reset does not drive off at once.

use crate::geom::Twist;
use crate::robot::Limits;
use serde::{Deserialize, Serialize};
use std::collections::HashSet;

/// Buttons by position (gilrs's names for the SDL standard layout: South is A on an Xbox pad
/// and Cross on a PlayStation pad).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Button {
    South,
    East,
    North,
    West,
    LeftBumper,
    RightBumper,
    LeftTrigger,
    RightTrigger,
    Select,
    Start,
    Mode,
    LeftThumb,
    RightThumb,
    DPadUp,
    DPadDown,
    DPadLeft,
    DPadRight,
}

/// Axes in [-1, 1]; sticks up and right are positive.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Axis {
    LeftStickX,
    LeftStickY,
    RightStickX,
    RightStickY,
}

/// What happened on the pad.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PadEvent {
    Connected,
    Disconnected,
    Pressed(Button),
    Released(Button),
    Moved(Axis, f64),
}

/// What the operator asked for with a button.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PadAction {
    TakeControl,
    ReleaseControl,
    Estop,
    EstopReset,
    /// Mark this moment in the recording and the trial's log (as the dashboard's M key).
    Mark,
    /// The pad went away or the deadman was let go: stop now, do not wait for the deadman
    /// timeout.
    Stop,
}

/// The mapping, as in a gamepad config file (every field has a default).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PadConfig {
    /// Stick axis for forward speed (up = forward).
    pub linear_axis: Axis,
    /// Stick axis for turning (left = counter-clockwise).
    pub angular_axis: Axis,
    /// Stick travel ignored around the centre, as a fraction. Default 0.1.
    pub deadzone: f64,
    /// Expo curve 0 (linear) .. 1 (cubic). Default 0.3.
    pub expo: f64,
    /// Fraction of the robot's limits used normally. Default 0.5.
    pub slow_scale: f64,
    /// Fraction used while `fast` is held. Default 1.0.
    pub fast_scale: f64,
    /// Must be held to drive. Default left bumper.
    pub deadman: Button,
    pub fast: Button,
    pub take_control: Button,
    pub release_control: Button,
    pub estop: Button,
    pub estop_reset: Button,
    /// Marks this moment in the recording. Default West (X on an Xbox pad, Square on a
    /// PlayStation pad).
    pub mark: Button,
}

impl Default for PadConfig {
    fn default() -> Self {
        Self {
            linear_axis: Axis::LeftStickY,
            angular_axis: Axis::LeftStickX,
            deadzone: 0.1,
            expo: 0.3,
            slow_scale: 0.5,
            fast_scale: 1.0,
            deadman: Button::LeftBumper,
            fast: Button::RightBumper,
            take_control: Button::Start,
            release_control: Button::Select,
            estop: Button::East,
            estop_reset: Button::North,
            mark: Button::West,
        }
    }
}

impl PadConfig {
    /// Checks the numbers; buttons and axes are checked by serde.
    pub fn check(&self) -> Result<(), String> {
        let unit = |name: &str, v: f64, lo: f64, hi: f64| {
            if v.is_finite() && (lo..=hi).contains(&v) {
                Ok(())
            } else {
                Err(format!("{name}: {v} is not in {lo}..{hi}"))
            }
        };
        unit("deadzone", self.deadzone, 0.0, 0.9)?;
        unit("expo", self.expo, 0.0, 1.0)?;
        unit("slow_scale", self.slow_scale, 0.0, 1.0)?;
        unit("fast_scale", self.fast_scale, 0.0, 1.0)?;
        if self.linear_axis == self.angular_axis {
            return Err("linear_axis and angular_axis must differ".into());
        }
        Ok(())
    }
}

/// Deadzone, rescale to the full range, then expo: `(1 - e)·x + e·x³`.
pub fn shape(x: f64, deadzone: f64, expo: f64) -> f64 {
    if !x.is_finite() {
        return 0.0;
    }
    let x = x.clamp(-1.0, 1.0);
    let m = x.abs();
    if m <= deadzone {
        return 0.0;
    }
    let r = (m - deadzone) / (1.0 - deadzone);
    let y = (1.0 - expo) * r + expo * r * r * r;
    y.copysign(x)
}

/// The pad's state and what it means.
#[derive(Debug, Clone)]
pub struct PadMapper {
    config: PadConfig,
    limits: Limits,
    connected: bool,
    pressed: HashSet<Button>,
    linear: f64,
    angular: f64,
    /// The stick has not been back at rest since a reset or a take-control press: the pad
    /// commands a stop (with the deadman held) until it is.
    held_off: bool,
}

impl PadMapper {
    pub fn new(config: PadConfig, limits: Limits) -> Self {
        Self {
            config,
            limits,
            connected: false,
            pressed: HashSet::new(),
            linear: 0.0,
            angular: 0.0,
            held_off: false,
        }
    }

    pub fn connected(&self) -> bool {
        self.connected
    }

    /// Whether the deadman button is held on a connected pad.
    pub fn armed(&self) -> bool {
        self.connected && self.pressed.contains(&self.config.deadman)
    }

    /// Whether the stick is held off: it has not been back at rest since the last reset or
    /// regain of control.
    pub fn held_off(&self) -> bool {
        self.held_off
    }

    /// The stick inside the deadzone on both driving axes.
    fn at_rest(&self) -> bool {
        let c = &self.config;
        shape(self.linear, c.deadzone, c.expo) == 0.0
            && shape(self.angular, c.deadzone, c.expo) == 0.0
    }

    /// A reset or a regain of control: the stick counts again once it has been at rest.
    pub fn hold_off(&mut self) {
        self.held_off = !self.at_rest();
    }

    /// Feeds one event; returns the action it triggers, if any.
    pub fn on_event(&mut self, ev: PadEvent) -> Option<PadAction> {
        match ev {
            PadEvent::Connected => {
                self.connected = true;
                None
            }
            PadEvent::Disconnected => {
                // Losing the pad always stops, armed or not, and forgets what was held.
                *self = PadMapper::new(self.config.clone(), self.limits);
                Some(PadAction::Stop)
            }
            PadEvent::Moved(axis, v) => {
                self.connected = true;
                let v = if v.is_finite() {
                    v.clamp(-1.0, 1.0)
                } else {
                    0.0
                };
                if axis == self.config.linear_axis {
                    self.linear = v;
                } else if axis == self.config.angular_axis {
                    self.angular = v;
                }
                if self.held_off && self.at_rest() {
                    self.held_off = false;
                }
                None
            }
            PadEvent::Pressed(b) => {
                self.connected = true;
                self.pressed.insert(b);
                let c = &self.config;
                // E-stop first: it wins over anything pressed with it.
                if b == c.estop {
                    Some(PadAction::Estop)
                } else if b == c.estop_reset {
                    self.hold_off();
                    Some(PadAction::EstopReset)
                } else if b == c.take_control {
                    self.hold_off();
                    Some(PadAction::TakeControl)
                } else if b == c.release_control {
                    Some(PadAction::ReleaseControl)
                } else if b == c.mark {
                    Some(PadAction::Mark)
                } else {
                    None
                }
            }
            PadEvent::Released(b) => {
                self.pressed.remove(&b);
                (b == self.config.deadman).then_some(PadAction::Stop)
            }
        }
    }

    /// The command the pad asks for now: `None` while the deadman is not held, a stop while
    /// the stick is held off.
    pub fn command(&self) -> Option<Twist> {
        if !self.armed() {
            return None;
        }
        if self.held_off {
            return Some(Twist::ZERO);
        }
        let c = &self.config;
        let scale = if self.pressed.contains(&c.fast) {
            c.fast_scale
        } else {
            c.slow_scale
        };
        let v = shape(self.linear, c.deadzone, c.expo) * scale * self.limits.max_linear_mps;
        // Stick right is positive; turning right is a negative (clockwise) yaw rate.
        let w = -shape(self.angular, c.deadzone, c.expo) * scale * self.limits.max_angular_rps;
        self.limits.clamp(Twist::new(v, w))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mapper() -> PadMapper {
        let mut m = PadMapper::new(
            PadConfig::default(),
            crate::robot::RobotDescription::storm().limits,
        );
        m.on_event(PadEvent::Connected);
        m
    }

    #[test]
    fn shape_has_a_deadzone_and_an_expo_curve() {
        assert_eq!(shape(0.05, 0.1, 0.3), 0.0);
        assert_eq!(shape(-0.1, 0.1, 0.3), 0.0);
        assert!((shape(1.0, 0.1, 0.3) - 1.0).abs() < 1e-12);
        assert!((shape(-1.0, 0.1, 0.3) + 1.0).abs() < 1e-12);
        // Expo: finer near the centre than linear.
        let half = shape(0.55, 0.1, 0.3);
        assert!(half < 0.5 && half > 0.3, "{half}");
        assert!((shape(0.55, 0.1, 0.0) - 0.5).abs() < 1e-12);
        assert_eq!(shape(f64::NAN, 0.1, 0.3), 0.0);
        assert_eq!(shape(7.0, 0.1, 0.3), 1.0);
    }

    #[test]
    fn the_deadman_must_be_held_to_drive() {
        let mut m = mapper();
        m.on_event(PadEvent::Moved(Axis::LeftStickY, 1.0));
        assert_eq!(m.command(), None);
        m.on_event(PadEvent::Pressed(Button::LeftBumper));
        assert_eq!(m.command(), Some(Twist::new(0.5, 0.0)));
        assert_eq!(
            m.on_event(PadEvent::Released(Button::LeftBumper)),
            Some(PadAction::Stop)
        );
        assert_eq!(m.command(), None);
    }

    #[test]
    fn stick_directions_scales_and_limits() {
        let mut m = mapper();
        m.on_event(PadEvent::Pressed(Button::LeftBumper));
        m.on_event(PadEvent::Moved(Axis::LeftStickX, -1.0)); // left
        m.on_event(PadEvent::Moved(Axis::LeftStickY, -1.0)); // back
        let c = m.command().unwrap();
        assert_eq!(c, Twist::new(-0.5, 0.5), "back and counter-clockwise");
        m.on_event(PadEvent::Pressed(Button::RightBumper));
        assert_eq!(
            m.command().unwrap(),
            Twist::new(-1.0, 1.0),
            "fast scale reaches the limits"
        );
        m.on_event(PadEvent::Moved(Axis::LeftStickY, 3.0));
        assert!(m.command().unwrap().v <= 1.0);
        m.on_event(PadEvent::Moved(Axis::LeftStickY, f64::NAN));
        assert_eq!(m.command().unwrap().v, 0.0, "a NaN axis reads as centred");
    }

    #[test]
    fn buttons_map_to_actions_and_estop_wins() {
        let mut m = mapper();
        assert_eq!(
            m.on_event(PadEvent::Pressed(Button::Start)),
            Some(PadAction::TakeControl)
        );
        assert_eq!(
            m.on_event(PadEvent::Pressed(Button::East)),
            Some(PadAction::Estop)
        );
        assert_eq!(
            m.on_event(PadEvent::Pressed(Button::North)),
            Some(PadAction::EstopReset)
        );
        assert_eq!(
            m.on_event(PadEvent::Pressed(Button::Select)),
            Some(PadAction::ReleaseControl)
        );
        assert_eq!(
            m.on_event(PadEvent::Pressed(Button::West)),
            Some(PadAction::Mark)
        );
        assert_eq!(m.on_event(PadEvent::Pressed(Button::South)), None);
    }

    #[test]
    fn a_pad_that_disconnects_mid_drive_stops_the_robot() {
        let mut m = mapper();
        m.on_event(PadEvent::Pressed(Button::LeftBumper));
        m.on_event(PadEvent::Moved(Axis::LeftStickY, 0.8));
        assert!(m.command().unwrap().v > 0.3);
        assert_eq!(m.on_event(PadEvent::Disconnected), Some(PadAction::Stop));
        assert_eq!(m.command(), None);
        assert!(!m.connected());
        // Plugged back in: nothing moves until the deadman is pressed again.
        m.on_event(PadEvent::Connected);
        m.on_event(PadEvent::Moved(Axis::LeftStickY, 0.8));
        assert_eq!(m.command(), None);
    }

    #[test]
    fn a_stick_held_through_a_reset_drives_only_after_it_comes_back_to_rest() {
        let mut m = mapper();
        m.on_event(PadEvent::Pressed(Button::LeftBumper));
        m.on_event(PadEvent::Moved(Axis::LeftStickY, -1.0));
        assert_eq!(m.command(), Some(Twist::new(-0.5, 0.0)));
        // E-stop, then its reset with the stick still pulled back: a stop, not -0.5 m/s.
        assert_eq!(
            m.on_event(PadEvent::Pressed(Button::East)),
            Some(PadAction::Estop)
        );
        m.on_event(PadEvent::Released(Button::East));
        assert_eq!(
            m.on_event(PadEvent::Pressed(Button::North)),
            Some(PadAction::EstopReset)
        );
        assert!(m.held_off());
        assert_eq!(m.command(), Some(Twist::ZERO));
        // Easing off, turning, letting go of the deadman and pressing it again: still held.
        m.on_event(PadEvent::Moved(Axis::LeftStickY, -0.5));
        m.on_event(PadEvent::Moved(Axis::LeftStickX, 0.8));
        m.on_event(PadEvent::Released(Button::LeftBumper));
        m.on_event(PadEvent::Pressed(Button::LeftBumper));
        assert_eq!(m.command(), Some(Twist::ZERO));
        // One axis back to rest is not enough; both inside the deadzone is.
        m.on_event(PadEvent::Moved(Axis::LeftStickY, 0.0));
        assert_eq!(m.command(), Some(Twist::ZERO));
        m.on_event(PadEvent::Moved(Axis::LeftStickX, 0.05));
        assert!(!m.held_off());
        assert_eq!(m.command(), Some(Twist::ZERO));
        // From rest, the stick drives again.
        m.on_event(PadEvent::Moved(Axis::LeftStickY, -1.0));
        assert_eq!(m.command(), Some(Twist::new(-0.5, 0.0)));
    }

    #[test]
    fn taking_control_holds_a_deflected_stick_off_and_a_centred_one_not() {
        let mut m = mapper();
        m.on_event(PadEvent::Pressed(Button::LeftBumper));
        m.on_event(PadEvent::Moved(Axis::LeftStickY, 1.0));
        assert_eq!(
            m.on_event(PadEvent::Pressed(Button::Start)),
            Some(PadAction::TakeControl)
        );
        assert_eq!(m.command(), Some(Twist::ZERO));
        m.on_event(PadEvent::Moved(Axis::LeftStickY, 0.0));
        m.on_event(PadEvent::Moved(Axis::LeftStickY, 1.0));
        assert_eq!(m.command(), Some(Twist::new(0.5, 0.0)));
        // A reset with the stick at rest holds nothing off.
        m.on_event(PadEvent::Moved(Axis::LeftStickY, 0.0));
        m.on_event(PadEvent::Pressed(Button::North));
        assert!(!m.held_off());
        m.on_event(PadEvent::Moved(Axis::LeftStickY, 1.0));
        assert_eq!(m.command(), Some(Twist::new(0.5, 0.0)));
    }

    #[test]
    fn configs_remap_and_are_checked() {
        let cfg: PadConfig = serde_json::from_str(
            r#"{"deadman": "right_trigger", "linear_axis": "right_stick_y", "deadzone": 0.2}"#,
        )
        .unwrap();
        assert_eq!(cfg.deadman, Button::RightTrigger);
        assert_eq!(cfg.expo, 0.3, "unset fields keep their defaults");
        cfg.check().unwrap();
        let mut m = PadMapper::new(cfg, crate::robot::RobotDescription::storm().limits);
        m.on_event(PadEvent::Pressed(Button::RightTrigger));
        m.on_event(PadEvent::Moved(Axis::RightStickY, 1.0));
        assert_eq!(m.command().unwrap().v, 0.5);
        assert!(serde_json::from_str::<PadConfig>(r#"{"deadman": "big_red_button"}"#).is_err());
        assert!(serde_json::from_str::<PadConfig>(r#"{"deadzon": 0.2}"#).is_err());
        let bad = PadConfig {
            deadzone: 1.5,
            ..PadConfig::default()
        };
        assert!(bad.check().unwrap_err().contains("deadzone"));
    }
}
