//! One verdict per moment. Each cycle's alert (from the ensemble's share of failing
//! futures, [`Alert::from_ensemble`]) goes through one rule before anyone
//! sees it, and the Prediction card, the map's path and banner and the gamepad's rumble
//! all show what comes out:
//!
//! - a failure is called at once (a warning is never delayed);
//! - it is withdrawn only once the futures have been safe for [`Caller::CLEAR_AFTER`]
//!   (hysteresis: a verdict that flips between safe and collision every cycle reads as
//!   noise, and the operator stops believing either); meanwhile it is shown as clearing;
//! - a called failure keeps its kind for [`Caller::KIND_HOLD`] against another kind that is
//!   no worse (futures split between a collision and getting stuck read as one danger,
//!   not as a headline that changes three times a second); a worse one is called at once;
//! - a cycle that ran out of time (`unknown`) neither calls nor clears a failure held;
//! - `stuck` from the first moments of a prediction (too little progress within the stuck
//!   window) is not called while the robot's ground motion, measured from its poses and not
//!   its track encoders, makes the progress the predictor's own stuck rule asks (its
//!   `stuck_ratio` of the command): there the model is wrong about the present, and the
//!   trust figure says so; a stuck further ahead is called as any failure.
//!
//! Pure: the caller passes the server's clock.

use crate::geom::Twist;
use crate::predict::ensemble::Ensemble;
use crate::predict::{Prediction, Verdict};
use serde::Serialize;

/// The verdict of the moment, as every view shows it.
#[derive(Debug, Clone, PartialEq, Serialize, schemars::JsonSchema)]
pub struct Call {
    /// `ok`, a failure kind, or `unknown` (the cycle ran out of time).
    pub verdict: Verdict,
    /// Seconds to the failure, when one is called.
    pub time_to_failure: Option<f64>,
    /// With an ensemble: the share of the futures that fail (0 to 1), this cycle.
    pub share: Option<f64>,
    /// The failure is held on although this cycle's futures are safe: it clears once they
    /// have been safe for a second.
    pub clearing: bool,
    /// Why a verdict was not called, in words (a `stuck` while the robot does what it was
    /// told).
    pub note: Option<String>,
}

impl Call {
    /// The call that shows `alert` as it is (no memory: tests, benchmarks, replays).
    pub fn plain(alert: &Alert) -> Call {
        Call::of(alert, false, None)
    }

    /// The alert behind a call: what the banner and the rumble show.
    fn of(alert: &Alert, clearing: bool, note: Option<String>) -> Call {
        Call {
            verdict: alert.kind.unwrap_or(Verdict::Ok),
            time_to_failure: alert.time_to_failure,
            share: alert.probability,
            clearing,
            note,
        }
    }
}

/// The rule with its memory: one per live loop.
#[derive(Debug, Default)]
pub struct Caller {
    /// The failure alert held, and since when the futures are safe (server time).
    held: Option<(Alert, Option<f64>)>,
    /// When the held failure's kind was called (server time).
    kind_since: f64,
}

impl Caller {
    /// A called failure is withdrawn after the futures were safe this long (s).
    pub const CLEAR_AFTER: f64 = 1.0;
    /// A `stuck` this soon after the prediction's start (s, beyond the stuck window) is a
    /// claim about the present.
    pub const STUCK_NOW_MARGIN_S: f64 = 0.5;
    /// A called failure's kind stands this long (s) against a change to a kind no worse.
    pub const KIND_HOLD: f64 = 1.0;
    /// How much higher a new kind's level must be to be called at once.
    pub const WORSE_BY: f64 = 0.05;

    /// Forgets the failure held (the link went: there is no current verdict to hold).
    pub fn withdraw(&mut self) {
        self.held = None;
    }

