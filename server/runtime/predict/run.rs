//! The live loop itself: when to predict, on the blocking pool, and what is published.

use super::*;
use crate::runtime::adapt::Adaptation;
use crate::runtime::types::Trust;

/// What the loop has learnt elsewhere of the robot and applies to every prediction.
pub struct Learnt {
    /// The trust figure (`runtime::trust`): each prediction carries it, and the ensemble's
    /// envelope widens by what it measures.
    pub trust: watch::Receiver<Option<Arc<Trust>>>,
    /// Online adaptation (`runtime::adapt`): its gains on every future simulated, the
    /// ensemble's, the fan's and assist's. Always `None` with `--adapt off`.
    pub adaptation: watch::Receiver<Option<Arc<Adaptation>>>,
}

/// How often a standing robot's last prediction is published again (the dashboard counts
/// one older than 0.6 s as stale).
const IDLE_REPEAT: std::time::Duration = std::time::Duration::from_millis(300);

/// Starts the loop; it ends when `shutdown` fires or the state channel closes.
pub fn spawn(
    predictors: watch::Receiver<Arc<Predictor>>,
    mut state: watch::Receiver<RobotState>,
    params: LiveParams,
    tx: watch::Sender<Option<Arc<LivePrediction>>>,
    learnt: Learnt,
    mut shutdown: watch::Receiver<bool>,
) -> tokio::task::JoinHandle<()> {
    tokio::spawn(async move {
        let mut tick = tokio::time::interval(params.period);
        tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        let mut last_cmd: Option<Twist> = None;
        let mut idle_done = false;
        let mut last_compute_ms = 0.0;
        let mut cycles = CycleTimes::default();
        let mut caller = super::super::verdict::Caller::default();
        let mut last_sent = Instant::now();
        let mut adapting = crate::runtime::adapt::AdaptedPredictor::default();
        loop {
            let cmd_changed = tokio::select! {
                _ = tick.tick() => false,
                r = state.changed() => {
                    if r.is_err() { break; }
                    let cmd = state.borrow().cmd_operator;
                    if Some(cmd) == last_cmd { continue; }
                    true
                }
                _ = shutdown.changed() => break,
            };
            let st = state.borrow_and_update().clone();
            if st.link != LinkState::Ok {
                // No fresh state: nothing current to show.
                if tx.borrow().is_some() {
                    tx.send_replace(None);
                }
                caller.withdraw();
                last_cmd = None;
                continue;
            }
            // The operator's own command is judged, also in assist mode, so that the
            // suggestion does not chase its own blend.
            let cmd = st.cmd_operator;
            let moving = !at_rest(&st, &params, predictors.borrow().robot());
            if !moving && !cmd_changed && idle_done {
                // Standing still under no command: the last prediction still holds, and is
                // published again (not recomputed) so that dashboards, which withdraw a
                // verdict the predictor has not renewed for 1.5 s, keep it.
                if last_sent.elapsed() >= IDLE_REPEAT {
                    let last = tx.borrow().clone();
                    if let Some(p) = last {
                        tx.send_replace(Some(p));
                        last_sent = Instant::now();
                    }
                }
                continue;
            }
            idle_done = !moving;
            last_cmd = Some(cmd);
            // The latest world (on a live map, rebuilt around the robot as it maps), with
            // what adaptation learnt of the robot.
            let adapted = learnt.adaptation.borrow().clone();
            let base = predictors.borrow().clone();
            let predictor = adapting.of(&base, adapted.as_deref());
            let start = cycle_start(&st, &predictor, &params, last_compute_ms);
            let began = Instant::now();
            let Ok(mut judged) = tokio::task::spawn_blocking(judge_cycle(
                start.predictor.clone(),
                &st,
                &start,
                &params,
                began,
            ))
            .await
            else {
                tracing::error!("prediction task failed");
                continue;
            };
            last_compute_ms = began.elapsed().as_secs_f64() * 1e3;
            cycles.log(last_compute_ms, &params);
            // What the futures do not sample, the model's own error, as measured live.
            let trust_now = learnt.trust.borrow().clone();
            if let (Some(e), Some(t)) = (judged.ensemble.as_mut(), trust_now.as_ref()) {
                if t.errors.n > 0 {
                    let s = &t.errors;
                    e.widen_by_model([s.p95_1s_m, s.p95_2s_m, s.p95_3s_m]);
                }
            }
            // One verdict of the moment, from this cycle's alert and the ones before. The
            // robot's ground motion is weighed against the command as adaptation expects
            // the robot to make it.
            let pp = predictor.params();
            let stuck = (pp.stuck_window_s, pp.stuck_ratio);
            let told = predictor.told(cmd);
            let (alert, call) = caller.call(st.t, judged.alert, told, st.ground, stuck);
            judged.alert = alert;
            let mut live =
                LivePrediction::judged(&st, judged, start.start, start.lead_s, trust_now);
            live.call = call;
            live.adapted = adapted.map(|a| a.summary.clone());
            tx.send_replace(Some(Arc::new(live)));
            last_sent = Instant::now();
        }
    })
}

/// One cycle's work for the blocking pool: the held command judged from `start`.
fn judge_cycle(
    p: Arc<Predictor>,
    st: &RobotState,
    start: &CycleStart,
    params: &LiveParams,
    began: Instant,
) -> impl FnOnce() -> Judged + Send + 'static {
    let cmd = st.cmd_operator;
    let commit_s = params.commit.as_secs_f64();
    let assisting = st.mode == super::super::Mode::Assist;
    let ens = params.ensemble;
    let (seed, budget) = (st.seq, params.budget);
    let (from, spread) = (start.start, start.spread);
    move || {
        let draws = ensemble::draws(ens.n, seed);
        // Nothing is started past the deadline, and what runs then stops there. The last
        // twentieth of the budget is left for handing the answer over: on 2 busy cores
        // that took up to 4 ms.
        let deadline = Some(began + budget.mul_f64(0.95));
        let p = p.as_ref().clone().with_deadline(deadline);
        let judging = Judging {
            pool: pool(),
            draws: &draws,
            spread,
            params: ens,
            deadline,
        };
        let wants = Wants {
            suggestion: true,
            assisting,
        };
        judge_held(&p, &from, cmd, wants, commit_s, &judging)
    }
}

/// The live loop's cycle times, summed up every [`CycleTimes::EVERY`] cycles.
#[derive(Debug, Default)]
pub(super) struct CycleTimes(Vec<f64>);

impl CycleTimes {
    pub(super) const EVERY: usize = 200;

    /// Adds a cycle (ms); every `EVERY` cycles, their (median, p95, max).
    pub(super) fn push(&mut self, ms: f64) -> Option<(f64, f64, f64)> {
        self.0.push(ms);
        if self.0.len() < Self::EVERY {
            return None;
        }
        let mut v = std::mem::take(&mut self.0);
        let mut at = |q: f64| crate::calibrate::rollout::quantile(&mut v, q);
        Some((at(0.5), at(0.95), at(1.0)))
    }

    /// Adds a cycle (ms) and logs the figures when due.
    fn log(&mut self, ms: f64, params: &LiveParams) {
        tracing::debug!(ms, futures = params.ensemble.n, "prediction cycle");
        if let Some((median, p95, max)) = self.push(ms) {
            tracing::info!(
                median_ms = format!("{median:.1}"),
                p95_ms = format!("{p95:.1}"),
                max_ms = format!("{max:.1}"),
                futures = params.ensemble.n,
                budget_ms = params.budget.as_millis() as u64,
                "the last {} prediction cycles (ensemble, fan and assist's checks)",
                Self::EVERY
            );
        }
    }
}
