//! Mode changes in words, and auto mode's progress (issue 43, item 6).
//!
//! Every change of mode (manual, assist, auto) is kept as one [`ModeChange`]: from what to
//! what, why, by whom, and the sentence every dashboard announces. The rule for assist:
//! auto mode drives without it (the follower's command is not the operator's to blend),
//! and when auto ends by a takeover, an arrival, a failure, a cancel or the e-stop the
//! robot goes back to the mode the operator had before the goal, assist included. Only
//! when control itself goes (released, handed over, lost) does the mode go back to manual.
//!
//! [`Progress`] says whether auto mode gets closer to its goal: the distance still to drive
//! along the plan, and how long it has not fallen by [`PROGRESS_STEP_M`]. Plain state,
//! told the time: unit-tested with synthetic seconds.

pub use super::types::{AutoProgress, ModeCause, ModeChange};
use super::types::{Mode, PlanPhase, PlanStatus};

/// The distance to go must fall by this much (m) to count as progress.
pub const PROGRESS_STEP_M: f64 = 0.1;

/// Whether the distance to go falls: the lowest distance that counted as progress and
/// when. Time is the drive's own clock (seconds of driving), so a pause (a lapsed
/// operator) is not counted as no progress.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Progress {
    /// (time, distance to go) of the last progress.
    mark: Option<(f64, f64)>,
    /// The latest look: (time, distance to go).
    latest: Option<(f64, f64)>,
}

impl Progress {
    /// The distance to go is `to_go` at time `t`.
    pub fn update(&mut self, t: f64, to_go: f64) {
        match self.mark {
            Some((_, m)) if to_go > m - PROGRESS_STEP_M => {}
            _ => self.mark = Some((t, to_go)),
        }
        self.latest = Some((t, to_go));
    }

    /// A new plan: distances are measured along it from here on (a longer way round is
    /// not a step back), the time of the last progress stays.
    pub fn rebase(&mut self, to_go: f64) {
        if let Some((t, _)) = self.mark {
            self.mark = Some((t, to_go));
        }
        if let Some((t, _)) = self.latest {
            self.latest = Some((t, to_go));
        }
    }

    /// Seconds since the last progress (0 before the first look).
    pub fn no_progress_s(&self) -> f64 {
        match (self.mark, self.latest) {
            (Some((t0, _)), Some((t, _))) => (t - t0).max(0.0),
            _ => 0.0,
        }
    }

    pub fn to_go(&self) -> Option<f64> {
        self.latest.map(|(_, d)| d)
    }
}

/// The distance from `at` along `waypoints` from index `next` to the last (m).
pub fn to_go(at: [f64; 2], waypoints: &[[f64; 2]], next: usize) -> f64 {
    let rest = waypoints.get(next..).unwrap_or(&[]);
    let mut d = 0.0;
    let mut prev = at;
    for w in rest {
        d += (w[0] - prev[0]).hypot(w[1] - prev[1]);
        prev = *w;
    }
    d
}

fn at(goal: Option<[f64; 2]>) -> String {
    goal.map_or(String::new(), |g| format!(" at ({:.1}, {:.1})", g[0], g[1]))
}

/// The sentence for a change from `from` to `to` for `cause`, by `actor`; `plan` is auto
/// mode's status after it, `why` what the arbiter said when control left.
pub fn describe(
    from: Mode,
    to: Mode,
    cause: ModeCause,
    actor: Option<&str>,
    plan: &PlanStatus,
    why: Option<&str>,
) -> String {
    let who = actor.unwrap_or("the operator");
    let back = if from == Mode::Auto && to == Mode::Assist {
        " · assist back on"
    } else {
        ""
    };
    match cause {
        ModeCause::Goal if from == Mode::Auto => {
            format!("AUTO: {who} set a new goal{}", at(plan.goal))
        }
        ModeCause::Goal => format!(
            "AUTO on: {who} set a goal{}{}",
            at(plan.goal),
            if from == Mode::Assist {
                " · assist is off while AUTO drives and comes back when it ends"
            } else {
                ""
            }
        ),
        ModeCause::Takeover => format!("AUTO ended: {who} took over{back}"),
        ModeCause::Arrived => format!("AUTO ended: arrived{}{back}", at(plan.goal)),
        ModeCause::Failed | ModeCause::NoPath => {
            let what = match &plan.advice {
                Some(a) => format!("{} — {a}", plan.message),
                None => plan.message.clone(),
            };
            format!("AUTO stopped: {what}{back}")
        }
        ModeCause::Cancelled => format!("AUTO ended: {who} cancelled the goal{back}"),
        ModeCause::Estop => {
            format!("AUTO ended: e-stop by {who}; it does not drive on after the reset{back}")
        }
        ModeCause::RobotEstop => {
            format!(
                "AUTO ended: the robot's own e-stop; it does not drive on after it clears{back}"
            )
        }
        ModeCause::Chosen => match (from, to) {
            (_, Mode::Auto) => {
                format!("AUTO on: {who} chose auto mode; double-click the map for a goal")
            }
            (Mode::Auto, Mode::Assist) => format!("AUTO ended: {who} turned assist on"),
            (Mode::Auto, _) => format!("AUTO ended: {who} turned assist off"),
            (_, Mode::Assist) => format!("ASSIST on: {who} turned it on"),
            _ => format!("ASSIST off: {who} turned it off"),
        },
        ModeCause::ControlLeft => {
            let why = why.unwrap_or("control released");
            match from {
                Mode::Auto => format!("AUTO ended: {why}"),
                _ => format!("ASSIST off: {why}"),
            }
        }
    }
}

