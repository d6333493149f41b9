//! The station's gamepad: gilrs on a named thread, feeding the pure [`PadMapper`] and talking
//! to the control loop as client 0. Hot-plug: the first pad connected is used; when it goes
//! away the robot stops at once. Rumble follows the predictor's alert, on pads that support
//! force feedback, and never delays a command (it is set between events, not awaited).

use super::mapping::{Axis, Button, PadAction, PadConfig, PadEvent, PadMapper};
use crate::geom::Twist;
use crate::robot::Limits;
use crate::runtime::predict::LivePrediction;
use crate::runtime::{ClientId, ControlError, ControlHandle};
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio::sync::watch;

/// The gamepad's client id in the control loop.
pub const GAMEPAD_CLIENT: ClientId = ClientId::GAMEPAD;
/// How often a held command is resent (the deadman needs fresh commands).
const SEND_PERIOD: Duration = Duration::from_millis(50);

fn button(b: gilrs::Button) -> Option<Button> {
    use gilrs::Button as G;
    Some(match b {
        G::South => Button::South,
        G::East => Button::East,
        G::North => Button::North,
        G::West => Button::West,
        G::LeftTrigger => Button::LeftBumper,
        G::RightTrigger => Button::RightBumper,
        G::LeftTrigger2 => Button::LeftTrigger,
        G::RightTrigger2 => Button::RightTrigger,
        G::Select => Button::Select,
        G::Start => Button::Start,
        G::Mode => Button::Mode,
        G::LeftThumb => Button::LeftThumb,
        G::RightThumb => Button::RightThumb,
        G::DPadUp => Button::DPadUp,
        G::DPadDown => Button::DPadDown,
        G::DPadLeft => Button::DPadLeft,
        G::DPadRight => Button::DPadRight,
        _ => return None,
    })
}

fn axis(a: gilrs::Axis) -> Option<Axis> {
    use gilrs::Axis as G;
    Some(match a {
        G::LeftStickX => Axis::LeftStickX,
        G::LeftStickY => Axis::LeftStickY,
        G::RightStickX => Axis::RightStickX,
        G::RightStickY => Axis::RightStickY,
        _ => return None,
    })
}

/// The gilrs event as a pad event, if it is one we use.
fn pad_event(e: &gilrs::EventType) -> Option<PadEvent> {
    use gilrs::EventType as E;
    match e {
        E::Connected => Some(PadEvent::Connected),
        E::Disconnected => Some(PadEvent::Disconnected),
        E::ButtonPressed(b, _) => button(*b).map(PadEvent::Pressed),
        E::ButtonReleased(b, _) => button(*b).map(PadEvent::Released),
        E::AxisChanged(a, v, _) => axis(*a).map(|a| PadEvent::Moved(a, *v as f64)),
        _ => None,
    }
}

/// The station's gamepad as the dashboard shows it.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, schemars::JsonSchema)]
pub struct PadStatus {
    pub connected: bool,
    pub name: Option<String>,
    /// Battery as gilrs reports it (`wired`, `charging 80 %`, `discharging 40 %`, ...).
    pub battery: Option<String>,
    pub in_control: bool,
}

/// Where pad events come from: gilrs on the station, or a script in tests.
pub trait PadSource: Send + 'static {
    /// Name and battery of the pad in use, if one is.
    fn describe(&self) -> Option<(String, Option<String>)>;
    /// The next event of the pad in use, waiting at most `timeout`.
    fn next_event(&mut self, timeout: Duration) -> Option<PadEvent>;
    /// Rumble at `level` (0 = off .. 1); a no-op on pads without force feedback.
    fn rumble(&mut self, level: f64);
}

/// gilrs: the first pad connected is the one in use; rumble through `gilrs::ff`.
pub struct GilrsSource {
    gilrs: gilrs::Gilrs,
    active: Option<gilrs::GamepadId>,
    rumble: Rumble,
    /// A Connected event to deliver for a pad that was there before we started.
    pending: Option<PadEvent>,
}

impl GilrsSource {
    /// Fails without gamepad support on this machine (no udev, no permission).
    pub fn new() -> Result<Self, String> {
        let gilrs = gilrs::Gilrs::new().map_err(|e| e.to_string())?;
        let first = gilrs.gamepads().next().map(|(id, pad)| {
            tracing::info!(name = pad.name(), "gamepad found");
            id
        });
        Ok(Self {
            gilrs,
            active: first,
            rumble: Rumble::default(),
            pending: first.map(|_| PadEvent::Connected),
        })
    }
}

impl PadSource for GilrsSource {
    fn describe(&self) -> Option<(String, Option<String>)> {
        let pad = self.gilrs.connected_gamepad(self.active?)?;
        let battery = match pad.power_info() {
            gilrs::PowerInfo::Wired => Some("wired".to_string()),
            gilrs::PowerInfo::Discharging(p) => Some(format!("discharging {p} %")),
            gilrs::PowerInfo::Charging(p) => Some(format!("charging {p} %")),
            gilrs::PowerInfo::Charged => Some("charged".to_string()),
            gilrs::PowerInfo::Unknown => None,
        };
        Some((pad.name().to_string(), battery))
    }

