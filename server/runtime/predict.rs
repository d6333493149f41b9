//! The live prediction loop: on every change of the command in force, and at 10 Hz while the
//! robot moves, predict from the latest measured state and publish the prediction and an
//! alert on `watch` channels. When the held command leads to a failure, a fan of nearby
//! commands is tried on all cores and the closest safe one is published as a suggestion.
//!
//! The physics runs on the blocking pool, never on the async workers.

pub use super::verdict::Alert;
use super::{LinkState, RobotState};
use crate::geom::Twist;
use crate::predict::ensemble::{self, Draw, Ensemble, EnsembleParams, Futures, Spread};
use crate::predict::{Prediction, Predictor, StartState, Verdict};
use rayon::prelude::*;
use serde::Serialize;
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio::sync::watch;

/// The live predictor counts passing within this of an obstacle (m) as a collision: the
/// operator is warned, and assist steers, with a margin for what the model gets wrong.
pub const LIVE_CLEARANCE_M: f64 = 0.10;

/// Tunables of the live loop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LiveParams {
    /// Prediction period while the robot moves. Default 100 ms (10 Hz).
    pub period: Duration,
    /// Below these the robot counts as standing still (m/s, rad/s). Default 0.02.
    pub still: f64,
    /// Longest look-ahead for the link's delay (s); a longer delay is beyond help from
    /// prediction and the link is anyway stale by then. Default 1.
    pub max_lead_s: f64,
    /// How long assist's command must be safe to obey before the robot brakes: no shorter
    /// than the control loop's `assist_fresh` plus `assist_hold`, the longest a verdict is
    /// acted on. Default 1 s.
    pub commit: Duration,
    /// The futures each command is judged on.
    pub ensemble: EnsembleParams,
    /// A cycle's time. Its work stops at 95 % of it (the rest is for handing the answer
    /// over): futures not started by then are skipped, those running stop there and are
    /// dropped, the fan's and assist's candidates not started are not judged (not offered,
    /// not sent); the held command's nominal future always runs, and is `unknown` if it is
    /// still running then. Default 100 ms.
    pub budget: Duration,
}

impl Default for LiveParams {
    fn default() -> Self {
        Self {
            period: Duration::from_millis(100),
            still: 0.02,
            max_lead_s: 1.0,
            commit: Duration::from_secs(1),
            ensemble: EnsembleParams::default(),
            budget: Duration::from_millis(100),
        }
    }
}

/// A prediction as published: from which state, and the suggestion, if any.
#[derive(Debug, Clone, Serialize, schemars::JsonSchema)]
pub struct LivePrediction {
    /// Server time (s) of the state the prediction started from.
    pub t: f64,
    /// Robot clock (s) of the measurement it started from.
    pub robot_t: f64,
    /// Sequence of the robot state it started from.
    pub state_seq: u64,
    #[serde(flatten)]
    pub prediction: Prediction,
    /// The alert of the moment: from [`Self::call`]'s verdict (the banner, the rumble).
    pub alert: Alert,
    /// The one verdict of the moment ([`super::verdict`]): what the Prediction card, the
    /// map's path and banner and the rumble show; `verdict` and `failure` above are the
    /// nominal future's alone.
    pub call: super::verdict::Call,
    /// The held command's futures: how many fail, and where they go. Null with an
    /// ensemble of one.
    pub ensemble: Option<Ensemble>,
    /// When the held command fails: the closest command that, held, does not.
    pub suggestion: Option<Prediction>,
    /// When the held command fails in assist mode: what assist sends ([`assist_command`]).
    pub assist: Option<Twist>,
    /// How far ahead of the latest measurement the prediction starts (s): the
    /// measurement's age, the link's round trip where the bridge measures one, and the
    /// time the last prediction took to compute.
    pub lead_s: f64,
    /// The link's one-way delay, half the measured round trip (ms), if measured.
    pub delay_ms: Option<f64>,
    /// How far the last minute's predictions landed from where the robot went
    /// (the trust task, `runtime::trust`); null until some have been compared.
    pub trust: Option<Arc<super::types::Trust>>,
    /// What online adaptation learnt of the robot and this prediction applied (null with
    /// `--adapt off`).
    pub adapted: Option<super::adapt::Adapted>,
    /// The state it started from, and the ADRC correction it predicted with.
    #[serde(skip)]
    #[schemars(skip)]
    pub start: StartState,
    #[serde(skip)]
    #[schemars(skip)]
    pub correction: Option<crate::predict::Correction>,
}

