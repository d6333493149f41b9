//! How links reach and pace a robot: connection attempts bounded by a timeout, jittered
//! backoff between them, and the pacing of commands (a new one at once, the one in force at
//! the link's period, silence while nobody drives where the link is shared).

use super::{RobotCommand, CONNECT_TIMEOUT};
use crate::geom::Twist;
use std::time::Instant;
use tokio::sync::watch;

/// First and longest wait between connection attempts of a link that reconnects.
pub const RECONNECT_BACKOFF: (std::time::Duration, std::time::Duration) = (
    std::time::Duration::from_millis(250),
    std::time::Duration::from_secs(2),
);
/// A connection that stayed up this long resets the backoff to its first step.
pub const HEALTHY_RESET: std::time::Duration = std::time::Duration::from_secs(60);

/// When to try connecting again: exponential steps from [`RECONNECT_BACKOFF`]'s first to
/// its cap, each wait drawn in the upper half of its step (jitter, so a fleet of clients
/// does not reconnect in lockstep), reset once a connection stayed up for
/// [`HEALTHY_RESET`]. The first attempt after a healthy connection is lost is immediate.
#[derive(Debug, Clone)]
pub struct Backoff {
    step: std::time::Duration,
    connected_at: Option<Instant>,
}

impl Default for Backoff {
    fn default() -> Self {
        Self {
            step: RECONNECT_BACKOFF.0,
            connected_at: None,
        }
    }
}

impl Backoff {
    /// The wait before the next attempt after a failed one; the step then doubles.
    pub fn failed(&mut self) -> std::time::Duration {
        let step = self.step;
        self.step = (self.step * 2).min(RECONNECT_BACKOFF.1);
        jitter(step)
    }

    /// A connection came up at `now`.
    pub fn connected(&mut self, now: Instant) {
        self.connected_at = Some(now);
    }

    /// The connection that came up is gone at `now`: the wait before the next attempt
    /// (none if it had been up for a healthy minute; the step is reset then).
    pub fn lost(&mut self, now: Instant) -> std::time::Duration {
        let up = self
            .connected_at
            .take()
            .map_or(std::time::Duration::ZERO, |at| now.duration_since(at));
        if up >= HEALTHY_RESET {
            self.step = RECONNECT_BACKOFF.0;
            std::time::Duration::ZERO
        } else {
            self.failed()
        }
    }

    /// The current step (for logs and tests).
    pub fn step(&self) -> std::time::Duration {
        self.step
    }
}

/// A wait drawn uniformly in `[step / 2, step]`.
fn jitter(step: std::time::Duration) -> std::time::Duration {
    use rand::Rng;
    let f: f64 = rand::rng().random_range(0.5..=1.0);
    step.mul_f64(f)
}

/// A websocket to a robot-side peer, as the clients open them (Nagle off).
pub type ClientSocket =
    tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;

/// Why a connection attempt failed.
#[derive(Debug)]
pub enum ConnectError {
    /// The peer answered with HTTP 401: the token is wrong (retrying will not help).
    Refused,
    /// Anything else, in words (unreachable, reset, no answer within the timeout).
    Failed(String),
}

/// One connection attempt to `url`: it runs to completion or to [`CONNECT_TIMEOUT`].
pub async fn connect(url: &str) -> Result<ClientSocket, ConnectError> {
    let attempt = tokio::time::timeout(
        CONNECT_TIMEOUT,
        tokio_tungstenite::connect_async_with_config(url, None, true),
    )
    .await;
    match attempt {
        Ok(Ok((ws, _))) => Ok(ws),
        Ok(Err(tokio_tungstenite::tungstenite::Error::Http(r))) if r.status() == 401 => {
            Err(ConnectError::Refused)
        }
        Ok(Err(e)) => Err(ConnectError::Failed(e.to_string())),
        Err(_) => Err(ConnectError::Failed(format!(
            "no answer within {} s",
            CONNECT_TIMEOUT.as_secs()
        ))),
    }
}

/// Resolves when the command sender is dropped (the control loop stopped), whatever the
/// commands do meanwhile: a link that waits for this is never woken by command traffic.
pub async fn control_gone(commands: &mut watch::Receiver<RobotCommand>) {
    while commands.changed().await.is_ok() {}
}

/// What a link shared with other command sources sends while nobody drives.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum CmdIdle {
    /// Stops at the link's rate, always (the robot hears only us).
    Stop,
    /// A second of stops after the last driving, then nothing, so that other sources
    /// (navigation, a joystick on the robot) are not overridden.
    #[default]
    Silent,
}