    /// The call at server time `t` for this cycle's `alert` on the held command `cmd`, with
    /// the robot's `ground` motion (from its poses: [`super::ground`]); `stuck` is the
    /// predictor's stuck window (s) and ratio. Returns the alert everyone shows, and the call.
    pub fn call(
        &mut self,
        t: f64,
        alert: Alert,
        cmd: Twist,
        ground: Option<Twist>,
        (stuck_window_s, stuck_ratio): (f64, f64),
    ) -> (Alert, Call) {
        let mut alert = alert;
        let mut note = None;
        let stuck_now = alert.kind == Some(Verdict::Stuck)
            && alert
                .time_to_failure
                .is_some_and(|f| f <= stuck_window_s + Self::STUCK_NOW_MARGIN_S);
        if stuck_now && ground.is_some_and(|g| super::ground::moves_as_told(g, cmd, stuck_ratio)) {
            note = Some(
                "stuck not called: the robot moves as commanded (the model disagrees: see trust)"
                    .to_string(),
            );
            alert = Alert {
                probability: alert.probability,
                ..Alert::NONE
            };
        }
        let failing = alert.kind.is_some_and(Verdict::is_failure) && alert.level > 0.0;
        let unknown = alert.kind == Some(Verdict::Unknown);
        if failing {
            if let Some((held, _)) = self.held {
                let steady = held.kind != alert.kind
                    && alert.level <= held.level + Self::WORSE_BY
                    && t - self.kind_since < Self::KIND_HOLD;
                if steady {
                    // Still failing, still the kind called: this cycle's level and share.
                    let shown = Alert {
                        level: alert.level,
                        probability: alert.probability,
                        ..held
                    };
                    self.held = Some((shown, None));
                    return (shown, Call::of(&shown, false, note));
                }
                if held.kind != alert.kind {
                    self.kind_since = t;
                }
            } else {
                self.kind_since = t;
            }
            self.held = Some((alert, None));
            return (alert, Call::of(&alert, false, note));
        }
        if let Some((held, safe_since)) = self.held.as_mut() {
            if unknown {
                // No news: the failure stands, and the clock toward clearing does not run.
                *safe_since = None;
                let shown = Alert {
                    probability: alert.probability,
                    ..*held
                };
                return (shown, Call::of(&shown, false, note));
            }
            let since = *safe_since.get_or_insert(t);
            if t - since < Self::CLEAR_AFTER {
                let shown = Alert {
                    probability: alert.probability,
                    ..*held
                };
                return (shown, Call::of(&shown, true, note));
            }
            self.held = None;
        }
        (alert, Call::of(&alert, false, note))
    }
}

/// How urgent the predicted failure is.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, schemars::JsonSchema)]
pub struct Alert {
    /// 0 (no failure ahead) to 1 (failure within half a second).
    pub level: f64,
    /// The failure kind, `unknown` when the prediction ran out of time, or null.
    pub kind: Option<Verdict>,
    pub time_to_failure: Option<f64>,
    /// With an ensemble: the share of the futures that fail (0 to 1).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub probability: Option<f64>,
}

impl Alert {
    pub const NONE: Alert = Alert {
        level: 0.0,
        kind: None,
        time_to_failure: None,
        probability: None,
    };

    /// The alert of a held command judged on an ensemble: none while at most the safe
    /// share of futures fail; else the most common failure, at the earliest time any
    /// future meets one, its rise above 0.2 scaled by how likely it is (full from one in
    /// two), so that an alert is never below the level of a failure at the horizon.
    pub fn from_ensemble(nominal: &Prediction, e: &Ensemble) -> Alert {
        if nominal.verdict == Verdict::Unknown && !nominal.blocks() {
            return Alert::from_prediction(nominal);
        }
        let probability = Some(e.failure_share);
        match (e.safe, e.earliest, e.kind) {
            (false, Some(f), Some(kind)) => {
                let level = Alert::level_at(nominal.horizon_s, f.t);
                Alert {
                    level: 0.2 + (level - 0.2) * (2.0 * e.failure_share).min(1.0),
                    kind: Some(kind),
                    time_to_failure: Some(f.t),
                    probability,
                }
            }
            _ if nominal.verdict.is_failure() => Alert {
                probability,
                ..Alert::from_prediction(nominal)
            },
            _ => Alert {
                probability,
                ..Alert::NONE
            },
        }
    }