impl LivePrediction {
    /// Whether the held command may not simply be sent ([`held_blocks`]).
    pub fn blocks(&self) -> bool {
        held_blocks(&self.prediction, self.ensemble.as_ref())
    }

    /// A judged cycle on state `st` from `start`, `lead_s` ahead of the measurement, with
    /// the live trust figure if there is one.
    pub fn judged(
        st: &RobotState,
        j: Judged,
        start: StartState,
        lead_s: f64,
        trust: Option<Arc<super::types::Trust>>,
    ) -> LivePrediction {
        LivePrediction {
            t: st.t,
            robot_t: st.robot_t,
            state_seq: st.seq,
            prediction: j.prediction,
            ensemble: j.ensemble,
            call: super::verdict::Call::plain(&j.alert),
            alert: j.alert,
            suggestion: j.suggestion,
            assist: j.assist,
            lead_s,
            delay_ms: st.rtt_ms.map(|r| r / 2.0),
            trust,
            adapted: None,
            start,
            correction: st.correction,
        }
    }

    /// `prediction` from `start` with nothing around it (no suggestion, assist, lead or
    /// trust figure): for tests and benchmarks.
    pub fn plain(robot_t: f64, prediction: Prediction, start: StartState) -> LivePrediction {
        LivePrediction {
            t: robot_t,
            robot_t,
            state_seq: 1,
            alert: Alert::from_prediction(&prediction),
            call: super::verdict::Call::plain(&Alert::from_prediction(&prediction)),
            prediction,
            ensemble: None,
            suggestion: None,
            assist: None,
            lead_s: 0.0,
            delay_ms: None,
            trust: None,
            adapted: None,
            start,
            correction: None,
        }
    }
}

/// Whether a held command may not simply be sent: its nominal future blocks
/// ([`Prediction::blocks`]) or more than the safe share of its futures fail.
pub fn held_blocks(nominal: &Prediction, ensemble: Option<&Ensemble>) -> bool {
    nominal.blocks() || ensemble.is_some_and(|e| !e.safe)
}

/// The predictor's own threads, one per core: the ensemble and the fan never queue behind
/// (or hold up) the planner's or a lab run's work on rayon's global pool, nor the tokio
/// workers the control loop runs on.
pub fn pool() -> &'static rayon::ThreadPool {
    static POOL: std::sync::OnceLock<rayon::ThreadPool> = std::sync::OnceLock::new();
    POOL.get_or_init(|| {
        let n = std::thread::available_parallelism().map_or(1, |n| n.get());
        rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .thread_name(|i| format!("predict-{i}"))
            .build()
            .expect("the predictor's threads start")
    })
}

/// How commands are judged: on which threads and over which futures.
#[derive(Clone, Copy)]
pub struct Judging<'a> {
    pub pool: &'a rayon::ThreadPool,
    pub draws: &'a [Draw],
    pub spread: Spread,
    pub params: EnsembleParams,
    /// Futures not started by then are skipped (not counted either way).
    pub deadline: Option<Instant>,
}

static ONE: [Draw; 1] = [ensemble::NOMINAL];

impl Judging<'static> {
    /// One future per command (the nominal one) on the predictor's pool, no deadline.
    pub fn single() -> Judging<'static> {
        Judging {
            pool: pool(),
            draws: &ONE,
            spread: Spread::default(),
            params: EnsembleParams {
                n: 1,
                ..EnsembleParams::default()
            },
            deadline: None,
        }
    }
}

impl Judging<'_> {
    /// The futures of `candidate` under `judge` (the operator's command `cmd` stretches
    /// the horizon of a slower candidate), stopped as soon as enough fail to call it
    /// unsafe unless `all`.
    pub fn futures(
        &self,
        predictor: &Predictor,
        start: &StartState,
        cmd: Twist,
        candidate: Twist,
        judge: Judge,
        all: bool,
    ) -> Futures {
        let plan = ensemble::RunPlan {
            draws: self.draws,
            spread: &self.spread,
            params: &self.params,
            stop_unsafe: !all,
            deadline: self.deadline,
        };
        ensemble::run(self.pool, predictor, start, &plan, |p, s| {
            judge.run(p, s, cmd, candidate)
        })
    }

    /// Whether the cycle's deadline has passed.
    fn out_of_time(&self) -> bool {
        self.deadline.is_some_and(|at| Instant::now() > at)
    }

    /// Whether `candidate` passes `judge` on every future it has, but the allowed share.
    /// Past the deadline a candidate is not judged at all (`None`, as if it failed): a
    /// cycle out of time offers and sends nothing it has not judged, and a late cycle's fan
    /// does not run its nominal lines one after another past the budget.
    fn passes(
        &self,
        predictor: &Predictor,
        start: &StartState,
        cmd: Twist,
        candidate: Twist,
        judge: Judge,
    ) -> Option<Prediction> {
        if self.out_of_time() {
            return None;
        }
        let f = self.futures(predictor, start, cmd, candidate, judge, false);
        f.safe(&self.params).then(|| f.into_nominal())
    }
}

