//! The operator study (seed 7.4, Table 7.1) run headless: the scripted operator drives the
//! embedded simulated robot through a mission in simulated time, through the same control
//! core, live predictor cycle and assist as `serve`, and the referee counts.
//!
//! - this file: one trial ([`run_trial`]) and a condition's run of trials ([`run`]);
//! - [`report`]: trials (JSON lines) to Table 7.1, as text and as an SVG;
//! - [`paired`]: each condition against baseline, paired by seed, with bootstrap intervals.

pub mod paired;
pub mod report;
#[cfg(test)]
mod tests;

use crate::geom::Twist;
use crate::mission::operator::{Hazard, Profile, ScriptedOperator, Sight, Traits, Warning};
use crate::mission::referee::{Call, Referee};
pub use crate::mission::trial::Trial;
use crate::mission::{Condition, Mission};
use crate::physics::Contact;
use crate::predict::{PredictParams, Predictor};
use crate::robot::RobotDescription;
use crate::runtime::predict::{self as live, Judging, LiveParams, LivePrediction};
use crate::runtime::{ClientId, ControlParams, Core, Request};
use crate::sim::{SimParams, SimRobot};
use crate::terrain::Terrain;
use rand::{rngs::StdRng, SeedableRng};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// What a headless study runs on.
#[derive(Clone)]
pub struct Setup {
    pub terrain: Arc<Terrain>,
    pub robot: Arc<RobotDescription>,
    /// A fixed mission, or `None` for the built-in one placed by each trial's seed.
    pub mission: Option<Mission>,
    /// Futures per prediction (1: the nominal line only, as test servers judge).
    pub ensemble: usize,
    /// The mission's time limit instead of its own (s).
    pub time_limit_s: Option<f64>,
    /// The operators' profile, or `None` for one drawn per trial.
    pub profile: Option<Profile>,
}

/// The control loop's tick, the operator's and referee's period, the predictor's period (s).
const OPERATOR_S: f64 = 0.1;

/// One trial of the scripted operator in `condition`, seeded by `seed`.
pub fn run_trial(setup: &Setup, condition: Condition, seed: u64) -> anyhow::Result<Trial> {
    let mission = mission_of(setup, seed);
    let start = mission.start_pose();
    let robot = setup.robot.clone();
    let mut sim = SimRobot::new(
        setup.terrain.clone(),
        robot.clone(),
        SimParams {
            seed,
            ..SimParams::default()
        },
        start,
    )?;
    let predictor = Arc::new(Predictor::new(
        setup.terrain.clone(),
        robot.clone(),
        PredictParams {
            clearance_m: live::LIVE_CLEARANCE_M,
            ..PredictParams::default()
        },
    )?);
    let mut rng = StdRng::seed_from_u64(seed ^ 0x5eed_0fe7);
    let traits = Traits::draw_for(&mut rng, setup.profile);
    let mut operator = ScriptedOperator::new(
        setup.terrain.clone(),
        &robot,
        &mission.lookouts,
        traits,
        seed,
    );
    let mut referee = Referee::new(mission, setup.terrain.clone(), robot.limits, condition);

    // The control core on a clock of its own: simulated time from `t0`.
    let t0 = Instant::now();
    let at = |t: f64| t0 + Duration::from_secs_f64(t);
    let params = ControlParams::default();
    let tick_s = params.tick.as_secs_f64();
    let client = ClientId(1);
    let mut core = control_core(params, robot.limits, t0, client, condition)?;

    let live_params = LiveParams {
        ensemble: crate::predict::ensemble::EnsembleParams {
            n: setup.ensemble.max(1),
            ..Default::default()
        },
        ..LiveParams::default()
    };
    let predict_s = live_params.period.as_secs_f64();
    let dt = sim.dt_s();
    let (mut next_op, mut next_tick, mut next_predict) = (0.0, 0.0, 0.0);
    let mut seq = 0u64;
    let mut to_robot = Twist::ZERO;
    let mut latest: Option<Arc<LivePrediction>> = None;
    let mut step = 0u64;
    loop {
        step += 1;
        let t = step as f64 * dt;
        let now = at(t);
        if let Some(s) = sim.step(to_robot) {
            core.on_sample(s, now);
        }
        if t + 1e-9 >= next_tick {
            next_tick += tick_s;
            core.tick(now);
        }
        if condition.warns() && t + 1e-9 >= next_predict {
            next_predict += predict_s;
            latest = predict(&mut core, now, &predictor, &live_params, condition);
            core.set_prediction(latest.clone());
        }
        if t + 1e-9 >= next_op {
            next_op += OPERATOR_S;
            let world = sim.world();
            match referee.observe(t, &world.pose(), world.collision(), to_robot) {
                Call::Over => break,
                Call::Reset => {
                    sim.put_back(start)?;
                    operator.reset(t);
                }
                Call::Continue => {}
            }
            let state = core.state(now);
            let warning = latest
                .as_deref()
                .filter(|p| condition.warns() && state.t - p.t < 0.5)
                .map(warning_of);
            let twist = operator.decide(Sight {
                t,
                pose: state.pose,
                objects: referee.status().objects.clone(),
                warning,
            });
            seq += 1;
            core.handle(Request::Cmd { client, twist, seq }, now)?;
        }
        to_robot = core.command(now).0;
    }
    let operator = format!("scripted:{}", traits.profile.name());
    let mut trial = Trial::of(&referee, &operator, Some(seed));
    trial.reaction_s = Some(traits.reaction_s);
    Ok(trial)
}