    fn next_event(&mut self, timeout: Duration) -> Option<PadEvent> {
        if let Some(e) = self.pending.take() {
            return Some(e);
        }
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            let ev = self.gilrs.next_event_blocking(Some(left))?;
            if self.active.is_none() && matches!(ev.event, gilrs::EventType::Connected) {
                tracing::info!(name = self.gilrs.gamepad(ev.id).name(), "gamepad connected");
                self.active = Some(ev.id);
            }
            if Some(ev.id) != self.active {
                continue;
            }
            if let Some(pe) = pad_event(&ev.event) {
                if pe == PadEvent::Disconnected {
                    tracing::warn!("gamepad disconnected");
                    self.active = None;
                    self.rumble.stop();
                }
                return Some(pe);
            }
        }
    }

    fn rumble(&mut self, level: f64) {
        if let Some(id) = self.active {
            self.rumble.set(&mut self.gilrs, id, level);
        }
    }
}

/// Starts the gamepad thread on `source`.
/// What the gamepad thread talks to.
pub struct PadLinks {
    pub control: ControlHandle,
    /// For rumble.
    pub predictions: watch::Receiver<Option<Arc<LivePrediction>>>,
    pub shutdown: watch::Receiver<bool>,
    /// Where the pad's state is published for the dashboard.
    pub status: watch::Sender<PadStatus>,
    pub runtime: tokio::runtime::Handle,
    /// Where the mark button's presses go (the API writes them to the recording and the
    /// trial's log); a press while the queue is full is dropped with a warning.
    pub marks: tokio::sync::mpsc::Sender<()>,
}

pub fn spawn(
    source: Box<dyn PadSource>,
    config: PadConfig,
    limits: Limits,
    links: PadLinks,
) -> std::io::Result<std::thread::JoinHandle<()>> {
    std::thread::Builder::new()
        .name("gamepad".into())
        .spawn(move || run(source, PadMapper::new(config, limits), links))
}

fn run(mut source: Box<dyn PadSource>, mut mapper: PadMapper, links: PadLinks) {
    let PadLinks {
        control,
        predictions,
        shutdown,
        status,
        runtime: rt,
        marks,
    } = links;
    let mut seq = 0u64;
    let mut last_sent = Instant::now() - SEND_PERIOD;
    let mut last_cmd: Option<Twist> = None;
    // A command failed for more than a refusal, and was said.
    let mut cmd_failed = false;
    loop {
        if *shutdown.borrow() || shutdown.has_changed().is_err() {
            break;
        }
        // One event at a time, so that a stick in constant motion still sends commands.
        if let Some(pe) = source.next_event(Duration::from_millis(10)) {
            match mapper.on_event(pe) {
                Some(PadAction::Mark) if marks.try_send(()).is_err() => {
                    tracing::warn!("gamepad mark dropped: marks come faster than they are written");
                }
                Some(PadAction::Mark) => {}
                Some(action) => act(
                    &rt,
                    &control,
                    action,
                    pe == PadEvent::Disconnected,
                    &mut seq,
                ),
                None => {}
            }
        }
        // A changed command goes out at once; a held one is repeated for the deadman.
        if let Some(cmd) = mapper.command() {
            if Some(cmd) != last_cmd || last_sent.elapsed() >= SEND_PERIOD {
                seq += 1;
                match rt.block_on(control.cmd(GAMEPAD_CLIENT, cmd, seq)) {
                    // Refused while another client holds control: nothing to do but try again.
                    Ok(()) | Err(ControlError::ControlHeld { .. } | ControlError::NotInControl) => {
                        cmd_failed = false;
                    }
                    // Anything else (the control loop gone) is said once, and not at shutdown.
                    Err(e) => {
                        if !cmd_failed && !*shutdown.borrow() {
                            tracing::warn!(error = %e, "gamepad command failed");
                        }
                        cmd_failed = true;
                    }
                }
                last_sent = Instant::now();
                last_cmd = Some(cmd);
            }
        } else {
            last_cmd = None;
        }
        let level = predictions.borrow().as_ref().map_or(0.0, |p| p.alert.level);
        let in_control = control.state().borrow().controller == Some(GAMEPAD_CLIENT);
        source.rumble(if in_control && mapper.connected() {
            level
        } else {
            0.0
        });
        let (name, battery) = match (mapper.connected(), source.describe()) {
            (true, Some((n, b))) => (Some(n), b),
            _ => (None, None),
        };
        let now = PadStatus {
            connected: mapper.connected(),
            name,
            battery,
            in_control,
        };
        status.send_if_modified(|s| {
            let changed = *s != now;
            *s = now;
            changed
        });
    }
    source.rumble(0.0);
    rt.block_on(control.gone(GAMEPAD_CLIENT));
    tracing::info!("gamepad thread stopped");
}