/// Where the robot will be when the command decided on this prediction reaches it: the
/// measurement is already `age` old and was taken half a round trip before it arrived, the
/// prediction takes about as long as the last one (`compute_ms`), and the command takes
/// another half round trip to get there; so the pose is advanced by `age + compute + rtt`
/// holding the measured motion (an arc), at most `max_s`. Without a measured round trip
/// (the embedded robot) the round trip counts as 0.
pub fn lead_s(rtt_ms: Option<f64>, age_ms: u64, compute_ms: f64, max_s: f64) -> f64 {
    let rtt = rtt_ms.filter(|r| r.is_finite() && *r >= 0.0).unwrap_or(0.0);
    let compute = if compute_ms.is_finite() {
        compute_ms.max(0.0)
    } else {
        0.0
    };
    ((rtt + age_ms as f64 + compute) / 1000.0).min(max_s)
}

pub use crate::geom::advance;

/// Commands near `cmd` to try when the robot could not stop safely after obeying it: other
/// turn rates at the same and at half the speed, slowing down on the same course, backing
/// off, and stopping.
pub fn fan(cmd: Twist, max_v: f64, max_w: f64) -> Vec<Twist> {
    let mut out = Vec::with_capacity(20);
    for scale in [1.0, 0.5] {
        for dw in [-1.0, -0.6, -0.3, 0.3, 0.6, 1.0] {
            let w = (cmd.w + dw * max_w).clamp(-max_w, max_w);
            out.push(Twist::new(cmd.v * scale, w));
        }
    }
    for scale in [0.75, 0.5, 0.25] {
        out.push(Twist::new(cmd.v * scale, cmd.w));
    }
    out.push(Twist::new(-0.3 * max_v * cmd.v.signum(), 0.0));
    out.push(Twist::ZERO);
    out.retain(|c| *c != cmd);
    out.dedup();
    out
}

/// How far a suggestion is from what the operator asked for (normalised by the limits);
/// a change of speed counts three times a change of heading, as operators prefer to be
/// steered round an obstacle than stopped short of it.
pub fn distance(a: Twist, b: Twist, max_v: f64, max_w: f64) -> f64 {
    3.0 * ((a.v - b.v) / max_v).abs() + ((a.w - b.w) / max_w).abs()
}

/// How a candidate command is judged.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Judge {
    /// Held to a horizon stretched to cover the ground the operator's command would (a
    /// slower candidate up to twice as long), so that slowing down does not pass for safe
    /// merely because the failure moved past the horizon: the suggestion the operator sees.
    Held,
    /// Obeyed for this long (s), then a stop to the horizon
    /// ([`Predictor::predict_then_stop`]): what assist may send.
    ThenStop(f64),
}

impl Judge {
    fn run(
        self,
        predictor: &Predictor,
        start: &StartState,
        cmd: Twist,
        candidate: Twist,
    ) -> Prediction {
        match self {
            Judge::ThenStop(commit_s) => predictor.predict_then_stop(start, candidate, commit_s),
            Judge::Held => {
                let stretch = if candidate.v.abs() > 1e-6 {
                    (cmd.v.abs() / candidate.v.abs()).clamp(1.0, 2.0)
                } else {
                    1.0
                };
                if stretch == 1.0 {
                    return predictor.predict(start, candidate);
                }
                let mut p = predictor.clone();
                p.set_horizon(predictor.params().horizon_s * stretch);
                p.predict(start, candidate)
            }
        }
    }
}