/// The trial's mission: the setup's, or the built-in one placed by `seed`; with the
/// setup's time limit, if it has one.
fn mission_of(setup: &Setup, seed: u64) -> Mission {
    let mut mission = match &setup.mission {
        Some(m) => m.clone(),
        None => Mission::search_and_rescue(&setup.terrain, seed),
    };
    if let Some(limit) = setup.time_limit_s {
        mission.time_limit_s = limit;
    }
    mission
}

/// The control core for a trial, on a clock from `t0`: the link local and healthy,
/// `client` in control, in the mode `condition` asks for.
fn control_core(
    params: ControlParams,
    limits: crate::robot::Limits,
    t0: Instant,
    client: ClientId,
    condition: Condition,
) -> anyhow::Result<Core> {
    let mut core = Core::new(params, limits, t0, None);
    core.set_health(crate::bridge::LinkHealth::local(), t0);
    core.handle(
        Request::TakeControl {
            client,
            authorized: true,
        },
        t0,
    )?;
    let mode = crate::runtime::Mode::from(condition);
    core.handle(Request::Mode { client, mode }, t0)?;
    Ok(core)
}

/// What the operator sees of prediction `p`: how bad, of what kind, how soon and where.
fn warning_of(p: &LivePrediction) -> Warning {
    Warning {
        level: p.alert.level,
        kind: match (p.alert.kind, p.prediction.failure.and_then(|f| f.contact)) {
            (Some(crate::predict::Verdict::Collision), Some(Contact::Obstacle | Contact::Near)) => {
                Hazard::Obstacle
            }
            (Some(crate::predict::Verdict::Collision), _) => Hazard::Scrape,
            _ => Hazard::Failure,
        },
        time_to_failure_s: p.alert.time_to_failure,
        at: p.prediction.failure.map(|f| [f.x, f.y]),
        suggestion: p.suggestion.as_ref().map(|s| s.cmd),
    }
}

/// One live predictor cycle on the core's state now, as `serve` runs it (with no compute
/// lead: simulated time stands still while it computes).
fn predict(
    core: &mut Core,
    now: Instant,
    predictor: &Arc<Predictor>,
    params: &LiveParams,
    condition: Condition,
) -> Option<Arc<LivePrediction>> {
    let st = core.state(now);
    let cmd = st.cmd_operator;
    // Nothing to predict (as the live loop idles).
    if live::at_rest(&st, params, predictor.robot()) {
        return None;
    }
    let c = live::cycle_start(&st, predictor, params, 0.0);
    let draws = crate::predict::ensemble::draws(params.ensemble.n, st.seq);
    let judging = Judging {
        pool: live::pool(),
        draws: &draws,
        spread: c.spread,
        params: params.ensemble,
        deadline: None,
    };
    let commit_s = params.commit.as_secs_f64();
    // The display shows the ghost path wherever it warns.
    let wants = live::Wants {
        suggestion: condition.warns(),
        assisting: condition == Condition::Assist,
    };
    let j = live::judge_held(&c.predictor, &c.start, cmd, wants, commit_s, &judging);
    Some(Arc::new(LivePrediction::judged(
        &st, j, c.start, c.lead_s, None,
    )))
}

/// A condition's run: `trials` trials seeded `seed`, `seed + 1`, ... on `threads` threads;
/// `progress` hears of each trial as it ends.
pub fn run(
    setup: &Setup,
    condition: Condition,
    trials: usize,
    seed: u64,
    threads: usize,
    progress: &(dyn Fn(usize, &Trial) + Sync),
) -> anyhow::Result<Vec<Trial>> {
    let next = std::sync::atomic::AtomicUsize::new(0);
    let results = std::sync::Mutex::new(Vec::with_capacity(trials));
    std::thread::scope(|s| {
        let workers: Vec<_> = (0..threads.clamp(1, trials.max(1)))
            .map(|_| {
                s.spawn(|| -> anyhow::Result<()> {
                    loop {
                        let k = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                        if k >= trials {
                            return Ok(());
                        }
                        let trial = run_trial(setup, condition, seed + k as u64)?;
                        progress(k, &trial);
                        results
                            .lock()
                            .map_err(|_| anyhow::anyhow!("a trial panicked"))?
                            .push((k, trial));
                    }
                })
            })
            .collect();
        workers
            .into_iter()
            .try_for_each(|w| w.join().map_err(|_| anyhow::anyhow!("a trial panicked"))?)
    })?;
    let mut out = results
        .into_inner()
        .map_err(|_| anyhow::anyhow!("a trial panicked"))?;
    out.sort_by_key(|(k, _)| *k);
    Ok(out.into_iter().map(|(_, t)| t).collect())
}

/// Events of one kind in a trial (for tests and the report).
pub fn count(trial: &Trial, event: &str) -> usize {
    trial
        .events
        .iter()
        .filter(|e| e.get("event").and_then(|v| v.as_str()) == Some(event))
        .count()
}