/// A scripted pad for tests: events sent on the channel, rumble levels recorded.
pub struct ScriptedPad {
    events: std::sync::mpsc::Receiver<PadEvent>,
    /// The last rumble level set, as f64 bits.
    pub rumble: Arc<std::sync::atomic::AtomicU64>,
}

impl ScriptedPad {
    pub fn new() -> (
        Self,
        std::sync::mpsc::Sender<PadEvent>,
        Arc<std::sync::atomic::AtomicU64>,
    ) {
        let (tx, rx) = std::sync::mpsc::channel();
        let rumble = Arc::new(std::sync::atomic::AtomicU64::new(0));
        (
            Self {
                events: rx,
                rumble: rumble.clone(),
            },
            tx,
            rumble,
        )
    }
}

impl PadSource for ScriptedPad {
    fn describe(&self) -> Option<(String, Option<String>)> {
        Some(("scripted pad".to_string(), None))
    }

    fn next_event(&mut self, timeout: Duration) -> Option<PadEvent> {
        self.events.recv_timeout(timeout).ok()
    }

    fn rumble(&mut self, level: f64) {
        self.rumble
            .store(level.to_bits(), std::sync::atomic::Ordering::Relaxed);
    }
}

fn act(
    rt: &tokio::runtime::Handle,
    control: &ControlHandle,
    action: PadAction,
    gone: bool,
    seq: &mut u64,
) {
    let r = rt.block_on(async {
        match action {
            PadAction::TakeControl => control.take_control(GAMEPAD_CLIENT, true).await,
            PadAction::ReleaseControl => control.release_control(GAMEPAD_CLIENT).await,
            PadAction::Estop => control.estop(GAMEPAD_CLIENT).await,
            PadAction::EstopReset => control.estop_reset(GAMEPAD_CLIENT, true).await,
            // The run loop hands marks to the API; none reach here.
            PadAction::Mark => Ok(()),
            PadAction::Stop if gone => {
                control.gone(GAMEPAD_CLIENT).await;
                Ok(())
            }
            PadAction::Stop => {
                *seq += 1;
                control.cmd(GAMEPAD_CLIENT, Twist::ZERO, *seq).await
            }
        }
    });
    if let Err(e) = r {
        tracing::info!(?action, error = %e, "gamepad request refused");
    }
}

/// A strong rumble whose strength follows the alert level; replaced only when the level
/// changes noticeably.
#[derive(Default)]
struct Rumble {
    effect: Option<gilrs::ff::Effect>,
    level: f64,
    unsupported: bool,
}

impl Rumble {
    fn set(&mut self, gilrs: &mut gilrs::Gilrs, id: gilrs::GamepadId, level: f64) {
        if self.unsupported || (level - self.level).abs() < 0.05 {
            return;
        }
        self.level = level;
        self.stop();
        if level <= 0.0 {
            return;
        }
        if !gilrs.gamepad(id).is_ff_supported() {
            self.unsupported = true;
            tracing::info!("this gamepad has no force feedback: no rumble");
            return;
        }
        use gilrs::ff::{BaseEffect, BaseEffectType, EffectBuilder, Repeat, Replay, Ticks};
        let magnitude = (level.clamp(0.0, 1.0) * u16::MAX as f64) as u16;
        let effect = EffectBuilder::new()
            .add_effect(BaseEffect {
                kind: BaseEffectType::Strong { magnitude },
                scheduling: Replay {
                    play_for: Ticks::from_ms(200),
                    with_delay: Ticks::from_ms(100),
                    ..Default::default()
                },
                envelope: Default::default(),
            })
            .repeat(Repeat::Infinitely)
            .gamepads(&[id])
            .finish(gilrs);
        match effect.and_then(|e| e.play().map(|_| e)) {
            Ok(e) => self.effect = Some(e),
            Err(e) => {
                tracing::warn!(error = %e, "rumble failed; turning it off");
                self.unsupported = true;
            }
        }
    }

    fn stop(&mut self) {
        if let Some(e) = self.effect.take() {
            // Fails only when gilrs's force-feedback thread has ended, and then nothing
            // plays any more: nothing to stop.
            e.stop().ok();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gilrs_buttons_and_axes_become_pad_events() {
        // gilrs's LeftTrigger is the bumper; LeftTrigger2 the analogue trigger.
        assert_eq!(button(gilrs::Button::LeftTrigger), Some(Button::LeftBumper));
        assert_eq!(
            button(gilrs::Button::RightTrigger2),
            Some(Button::RightTrigger)
        );
        assert_eq!(button(gilrs::Button::Unknown), None);
        assert_eq!(axis(gilrs::Axis::LeftStickY), Some(Axis::LeftStickY));
        assert_eq!(axis(gilrs::Axis::Unknown), None);
        assert_eq!(
            pad_event(&gilrs::EventType::Disconnected),
            Some(PadEvent::Disconnected)
        );
        assert_eq!(
            pad_event(&gilrs::EventType::Connected),
            Some(PadEvent::Connected)
        );
    }
}