/// The command of the fan around `cmd` closest to it that `judge` passes on `judging`'s
/// futures, or `None`. Tries the candidates closest first: with one future each, as many at
/// a time as the pool has threads; with an ensemble, one at a time with its futures in
/// parallel, each given up on as soon as more than the safe share fail; so usually without
/// predicting the whole fan. Candidates not started by the deadline are not judged: a cycle
/// out of time may find none.
pub fn closest_safe(
    predictor: &Predictor,
    start: &StartState,
    cmd: Twist,
    judge: Judge,
    judging: &Judging,
) -> Option<Prediction> {
    let lim = predictor.robot().limits;
    let mut candidates = fan(cmd, lim.max_linear_mps, lim.max_angular_rps);
    let d = |c: &Twist| distance(*c, cmd, lim.max_linear_mps, lim.max_angular_rps);
    candidates.sort_by(|a, b| d(a).total_cmp(&d(b)));
    if judging.draws.len() > 1 {
        return candidates
            .iter()
            .find_map(|c| judging.passes(predictor, start, cmd, *c, judge));
    }
    let threads = judging.pool.current_num_threads().max(1);
    for batch in candidates.chunks(threads) {
        let results: Vec<Option<Prediction>> = judging.pool.install(|| {
            batch
                .par_iter()
                .map(|c| judging.passes(predictor, start, cmd, *c, judge))
                .collect()
        });
        // Within a batch the candidates are in order of distance already.
        if let Some(safe) = results.into_iter().flatten().next() {
            return Some(safe);
        }
    }
    None
}

/// How far assist steers a failing command toward a suggested turn, from the alert's
/// level: 0 for a failure at the horizon (level 0.2) to 1 for one 1.75 s away or closer
/// (level 0.6), so that a turn begins early and gently.
pub fn steer_share(level: f64) -> f64 {
    ((level - 0.2) / 0.4).clamp(0.0, 1.0)
}

/// Where assist steers a failing command: toward the suggested turn, by a share of the way.
#[derive(Debug, Clone, Copy)]
pub struct Steering<'a> {
    /// The closest command that passes ([`closest_safe`]), if there is one.
    pub suggestion: Option<&'a Prediction>,
    /// How far toward its turn, 0 to 1 ([`steer_share`]).
    pub share: f64,
}

/// What assist sends for `cmd`, whose held prediction fails. Where the suggestion turns,
/// assist steers toward it by the share `steering` gives (early and gently: the turn keeps
/// the speed); otherwise it leaves `cmd` alone. Either way the command goes to the robot
/// only while the robot can obey it for `commit_s` and still stop safely; else assist sends
/// the closest command that passes that (slower, turned, or a stop).
pub fn assist_command(
    predictor: &Predictor,
    start: &StartState,
    cmd: Twist,
    steering: Steering,
    commit_s: f64,
    judging: &Judging,
) -> Twist {
    let Steering { suggestion, share } = steering;
    let wanted = match suggestion {
        Some(s) if (s.cmd.w - cmd.w).abs() > 0.05 => Twist::new(
            cmd.v + share * (s.cmd.v - cmd.v),
            cmd.w + share * (s.cmd.w - cmd.w),
        ),
        _ => cmd,
    };
    let judge = Judge::ThenStop(commit_s);
    if judging
        .passes(predictor, start, wanted, wanted, judge)
        .is_some()
    {
        return wanted;
    }
    if let Some(back) = way_out(predictor, start, cmd, judge, judging) {
        return back;
    }
    closest_safe(predictor, start, wanted, judge, judging).map_or(Twist::ZERO, |s| s.cmd)
}

/// The way out of where the robot is held (high-centred, wedged, sliding in a ditch): an
/// operator backing out from a standstill gets a straight reverse at their speed unless
/// it is predicted to tip over, hit something or leave the map. Getting stuck is no reason
/// to hold it: it is stuck already, and it came that way.
fn way_out(
    predictor: &Predictor,
    start: &StartState,
    cmd: Twist,
    judge: Judge,
    judging: &Judging,
) -> Option<Twist> {
    if cmd.v >= 0.0 || start.twist.v.abs() > 0.05 || judging.out_of_time() {
        return None;
    }
    let back = Twist::new(cmd.v, 0.0);
    let p = judging
        .futures(predictor, start, back, back, judge, false)
        .into_nominal();
    (!matches!(
        p.verdict,
        Verdict::Tipover | Verdict::Collision | Verdict::OffMap
    ))
    .then_some(back)
}

/// What a cycle predicts from.
pub struct CycleStart {
    /// The predictor, with the state's ADRC correction when it has one (the command is
    /// predicted as the robot will be told it).
    pub predictor: Arc<Predictor>,
    /// The state advanced by the lead.
    pub start: StartState,
    /// What the ensemble's futures vary.
    pub spread: Spread,
    /// How far ahead of the measurement the prediction starts (s): [`lead_s`].
    pub lead_s: f64,
}