impl std::str::FromStr for CmdIdle {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "stop" => Ok(CmdIdle::Stop),
            "silent" => Ok(CmdIdle::Silent),
            other => Err(format!("{other:?}: expected stop or silent")),
        }
    }
}

/// When a link sends a command: a new one (other motion or another operator `seq`) at once,
/// then the one in force every `period`; with [`CmdIdle::Silent`], nothing once nobody has
/// driven for [`Pacer::IDLE_STOPS`]. Pure: time comes in as `now`.
#[derive(Debug, Clone)]
pub struct Pacer {
    period: std::time::Duration,
    idle: CmdIdle,
    sent: Option<(Twist, u64)>,
    /// When a new command last went at once (periodic sends do not count: an operator's
    /// command right after one is not held back).
    changed_at: Option<Instant>,
    next: Option<Instant>,
    active_until: Option<Instant>,
}

impl Pacer {
    /// Stops sent after the last driving before a silent link goes quiet.
    pub const IDLE_STOPS: std::time::Duration = std::time::Duration::from_secs(1);

    pub fn new(period: std::time::Duration, idle: CmdIdle) -> Self {
        Self {
            period,
            idle,
            sent: None,
            changed_at: None,
            next: None,
            active_until: None,
        }
    }

    /// When the next periodic send is due (now, before the first).
    pub fn due(&self, now: Instant) -> Instant {
        self.next.unwrap_or(now)
    }

    fn allowed(&mut self, c: &RobotCommand, now: Instant) -> bool {
        if c.active {
            self.active_until = Some(now + Self::IDLE_STOPS);
        }
        self.idle == CmdIdle::Stop || self.active_until.is_some_and(|until| now < until)
    }

    fn send(&mut self, c: &RobotCommand, now: Instant) -> Twist {
        let twist = c.in_force_at(now);
        self.sent = Some((twist, c.seq));
        self.next = Some(now + self.period);
        twist
    }

    /// The command changed: what to send at once, if it is new. A new command closer than
    /// half a period to the last new one sent at once waits for that moment (the link's
    /// rate is a cap too: a client sending 500 commands a second does not fill a slow
    /// link; an operator's 20 Hz goes at once).
    pub fn on_change(&mut self, c: &RobotCommand, now: Instant) -> Option<Twist> {
        let new = self
            .sent
            .is_none_or(|(twist, seq)| twist != c.in_force_at(now) || seq != c.seq);
        if !(self.allowed(c, now) && new) {
            return None;
        }
        let soonest = self.changed_at.map(|at| at + self.period / 2);
        match soonest {
            Some(at) if now < at => {
                self.next = Some(self.next.map_or(at, |n| n.min(at)));
                None
            }
            _ => {
                self.changed_at = Some(now);
                Some(self.send(c, now))
            }
        }
    }

    /// The period is up: what to send, if anything.
    pub fn on_tick(&mut self, c: &RobotCommand, now: Instant) -> Option<Twist> {
        if self.allowed(c, now) {
            Some(self.send(c, now))
        } else {
            self.next = Some(now + self.period);
            None
        }
    }