/// What a drive's end says its cause was, if it ended by itself.
pub fn ended_by_itself(phase: PlanPhase) -> Option<ModeCause> {
    match phase {
        PlanPhase::Arrived => Some(ModeCause::Arrived),
        PlanPhase::Failed => Some(ModeCause::Failed),
        PlanPhase::NoPath => Some(ModeCause::NoPath),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn progress_is_the_distance_to_go_falling_by_a_tenth_of_a_metre() {
        let mut p = Progress::default();
        assert_eq!(p.no_progress_s(), 0.0);
        // Driving at 0.3 m/s: progress at every look that is 0.1 m further on.
        for i in 0..=20 {
            let t = i as f64 * 0.1;
            p.update(t, 5.0 - 0.3 * t);
            assert!(p.no_progress_s() < 0.35, "t {t}: {}", p.no_progress_s());
        }
        // Pinned against something at 4.4 m to go: the counter runs.
        for i in 1..=80 {
            let t = 2.0 + i as f64 * 0.1;
            // The tracks jostle the robot by a few centimetres: no progress.
            p.update(t, 4.4 + 0.04 * (i as f64).sin());
        }
        assert!(
            (p.no_progress_s() - 8.0).abs() < 1e-9,
            "{}",
            p.no_progress_s()
        );
        // Backing off and coming back to where it was is no progress either.
        p.update(10.5, 4.8);
        p.update(11.0, 4.35);
        assert!((p.no_progress_s() - 9.0).abs() < 1e-9);
        // 0.1 m past the best: progress again.
        p.update(11.5, 4.29);
        assert_eq!(p.no_progress_s(), 0.0);
        assert_eq!(p.to_go(), Some(4.29));
    }

    #[test]
    fn a_new_plan_rebases_the_distance_but_keeps_the_clock() {
        let mut p = Progress::default();
        p.update(0.0, 3.0);
        p.update(4.0, 2.98);
        assert_eq!(p.no_progress_s(), 4.0);
        // A replan around an obstacle is longer: not a step back, and not progress.
        p.rebase(4.0);
        p.update(5.0, 3.95);
        assert_eq!(p.no_progress_s(), 5.0);
        p.update(5.5, 3.89);
        assert_eq!(p.no_progress_s(), 0.0);
    }

    #[test]
    fn the_distance_to_go_runs_along_the_rest_of_the_plan() {
        let wps = [[1.0, 0.0], [1.0, 2.0], [3.0, 2.0]];
        assert!((to_go([0.0, 0.0], &wps, 0) - 5.0).abs() < 1e-12);
        assert!((to_go([1.0, 1.0], &wps, 1) - 3.0).abs() < 1e-12);
        assert_eq!(to_go([3.0, 2.0], &wps, 3), 0.0);
    }

    #[test]
    fn each_change_says_why_and_that_assist_comes_back() {
        let plan = PlanStatus {
            goal: Some([4.0, 1.5]),
            status: PlanPhase::Failed,
            message: "no progress for 8 s against an obstacle".into(),
            advice: Some("drive out by hand or pick another goal".into()),
            ..PlanStatus::default()
        };
        let d = |from, to, cause| describe(from, to, cause, Some("client 3"), &plan, None);
        assert_eq!(
            d(Mode::Assist, Mode::Auto, ModeCause::Goal),
            "AUTO on: client 3 set a goal at (4.0, 1.5) · assist is off while AUTO drives and comes back when it ends"
        );
        assert_eq!(
            d(Mode::Auto, Mode::Assist, ModeCause::Takeover),
            "AUTO ended: client 3 took over · assist back on"
        );
        assert_eq!(
            d(Mode::Auto, Mode::Manual, ModeCause::Takeover),
            "AUTO ended: client 3 took over"
        );
        assert_eq!(
            d(Mode::Auto, Mode::Assist, ModeCause::Failed),
            "AUTO stopped: no progress for 8 s against an obstacle — drive out by hand or pick another goal · assist back on"
        );
        assert_eq!(
            d(Mode::Manual, Mode::Assist, ModeCause::Chosen),
            "ASSIST on: client 3 turned it on"
        );
        assert_eq!(
            describe(
                Mode::Auto,
                Mode::Manual,
                ModeCause::ControlLeft,
                None,
                &plan,
                Some("control released: client 3 disconnected")
            ),
            "AUTO ended: control released: client 3 disconnected"
        );
    }
}