/// Standing still under no command: nothing new to predict. Still is below
/// `params.still`, or below four standard deviations of what `robot`'s encoder noise makes
/// of a robot at rest where that is more (STORM's 2 mm/s per track is 0.012 rad/s of yaw
/// rate: a standing robot read as turning one sample in ten at 0.02, and predicted at 10 Hz).
pub fn at_rest(
    st: &RobotState,
    params: &LiveParams,
    robot: &crate::robot::RobotDescription,
) -> bool {
    let noise = robot.sensors.encoder_noise_mps;
    let still_v = params.still.max(4.0 * noise / std::f64::consts::SQRT_2);
    let still_w = params
        .still
        .max(4.0 * std::f64::consts::SQRT_2 * noise / robot.track_separation_m());
    st.cmd_operator == Twist::ZERO && st.twist.v.abs() <= still_v && st.twist.w.abs() <= still_w
}

/// The start of a cycle on state `st` after one that took `last_compute_ms`.
pub fn cycle_start(
    st: &RobotState,
    predictor: &Arc<Predictor>,
    params: &LiveParams,
    last_compute_ms: f64,
) -> CycleStart {
    let lead = lead_s(st.rtt_ms, st.age_ms, last_compute_ms, params.max_lead_s);
    let start = StartState {
        pose: advance(st.pose, st.twist, lead),
        twist: st.twist,
        track_mps: st.track_mps,
    };
    let p = match st.correction {
        Some(c) => Arc::new(predictor.with_correction(Some(c))),
        None => predictor.clone(),
    };
    let spread = Spread {
        lead_s: st.rtt_spread_ms.map_or(0.0, |ms| ms / 1000.0),
        correction: st.correction.map(|_| st.slip.sigma),
        ..ensemble::sensor_spread(&p)
    };
    CycleStart {
        predictor: p,
        start,
        spread,
        lead_s: lead,
    }
}

/// What a cycle works out beyond the held command's verdict when it fails.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Wants {
    /// The closest safe command (the dashboard's suggestion).
    pub suggestion: bool,
    /// What assist sends (assist mode).
    pub assisting: bool,
}

/// One cycle's verdict on the held command.
pub struct Judged {
    /// The nominal future.
    pub prediction: Prediction,
    /// The futures' summary (with more than one).
    pub ensemble: Option<Ensemble>,
    pub alert: Alert,
    /// When the held command fails: the closest that does not.
    pub suggestion: Option<Prediction>,
    /// When it fails and `assisting`: what assist sends.
    pub assist: Option<Twist>,
}

/// Judges the held command `cmd` from `start` on `judging`'s futures: the prediction, the
/// alert and, when it fails, what `wants` asks (the suggestion, assist's command). The
/// live loop runs it every cycle; the study's headless runs call it the same way.
pub fn judge_held(
    p: &Predictor,
    start: &StartState,
    cmd: Twist,
    wants: Wants,
    commit_s: f64,
    judging: &Judging,
) -> Judged {
    let Wants {
        suggestion,
        assisting,
    } = wants;
    let held = judging.futures(p, start, cmd, cmd, Judge::Held, true);
    let n = judging.draws.len();
    let period = p.params().sample_period_s;
    let ensemble = (n > 1).then(|| Ensemble::of(&held, &judging.params, n, period));
    let prediction = held.into_nominal();
    let alert = match &ensemble {
        Some(e) => Alert::from_ensemble(&prediction, e),
        None => Alert::from_prediction(&prediction),
    };
    if !(suggestion || assisting)
        || !held_blocks(&prediction, ensemble.as_ref())
        || cmd == Twist::ZERO
    {
        return Judged {
            prediction,
            ensemble,
            alert,
            suggestion: None,
            assist: None,
        };
    }
    let suggestion = closest_safe(p, start, cmd, Judge::Held, judging);
    // Only assist mode needs what assist would send (more predictions).
    let assist = assisting.then(|| {
        let steering = Steering {
            suggestion: suggestion.as_ref(),
            share: steer_share(alert.level),
        };
        assist_command(p, start, cmd, steering, commit_s, judging)
    });
    Judged {
        prediction,
        ensemble,
        alert,
        suggestion,
        assist,
    }
}

mod run;
#[cfg(test)]
use run::CycleTimes;
pub use run::{spawn, Learnt};

#[cfg(test)]
mod tests;