    /// A stop sent outside the pacing (the first word on a new connection).
    pub fn sent_stop(&mut self, now: Instant) {
        self.sent = Some((Twist::ZERO, 0));
        self.next = Some(now + self.period);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    fn cmd(v: f64, seq: u64, at: Instant, active: bool) -> RobotCommand {
        RobotCommand {
            twist: Twist::new(v, 0.0),
            issued: at,
            seq,
            active,
            estop: false,
        }
    }

    #[test]
    fn a_new_command_goes_at_once_then_the_one_in_force_at_the_period() {
        let t0 = Instant::now();
        let ms = |n: u64| t0 + Duration::from_millis(n);
        let mut p = Pacer::new(Duration::from_millis(20), CmdIdle::Stop);
        p.sent_stop(t0);
        assert_eq!(p.due(t0), ms(20));
        let go = |v: f64| Some(Twist::new(v, 0.0));
        // New motion: at once (even right after a periodic send), and the period restarts.
        assert_eq!(p.on_change(&cmd(0.3, 1, ms(12), true), ms(12)), go(0.3));
        assert_eq!(p.due(ms(12)), ms(32));
        // The same command re-issued (a telemetry sample, a health change): not again.
        assert_eq!(p.on_change(&cmd(0.3, 1, ms(15), true), ms(15)), None);
        // The operator's next command with the same motion is new (its seq is echoed), but
        // closer than half a period to the last send: it goes at that moment, not at once.
        assert_eq!(p.on_change(&cmd(0.3, 2, ms(16), true), ms(16)), None);
        assert_eq!(p.due(ms(16)), ms(22));
        assert_eq!(p.on_tick(&cmd(0.3, 2, ms(16), true), ms(22)), go(0.3));
        // At the period, whatever is in force; past the watchdog that is a stop.
        assert_eq!(p.on_tick(&cmd(0.3, 2, ms(16), true), ms(42)), go(0.3));
        assert_eq!(p.on_tick(&cmd(0.3, 2, ms(16), true), ms(600)), go(0.0));
        // 500 new commands a second: at most one send per half period.
        let mut sends = 0;
        for k in 0..500u64 {
            let now = ms(1000 + 2 * k);
            let c = cmd(0.2, 100 + k, now, true);
            sends += p.on_change(&c, now).is_some() as u32;
            if p.due(now) <= now {
                sends += p.on_tick(&c, now).is_some() as u32;
            }
        }
        assert!(sends <= 100, "{sends} sends in 1 s at a 20 ms period");
    }

    #[test]
    fn a_silent_link_sends_a_second_of_stops_after_the_last_driving_then_nothing() {
        let t0 = Instant::now();
        let ms = |n: u64| t0 + Duration::from_millis(n);
        let mut p = Pacer::new(Duration::from_millis(50), CmdIdle::Silent);
        p.sent_stop(t0);
        // Nobody drove yet: silent.
        assert_eq!(p.on_tick(&cmd(0.0, 0, ms(50), false), ms(50)), None);
        assert_eq!(
            p.on_change(&cmd(0.4, 1, ms(60), true), ms(60)),
            Some(Twist::new(0.4, 0.0))
        );
        // Control ends at 100 ms: stops until 1.1 s, then nothing.
        assert_eq!(
            p.on_change(&cmd(0.0, 1, ms(100), true), ms(100)),
            Some(Twist::ZERO)
        );
        assert_eq!(
            p.on_tick(&cmd(0.0, 1, ms(150), false), ms(150)),
            Some(Twist::ZERO)
        );
        assert_eq!(
            p.on_tick(&cmd(0.0, 1, ms(1050), false), ms(1050)),
            Some(Twist::ZERO)
        );
        assert_eq!(p.on_tick(&cmd(0.0, 1, ms(1150), false), ms(1150)), None);
        assert_eq!(p.due(ms(1150)), ms(1200), "idle ticks keep the period");
        // The e-stop or a new controller makes it speak again.
        assert_eq!(
            p.on_change(&cmd(0.0, 1, ms(2000), true), ms(2000)),
            None,
            "a stop already went"
        );
        assert_eq!(
            p.on_tick(&cmd(0.0, 1, ms(2050), true), ms(2050)),
            Some(Twist::ZERO)
        );
        // A `stop` link never goes quiet.
        let mut s = Pacer::new(Duration::from_millis(50), CmdIdle::Stop);
        assert_eq!(
            s.on_tick(&cmd(0.0, 0, ms(5000), false), ms(5000)),
            Some(Twist::ZERO)
        );
    }

    #[test]
    fn backoff_doubles_with_jitter_to_its_cap_and_resets_after_a_healthy_minute() {
        let mut b = Backoff::default();
        let mut last = Duration::ZERO;
        for k in 0..8 {
            let step = b.step();
            let wait = b.failed();
            assert!(
                wait >= step / 2 && wait <= step,
                "attempt {k}: {wait:?} of {step:?}"
            );
            assert!(step >= last && step <= RECONNECT_BACKOFF.1);
            last = step;
        }
        assert_eq!(b.step(), RECONNECT_BACKOFF.1);
        let t0 = Instant::now();
        // A short-lived connection keeps the step: a flapping link does not hammer.
        b.connected(t0);
        let wait = b.lost(t0 + Duration::from_secs(5));
        assert!(wait >= RECONNECT_BACKOFF.1 / 2, "{wait:?}");
        // A healthy minute: the next attempt is immediate and the steps start again.
        b.connected(t0);
        assert_eq!(b.lost(t0 + HEALTHY_RESET), Duration::ZERO);
        assert_eq!(b.step(), RECONNECT_BACKOFF.0);
    }
}