    /// The level of a failure `t` s ahead on a prediction of `horizon_s`: 0.2 at the
    /// horizon, rising to 1 within 0.5 s.
    fn level_at(horizon_s: f64, t: f64) -> f64 {
        let h = horizon_s.max(0.6);
        0.2 + 0.8 * ((h - t) / (h - 0.5)).clamp(0.0, 1.0)
    }

    /// Level rises as the failure comes closer: 0.2 at the horizon, 1 within 0.5 s.
    pub fn from_prediction(p: &Prediction) -> Alert {
        match (p.verdict, p.failure) {
            (Verdict::Unknown, _) => Alert {
                level: 0.0,
                kind: Some(Verdict::Unknown),
                time_to_failure: None,
                probability: None,
            },
            (_, Some(f)) => Alert {
                level: Alert::level_at(p.horizon_s, f.t),
                kind: Some(f.kind),
                time_to_failure: Some(f.t),
                probability: None,
            },
            _ => Alert::NONE,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn collision(share: f64) -> Alert {
        Alert {
            level: 0.6,
            kind: Some(Verdict::Collision),
            time_to_failure: Some(1.4),
            probability: Some(share),
        }
    }

    fn safe(share: f64) -> Alert {
        Alert {
            probability: Some(share),
            ..Alert::NONE
        }
    }

    #[test]
    fn a_failure_is_called_at_once_and_withdrawn_only_after_a_safe_second() {
        let mut c = Caller::default();
        let go = Twist::new(0.3, 0.0);
        let (a, call) = c.call(0.0, collision(0.5), go, None, (1.0, 0.25));
        assert_eq!(
            (a.kind, call.verdict, call.clearing),
            (Some(Verdict::Collision), Verdict::Collision, false)
        );
        // Flipping every cycle (the futures split around the obstacle): one verdict.
        let mut shown = Vec::new();
        for k in 1..=30 {
            let t = k as f64 * 0.1;
            let raw = if k % 5 == 0 {
                collision(0.4)
            } else {
                safe(0.1)
            };
            shown.push(c.call(t, raw, go, None, (1.0, 0.25)).1.verdict);
        }
        assert!(shown.iter().all(|v| *v == Verdict::Collision), "{shown:?}");
        // Safe from 3.1 s on: clearing for a second, then ok.
        let (_, call) = c.call(3.1, safe(0.0), go, None, (1.0, 0.25));
        assert!(
            call.clearing && call.verdict == Verdict::Collision,
            "{call:?}"
        );
        assert_eq!(call.share, Some(0.0), "the share is this cycle's");
        let (_, call) = c.call(4.0, safe(0.0), go, None, (1.0, 0.25));
        assert!(call.clearing, "{call:?}");
        let (a, call) = c.call(4.15, safe(0.0), go, None, (1.0, 0.25));
        assert_eq!(
            (call.verdict, call.clearing, a.level),
            (Verdict::Ok, false, 0.0)
        );
    }

    #[test]
    fn a_called_kind_stands_a_second_against_another_no_worse_and_gives_way_to_a_worse() {
        let mut c = Caller::default();
        let go = Twist::new(0.3, 0.0);
        let stuck_at = |level| Alert {
            level,
            ..stuck(1.2)
        };
        c.call(0.0, collision(0.5), go, None, (1.0, 0.25));
        // Futures split between collision and stuck, flipping every cycle: collision.
        for k in 1..10 {
            let t = k as f64 * 0.1;
            let raw = if k % 2 == 0 {
                collision(0.5)
            } else {
                stuck_at(0.6)
            };
            let (a, call) = c.call(t, raw, go, None, (1.0, 0.25));
            assert_eq!(
                (a.kind, call.verdict),
                (Some(Verdict::Collision), Verdict::Collision),
                "at {t}"
            );
        }
        // A second on, stuck takes over.
        let (a, call) = c.call(1.05, stuck_at(0.6), go, None, (1.0, 0.25));
        assert_eq!(
            (a.kind, call.verdict),
            (Some(Verdict::Stuck), Verdict::Stuck)
        );
        // And a worse kind is called at once.
        let tip = Alert {
            level: 0.9,
            kind: Some(Verdict::Tipover),
            ..collision(0.5)
        };
        assert_eq!(
            c.call(1.1, tip, go, None, (1.0, 0.25)).1.verdict,
            Verdict::Tipover
        );
    }

    #[test]
    fn a_cycle_out_of_time_neither_calls_nor_clears() {
        let mut c = Caller::default();
        let go = Twist::new(0.3, 0.0);
        let unknown = Alert {
            level: 0.0,
            kind: Some(Verdict::Unknown),
            time_to_failure: None,
            probability: None,
        };
        assert_eq!(
            c.call(0.0, unknown, go, None, (1.0, 0.25)).1.verdict,
            Verdict::Unknown
        );
        c.call(0.1, collision(0.6), go, None, (1.0, 0.25));
        c.call(0.2, safe(0.0), go, None, (1.0, 0.25));
        // Unknown for two seconds: still the collision, and not clearing.
        for k in 3..23 {
            let (_, call) = c.call(k as f64 * 0.1, unknown, go, None, (1.0, 0.25));
            assert_eq!((call.verdict, call.clearing), (Verdict::Collision, false));
        }
        // Safe again: the second starts now.
        assert!(c.call(2.4, safe(0.0), go, None, (1.0, 0.25)).1.clearing);
        assert!(c.call(3.3, safe(0.0), go, None, (1.0, 0.25)).1.clearing);
        assert_eq!(
            c.call(3.5, safe(0.0), go, None, (1.0, 0.25)).1.verdict,
            Verdict::Ok
        );
    }

    fn stuck(t: f64) -> Alert {
        Alert {
            level: 0.8,
            kind: Some(Verdict::Stuck),
            time_to_failure: Some(t),
            probability: Some(1.0),
        }
    }

    #[test]
    fn no_stuck_while_a_point_turn_goes_as_commanded() {
        let turn = Twist::new(0.0, 0.9);
        let turning = Some(Twist::new(0.0, 0.9));
        // The robot turns at 0.9 rad/s over the ground: the model's "stuck in 1.1 s" is
        // about the present, and wrong.
        let mut c = Caller::default();
        let (a, call) = c.call(1.0, stuck(1.1), turn, turning, (1.0, 0.25));
        assert_eq!((a.level, call.verdict), (0.0, Verdict::Ok));
        assert!(call.note.as_deref().unwrap().contains("moves as commanded"));
        // Slipping as a skid-steer does on asphalt (40 % of the commanded rate over the
        // ground): more than the stuck rule's 25 %, not stuck.
        let mut c = Caller::default();
        let slipping = Some(Twist::new(0.0, 0.36));
        assert_eq!(
            c.call(1.0, stuck(1.1), turn, slipping, (1.0, 0.25))
                .1
                .verdict,
            Verdict::Ok
        );
        // A robot that does not turn is stuck; so is one whose motion is not known yet.
        let slow = Some(Twist::new(0.0, 0.05));
        assert_eq!(
            c.call(1.1, stuck(1.1), turn, slow, (1.0, 0.25)).1.verdict,
            Verdict::Stuck
        );
        let mut c = Caller::default();
        assert_eq!(
            c.call(1.0, stuck(1.1), turn, None, (1.0, 0.25)).1.verdict,
            Verdict::Stuck
        );
        // Turning the other way from the command is not doing what it was told.
        let mut c = Caller::default();
        let back = Some(Twist::new(0.0, -0.9));
        assert_eq!(
            c.call(1.0, stuck(1.1), turn, back, (1.0, 0.25)).1.verdict,
            Verdict::Stuck
        );
        // A stuck further ahead (a trench 2.5 s on) is called while the robot turns fine.
        let mut c = Caller::default();
        assert_eq!(
            c.call(1.0, stuck(2.5), turn, turning, (1.0, 0.25))
                .1
                .verdict,
            Verdict::Stuck
        );
        // Tracks turning, robot not moving (pinned): ground motion, not encoders, decides.
        let mut c = Caller::default();
        let pinned = Some(Twist::new(0.0, 0.0));
        let drive = Twist::new(0.5, 0.0);
        assert_eq!(
            c.call(1.0, stuck(1.2), drive, pinned, (1.0, 0.25))
                .1
                .verdict,
            Verdict::Stuck
        );
    }
}
