//! The safety rules of the control core, with synthetic instants: no tokio, no sleeping,
//! no physics. Each test is a rule a robot's safety depends on.

use super::plan::{PlanHandle, PlanReply, PlanRequest};
use super::predict::{Alert, LivePrediction};
use super::*;
use crate::bridge::LinkHealth;
use crate::control::follow::StuckParams;
use crate::control::GoToGoalParams;
use crate::geom::Twist;
use crate::plan::Plan;
use crate::predict::{Prediction, Verdict};
use crate::robot::RobotDescription;
use crate::sim::RobotSample;
use std::sync::{mpsc::Receiver, Arc};
use std::time::{Duration, Instant};

const A: ClientId = ClientId(1);
const B: ClientId = ClientId(2);

fn ms(n: u64) -> Duration {
    Duration::from_millis(n)
}

fn limits() -> crate::robot::Limits {
    RobotDescription::storm().limits
}

/// A core at `t0` with a robot that has reported once, healthy.
fn core_at(t0: Instant) -> Core {
    let mut c = Core::new(ControlParams::default(), limits(), t0, None);
    c.set_health(LinkHealth {
        connected: true,
        connections: 1,
        ..LinkHealth::default()
    });
    c.on_sample(sample(0.0, 0.0, 0.0), t0);
    c
}

fn sample(t: f64, x: f64, y: f64) -> RobotSample {
    RobotSample::at_rest(t, x, y)
}

/// `A` (in control) switches to assist mode.
fn assist_mode(c: &mut Core, now: Instant) {
    c.handle(
        Request::Mode {
            client: A,
            mode: Mode::Assist,
        },
        now,
    )
    .unwrap();
}

fn take(c: &mut Core, who: ClientId, now: Instant) {
    c.handle(
        Request::TakeControl {
            client: who,
            authorized: true,
        },
        now,
    )
    .unwrap();
}

fn cmd(c: &mut Core, who: ClientId, v: f64, w: f64, now: Instant) -> Result<(), ControlError> {
    c.handle(
        Request::Cmd {
            client: who,
            twist: Twist::new(v, w),
            seq: 1,
        },
        now,
    )
}

fn source(c: &Core, now: Instant) -> CmdSource {
    c.command(now).1
}

#[test]
fn nobody_in_control_commands_a_stop() {
    let t0 = Instant::now();
    let c = core_at(t0);
    assert_eq!(c.command(t0), (Twist::ZERO, CmdSource::Idle));
    assert!(!c.robot_command(t0).active, "an idle link sends nothing");
}

#[test]
fn the_deadman_stops_a_controller_that_goes_quiet() {
    let t0 = Instant::now();
    let mut c = core_at(t0);
    take(&mut c, A, t0);
    cmd(&mut c, A, 0.2, 0.1, t0).unwrap();
    assert_eq!(
        c.command(t0 + ms(300)),
        (Twist::new(0.2, 0.1), CmdSource::Operator)
    );
    assert_eq!(c.command(t0 + ms(301)), (Twist::ZERO, CmdSource::Deadman));
    // A fresh command brings it back.
    cmd(&mut c, A, 0.2, 0.0, t0 + ms(400)).unwrap();
    assert_eq!(source(&c, t0 + ms(450)), CmdSource::Operator);
}

#[test]
fn commands_are_clamped_to_the_robot_limits() {
    let t0 = Instant::now();
    let mut c = core_at(t0);
    take(&mut c, A, t0);
    cmd(&mut c, A, 5.0, -9.0, t0).unwrap();
    let l = limits();
    assert_eq!(
        c.command(t0).0,
        Twist::new(l.max_linear_mps, -l.max_angular_rps)
    );
    // The state says what was asked and what is in force.
    let st = c.state(t0);
    assert_eq!(st.cmd_requested, Twist::new(5.0, -9.0));
    assert_eq!(st.cmd.v, l.max_linear_mps);
}

#[test]
fn a_watcher_cannot_command_or_take_control_while_it_is_held() {
    let t0 = Instant::now();
    let mut c = core_at(t0);
    take(&mut c, A, t0);
    cmd(&mut c, A, 0.1, 0.0, t0).unwrap();
    assert_eq!(
        cmd(&mut c, B, 0.3, 0.0, t0),
        Err(ControlError::ControlHeld { holder: A })
    );
    assert_eq!(
        c.handle(
            Request::TakeControl {
                client: B,
                authorized: true
            },
            t0
        ),
        Err(ControlError::ControlHeld { holder: A })
    );
    assert_eq!(c.command(t0).0, Twist::new(0.1, 0.0), "A's command stands");
    for req in [
        Request::Release { client: B },
        Request::Mode {
            client: B,
            mode: Mode::Assist,
        },
        Request::Adrc {
            client: B,
            enabled: true,
        },
        Request::CancelGoal { client: B },
    ] {
        assert_eq!(c.handle(req, t0), Err(ControlError::NotInControl));
    }
    // B leaving changes nothing for A.
    c.handle(Request::Gone { client: B }, t0).unwrap();
    assert_eq!(c.state(t0).controller, Some(A));
}

#[test]
fn taking_control_needs_authorisation_and_a_released_robot() {
    let t0 = Instant::now();
    let mut c = core_at(t0);
    assert_eq!(
        c.handle(
            Request::TakeControl {
                client: A,
                authorized: false
            },
            t0
        ),
        Err(ControlError::Unauthorized)
    );
    take(&mut c, A, t0);
    cmd(&mut c, A, 0.1, 0.0, t0).unwrap();
    c.handle(Request::Release { client: A }, t0).unwrap();
    assert_eq!(c.command(t0), (Twist::ZERO, CmdSource::Idle));
    take(&mut c, B, t0);
    // B starts from a stop, not from A's command.
    assert_eq!(source(&c, t0), CmdSource::Deadman);
}

#[test]
fn the_controller_leaving_stops_the_robot_and_says_why() {
    let t0 = Instant::now();
    let mut c = core_at(t0);
    take(&mut c, A, t0);
    assist_mode(&mut c, t0);
    cmd(&mut c, A, 0.2, 0.0, t0).unwrap();
    c.handle(Request::Gone { client: A }, t0).unwrap();
    let st = c.state(t0);
    assert_eq!((st.cmd, st.cmd_source), (Twist::ZERO, CmdSource::Idle));
    assert_eq!(st.controller, None);
    assert_eq!(st.mode, Mode::Manual);
    assert_eq!(
        st.control_note.as_deref(),
        Some("control released: client 1 disconnected")
    );
}

#[test]
fn the_estop_latches_until_reset_and_then_needs_a_new_command() {
    let t0 = Instant::now();
    let mut c = core_at(t0);
    take(&mut c, A, t0);
    cmd(&mut c, A, 0.2, 0.0, t0).unwrap();
    // Anyone may press it, a watcher too; the latch names who pressed it first.
    c.handle(Request::Estop { client: B }, t0).unwrap();
    c.handle(Request::Estop { client: A }, t0).unwrap();
    assert_eq!(c.state(t0).estop_by, Some(B));
    assert_eq!(c.command(t0), (Twist::ZERO, CmdSource::Estop));
    assert!(
        c.robot_command(t0).active,
        "the stop is written to the robot"
    );
    // Commands still come (and are kept) but do not move the robot.
    cmd(&mut c, A, 0.2, 0.0, t0 + ms(100)).unwrap();
    assert_eq!(c.command(t0 + ms(100)), (Twist::ZERO, CmdSource::Estop));
    // Only the controller resets it while someone is in control, token or not.
    assert_eq!(
        c.handle(
            Request::EstopReset {
                client: B,
                authorized: true
            },
            t0
        ),
        Err(ControlError::NotInControl)
    );
    c.handle(
        Request::EstopReset {
            client: A,
            authorized: false,
        },
        t0 + ms(150),
    )
    .unwrap();
    // The command held from before does not come back; nobody latched it any more.
    assert_eq!(source(&c, t0 + ms(150)), CmdSource::Deadman);
    assert_eq!(c.state(t0 + ms(150)).estop_by, None);
    // A command still held through the reset counts as a stop, until one at rest.
    assert!(c.state(t0 + ms(150)).held_off);
    cmd(&mut c, A, 0.2, 0.0, t0 + ms(200)).unwrap();
    assert_eq!(c.command(t0 + ms(200)), (Twist::ZERO, CmdSource::HeldOff));
    assert_eq!(
        c.state(t0 + ms(200)).cmd_requested.v,
        0.2,
        "what was asked is shown"
    );
    cmd(&mut c, A, 0.0, 0.0, t0 + ms(250)).unwrap();
    assert!(!c.state(t0 + ms(250)).held_off);
    cmd(&mut c, A, 0.2, 0.0, t0 + ms(300)).unwrap();
    assert_eq!(
        c.command(t0 + ms(300)),
        (Twist::new(0.2, 0.0), CmdSource::Operator)
    );
}

#[test]
fn with_nobody_in_control_only_the_authorised_reset_the_estop() {
    let t0 = Instant::now();
    let mut c = core_at(t0);
    c.handle(Request::Estop { client: A }, t0).unwrap();
    let reset = |authorized| Request::EstopReset {
        client: B,
        authorized,
    };
    assert_eq!(c.handle(reset(false), t0), Err(ControlError::Unauthorized));
    assert!(c.state(t0).estop);
    c.handle(reset(true), t0).unwrap();
    assert!(!c.state(t0).estop);
}

#[test]
fn a_lapsed_controller_holds_the_robot_then_loses_control() {
    let t0 = Instant::now();
    let mut c = core_at(t0);
    take(&mut c, A, t0);
    cmd(&mut c, A, 0.2, 0.0, t0).unwrap();
    c.handle(Request::Lapsed { client: A }, t0).unwrap();
    assert_eq!(c.command(t0), (Twist::ZERO, CmdSource::Unsupervised));
    // A command that arrives now does not move the robot either.
    cmd(&mut c, A, 0.2, 0.0, t0 + ms(10)).unwrap();
    assert_eq!(source(&c, t0 + ms(10)), CmdSource::Unsupervised);
    // The robot keeps reporting (its link is fine; the operator's is not).
    c.on_sample(sample(4.9, 0.0, 0.0), t0 + ms(4900));
    c.tick(t0 + ms(4999));
    assert_eq!(c.state(t0 + ms(4999)).controller, Some(A));
    c.tick(t0 + ms(5000));
    let st = c.state(t0 + ms(5000));
    assert_eq!(st.controller, None);
    assert_eq!(st.cmd_source, CmdSource::Idle);
    assert_eq!(
        st.control_note.as_deref(),
        Some("control released: client 1's dashboard stopped answering 5 s ago")
    );
    // Someone else may now take over.
    take(&mut c, B, t0 + ms(5001));
}

#[test]
fn a_controller_alive_again_must_command_anew() {
    let t0 = Instant::now();
    let mut c = core_at(t0);
    take(&mut c, A, t0);
    cmd(&mut c, A, 0.2, 0.0, t0).unwrap();
    c.handle(Request::Lapsed { client: A }, t0).unwrap();
    c.handle(Request::Alive { client: A }, t0 + ms(50)).unwrap();
    assert_eq!(source(&c, t0 + ms(50)), CmdSource::Deadman);
    // A watcher's lapse is no one's business.
    c.handle(Request::Lapsed { client: B }, t0 + ms(60))
        .unwrap();
    // What it held before the lapse is let go before it drives again.
    cmd(&mut c, A, 0.2, 0.0, t0 + ms(60)).unwrap();
    assert_eq!(source(&c, t0 + ms(60)), CmdSource::HeldOff);
    cmd(&mut c, A, 0.0, 0.0, t0 + ms(70)).unwrap();
    cmd(&mut c, A, 0.2, 0.0, t0 + ms(80)).unwrap();
    assert_eq!(source(&c, t0 + ms(80)), CmdSource::Operator);
}

#[test]
fn a_lost_link_stops_the_robot_at_once_or_when_telemetry_ages() {
    let t0 = Instant::now();
    let mut c = core_at(t0);
    take(&mut c, A, t0);
    cmd(&mut c, A, 0.2, 0.0, t0).unwrap();
    assert_eq!(c.link(t0 + ms(250)), LinkState::Ok);
    assert_eq!(c.link(t0 + ms(251)), LinkState::Stale);
    assert_eq!(
        source(&c, t0 + ms(251)),
        CmdSource::Operator,
        "stale still drives"
    );
    assert_eq!(c.link(t0 + ms(1001)), LinkState::Lost);
    assert_eq!(c.command(t0 + ms(1001)), (Twist::ZERO, CmdSource::LinkLost));
    // The bridge saying the robot went is enough, whatever the telemetry's age.
    c.on_sample(sample(0.02, 0.0, 0.0), t0 + ms(1010));
    c.set_health(LinkHealth {
        connected: false,
        connections: 1,
        ..LinkHealth::default()
    });
    cmd(&mut c, A, 0.2, 0.0, t0 + ms(1010)).unwrap();
    assert_eq!(source(&c, t0 + ms(1010)), CmdSource::LinkLost);
}

#[test]
fn a_robot_that_never_reports_is_lost_after_the_deadline() {
    let t0 = Instant::now();
    let c = Core::new(ControlParams::default(), limits(), t0, None);
    assert_eq!(c.link(t0), LinkState::Connecting);
    assert_eq!(c.link(t0 + ms(1001)), LinkState::Lost);
}

/// A prediction of `cmd` that fails in a few seconds, suggesting a stop, with the command
/// assist is to send instead.
fn failing(t: f64, cmd: Twist, assist: Twist) -> Arc<LivePrediction> {
    let p = |cmd| Prediction {
        verdict: Verdict::Tipover,
        reason: None,
        failure: None,
        trajectory: vec![],
        compute_ms: 1.0,
        cmd,
        horizon_s: 4.0,
    };
    Arc::new(LivePrediction {
        t,
        robot_t: 0.0,
        state_seq: 0,
        prediction: p(cmd),
        alert: Alert {
            level: 0.6,
            kind: Some(Verdict::Tipover),
            time_to_failure: Some(1.0),
            probability: None,
        },
        call: crate::runtime::verdict::Call::plain(&Alert {
            level: 0.6,
            kind: Some(Verdict::Tipover),
            time_to_failure: Some(1.0),
            probability: None,
        }),
        ensemble: None,
        suggestion: Some(p(Twist::ZERO)),
        assist: Some(assist),
        lead_s: 0.0,
        delay_ms: None,
        trust: None,
        start: Default::default(),
        correction: None,
    })
}

#[test]
fn assist_sends_the_predictors_safe_command_for_a_fresh_prediction_of_the_command() {
    let t0 = Instant::now();
    let mut c = core_at(t0);
    take(&mut c, A, t0);
    let v = Twist::new(0.4, 0.0);
    cmd(&mut c, A, v.v, v.w, t0).unwrap();
    c.set_prediction(Some(failing(0.0, v, Twist::ZERO)));
    // Manual mode ignores the predictor.
    assert_eq!(c.command(t0), (v, CmdSource::Operator));
    assist_mode(&mut c, t0);
    let (stopped, src) = c.command(t0);
    assert_eq!(src, CmdSource::Assist);
    assert!(
        stopped.v.abs() < 1e-9 && stopped.w.abs() < 1e-9,
        "{stopped:?}"
    );
    // A blend toward the suggestion, as the predictor passed it.
    c.set_prediction(Some(failing(0.0, v, Twist::new(0.2, 0.0))));
    assert_eq!(c.command(t0), (Twist::new(0.2, 0.0), CmdSource::Assist));
    // The predictor judges the operator's own command, not the blend.
    assert_eq!(c.state(t0).cmd_operator, v);
    // A stale prediction, or one of another command, is no verdict: assist holds what it
    // last decided (0.2 m/s), never the unjudged command itself.
    let held = (Twist::new(0.2, 0.0), CmdSource::AssistWait);
    c.set_prediction(Some(failing(-0.5, v, Twist::ZERO)));
    assert_eq!(c.command(t0 + ms(100)), held);
    c.set_prediction(Some(failing(0.0, Twist::new(0.3, 0.0), Twist::ZERO)));
    assert_eq!(c.command(t0 + ms(100)), held);
    // A joystick's small wander is covered by the verdict on its neighbour.
    let near = Twist::new(0.43, 0.1);
    cmd(&mut c, A, near.v, near.w, t0).unwrap();
    c.set_prediction(Some(failing(0.0, v, Twist::ZERO)));
    assert_eq!(c.command(t0).1, CmdSource::Assist);
}

#[test]
fn assist_never_lets_an_unjudged_command_through() {
    let t0 = Instant::now();
    let mut c = core_at(t0);
    take(&mut c, A, t0);
    assist_mode(&mut c, t0);
    let fast = Twist::new(0.5, 0.0);
    cmd(&mut c, A, fast.v, fast.w, t0).unwrap();
    // No prediction yet: nothing was judged, so nothing moves.
    assert_eq!(c.command(t0), (Twist::ZERO, CmdSource::AssistWait));
    // Judged safe: the command passes as it is.
    let mut ok = (*failing(0.0, fast, Twist::ZERO)).clone();
    ok.prediction.verdict = Verdict::Ok;
    ok.alert = Alert::NONE;
    c.set_prediction(Some(Arc::new(ok.clone())));
    assert_eq!(c.command(t0), (fast, CmdSource::Operator));
    // The operator slows down before the predictor has judged it: held, but no faster
    // than asked; reversing is held at a stop.
    cmd(&mut c, A, 0.1, 0.0, t0 + ms(50)).unwrap();
    assert_eq!(
        c.command(t0 + ms(50)),
        (Twist::new(0.1, 0.0), CmdSource::AssistWait)
    );
    cmd(&mut c, A, -0.3, 0.0, t0 + ms(60)).unwrap();
    assert_eq!(c.command(t0 + ms(60)), (Twist::ZERO, CmdSource::AssistWait));
    // A stop always passes.
    cmd(&mut c, A, 0.0, 0.0, t0 + ms(70)).unwrap();
    assert_eq!(c.command(t0 + ms(70)), (Twist::ZERO, CmdSource::Operator));
    // The predictor falls silent: the last judged command is held for `assist_hold`,
    // then the robot stops.
    cmd(&mut c, A, fast.v, fast.w, t0 + ms(400)).unwrap();
    assert_eq!(c.command(t0 + ms(400)), (fast, CmdSource::Operator));
    c.on_sample(sample(0.7, 0.0, 0.0), t0 + ms(700));
    cmd(&mut c, A, fast.v, fast.w, t0 + ms(800)).unwrap();
    assert_eq!(c.command(t0 + ms(800)), (fast, CmdSource::AssistWait));
    cmd(&mut c, A, fast.v, fast.w, t0 + ms(1000)).unwrap();
    assert_eq!(
        c.command(t0 + ms(1000)),
        (Twist::ZERO, CmdSource::AssistWait)
    );
    c.on_sample(sample(1.4, 0.0, 0.0), t0 + ms(1400));
    cmd(&mut c, A, fast.v, fast.w, t0 + ms(1500)).unwrap();
    // A prediction that ran out of time is no verdict either.
    let mut unknown = ok.clone();
    unknown.t = 1.5;
    unknown.prediction.verdict = Verdict::Unknown;
    c.set_prediction(Some(Arc::new(unknown)));
    assert_eq!(
        c.command(t0 + ms(1500)).1,
        CmdSource::AssistWait,
        "unknown is no verdict"
    );
    // A failure without a command for assist (none in a well-formed prediction): a stop.
    let mut doomed = (*failing(1.5, fast, Twist::ZERO)).clone();
    doomed.assist = None;
    c.set_prediction(Some(Arc::new(doomed)));
    let (braked, src) = c.command(t0 + ms(1500));
    assert_eq!(src, CmdSource::Assist);
    assert!(braked.v.abs() < 1e-9 && braked.w.abs() < 1e-9, "{braked:?}");
}

fn planning() -> (Planning, Receiver<PlanRequest>) {
    let (planner, queue) = PlanHandle::queue(8);
    let p = Planning {
        planner,
        obstacles: Arc::new(vec![]),
        controller: GoToGoalParams::default(),
        stuck: StuckParams::default(),
        half_size_m: [0.3, 0.2],
    };
    (p, queue)
}

/// A core with a planner whose queue the test reads, and `A` in control.
fn auto_core(t0: Instant) -> (Core, Receiver<PlanRequest>) {
    let (p, queue) = planning();
    let mut c = Core::new(ControlParams::default(), limits(), t0, Some(p));
    c.set_health(LinkHealth {
        connected: true,
        connections: 1,
        ..LinkHealth::default()
    });
    take(&mut c, A, t0);
    (c, queue)
}

/// `A` asks for a goal 2 m ahead.
fn goal(c: &mut Core, at: Instant) -> Result<(), ControlError> {
    c.handle(
        Request::Goal {
            client: A,
            goal: [2.0, 0.0],
        },
        at,
    )
}

fn found(id: u64, goal: [f64; 2]) -> PlanReply {
    PlanReply {
        id,
        goal,
        result: Ok(Plan {
            found: true,
            reason: None,
            waypoints: vec![[1.0, 0.0], goal],
            length: 2.0,
            cost: 2.0,
            edges_simulated: 10,
            edges_infeasible: 0,
            rounds: 1,
            expansions: 5,
            compute_ms: 3.0,
        }),
    }
}

#[test]
fn auto_mode_drives_the_plan_and_an_operator_command_takes_over() {
    let t0 = Instant::now();
    let (mut c, queue) = auto_core(t0);
    assert!(matches!(
        goal(&mut c, t0),
        Err(ControlError::Unavailable(_))
    ));
    c.on_sample(sample(0.0, 0.0, 0.0), t0);
    goal(&mut c, t0).unwrap();
    assert!(matches!(
        queue.try_recv(),
        Ok(PlanRequest::Goal { id: 1, from, .. }) if from == [0.0, 0.0]
    ));
    let st = c.state(t0);
    assert_eq!((st.mode, st.plan.status), (Mode::Auto, PlanPhase::Planning));
    assert_eq!(c.command(t0), (Twist::ZERO, CmdSource::Auto));
    // The plan comes: the follower drives toward the first waypoint.
    c.on_plan(found(1, [2.0, 0.0]), t0);
    assert_eq!(c.state(t0).plan.status, PlanPhase::Driving);
    c.on_sample(sample(0.02, 0.0, 0.0), t0 + ms(20));
    let (auto, src) = c.command(t0 + ms(20));
    assert_eq!(src, CmdSource::Auto);
    assert!(auto.v > 0.0, "drives forward: {auto:?}");
    // Auto mode commands without operator input: no deadman in auto mode.
    assert_eq!(source(&c, t0 + ms(900)), CmdSource::Auto);
    // A small operator command (a resting stick) does not take over; a real one does.
    cmd(&mut c, A, 0.01, 0.0, t0 + ms(40)).unwrap();
    assert_eq!(c.state(t0 + ms(40)).mode, Mode::Auto);
    cmd(&mut c, A, 0.0, 0.3, t0 + ms(60)).unwrap();
    let st = c.state(t0 + ms(60));
    assert_eq!(
        (st.mode, st.plan.status),
        (Mode::Manual, PlanPhase::Cancelled)
    );
    assert_eq!(st.plan.message, "the operator took over");
    assert_eq!(
        (st.cmd, st.cmd_source),
        (Twist::new(0.0, 0.3), CmdSource::Operator)
    );
    assert!(matches!(queue.try_recv(), Ok(PlanRequest::Cancel)));
}

#[test]
fn auto_mode_stops_for_the_estop_a_lapse_and_a_pose_jump() {
    let t0 = Instant::now();
    let (mut c, _queue) = auto_core(t0);
    c.on_sample(sample(0.0, 0.0, 0.0), t0);
    goal(&mut c, t0).unwrap();
    c.on_plan(found(1, [2.0, 0.0]), t0);
    c.on_sample(sample(0.02, 0.0, 0.0), t0 + ms(20));
    assert!(c.command(t0 + ms(20)).0.v > 0.0);
    // The e-stop ends auto mode: after its reset the robot does not drive on by itself.
    c.handle(Request::Estop { client: A }, t0 + ms(20)).unwrap();
    assert_eq!(c.command(t0 + ms(20)), (Twist::ZERO, CmdSource::Estop));
    let st = c.state(t0 + ms(20));
    assert_eq!(
        (st.mode, st.plan.status),
        (Mode::Manual, PlanPhase::Cancelled)
    );
    let change = st.mode_change.unwrap();
    assert_eq!(change.cause, modes::ModeCause::Estop);
    assert!(
        change.text.starts_with("AUTO ended: e-stop by client 1"),
        "{}",
        change.text
    );
    c.handle(
        Request::EstopReset {
            client: A,
            authorized: true,
        },
        t0 + ms(30),
    )
    .unwrap();
    c.on_sample(sample(0.04, 0.0, 0.0), t0 + ms(40));
    assert_eq!(c.command(t0 + ms(40)), (Twist::ZERO, CmdSource::Deadman));
    // A new goal; a lapse holds the drive, and it goes on when the operator answers.
    goal(&mut c, t0 + ms(40)).unwrap();
    c.on_plan(found(2, [2.0, 0.0]), t0 + ms(40));
    c.handle(Request::Lapsed { client: A }, t0 + ms(40))
        .unwrap();
    assert_eq!(source(&c, t0 + ms(40)), CmdSource::Unsupervised);
    c.handle(Request::Alive { client: A }, t0 + ms(50)).unwrap();
    assert_eq!(source(&c, t0 + ms(50)), CmdSource::Auto);
    // The robot is suddenly said to be 11 m away: the drive ends, back to manual.
    c.on_sample(sample(0.06, 11.0, 0.0), t0 + ms(60));
    let st = c.state(t0 + ms(60));
    assert_eq!((st.mode, st.plan.status), (Mode::Manual, PlanPhase::Failed));
    assert_eq!(st.pose_jumps, 1);
    assert!(
        st.plan.message.contains("set the goal again"),
        "{}",
        st.plan.message
    );
    assert_eq!(st.mode_change.unwrap().cause, modes::ModeCause::Failed);
}

/// A core with a planner and obstacles `obstacles`, `A` in control at the origin, in
/// assist mode, driving to a plan along the x axis to (4, 0).
fn assisted_drive(t0: Instant, obstacles: Vec<crate::terrain::BoxObstacle>) -> Core {
    let (mut p, queue) = planning();
    p.obstacles = Arc::new(obstacles);
    std::mem::forget(queue);
    let mut c = Core::new(ControlParams::default(), limits(), t0, Some(p));
    c.set_health(LinkHealth {
        connected: true,
        connections: 1,
        ..LinkHealth::default()
    });
    take(&mut c, A, t0);
    c.on_sample(sample(0.0, 0.0, 0.0), t0);
    assist_mode(&mut c, t0);
    c.handle(
        Request::Goal {
            client: A,
            goal: [4.0, 0.0],
        },
        t0,
    )
    .unwrap();
    let mut plan = found(1, [4.0, 0.0]);
    if let Ok(p) = &mut plan.result {
        p.waypoints = vec![[2.0, 0.0], [4.0, 0.0]];
        p.length = 4.0;
    }
    c.on_plan(plan, t0);
    c
}

/// Auto mode drives without assist, and the operator's assist comes back when auto ends:
/// by a takeover, an arrival, a cancel. Each change is said, once, with why.
#[test]
fn auto_mode_gives_back_the_assist_the_operator_had() {
    let t0 = Instant::now();
    let mut c = assisted_drive(t0, vec![]);
    let st = c.state(t0);
    assert_eq!((st.mode, st.resume_mode), (Mode::Auto, Some(Mode::Assist)));
    let change = st.mode_change.clone().unwrap();
    assert_eq!(
        (change.from, change.to, change.cause, change.by),
        (Mode::Assist, Mode::Auto, modes::ModeCause::Goal, Some(A))
    );
    assert!(
        change.text.contains("assist is off while AUTO drives"),
        "{}",
        change.text
    );
    // The operator takes over with a command: assist mode again, and said so.
    cmd(&mut c, A, 0.3, 0.0, t0 + ms(100)).unwrap();
    let st = c.state(t0 + ms(100));
    assert_eq!((st.mode, st.resume_mode), (Mode::Assist, None));
    let took = st.mode_change.clone().unwrap();
    assert_eq!(
        (took.seq, took.cause),
        (change.seq + 1, modes::ModeCause::Takeover)
    );
    assert_eq!(took.text, "AUTO ended: client 1 took over · assist back on");
    assert_eq!(took.actor.as_deref(), Some("client 1"));
    assert!((took.t - 0.1).abs() < 1e-9, "{}", took.t);
    // Nothing changes, nothing new is said.
    cmd(&mut c, A, 0.3, 0.0, t0 + ms(150)).unwrap();
    assert_eq!(c.state(t0 + ms(150)).mode_change.unwrap().seq, took.seq);

    // Arriving gives assist back too, and auto mode is over (the Control card no longer
    // says the robot drives itself).
    let mut c = assisted_drive(t0, vec![]);
    let mut i = 0;
    while c.state(t0 + ms(20 * i)).plan.status == PlanPhase::Driving {
        i += 1;
        assert!(i < 1000, "never arrived");
        let x = (0.006 * i as f64).min(4.0);
        c.on_sample(sample(0.02 * i as f64, x, 0.0), t0 + ms(20 * i));
    }
    let st = c.state(t0 + ms(20 * i));
    assert_eq!(
        (st.mode, st.plan.status),
        (Mode::Assist, PlanPhase::Arrived)
    );
    let arrived = st.mode_change.unwrap();
    assert_eq!(
        (arrived.cause, arrived.by),
        (modes::ModeCause::Arrived, None)
    );
    assert_eq!(
        arrived.text,
        "AUTO ended: arrived at (4.0, 0.0) · assist back on"
    );

    // Cancelling the goal: assist again.
    let mut c = assisted_drive(t0, vec![]);
    c.handle(Request::CancelGoal { client: A }, t0 + ms(10))
        .unwrap();
    let st = c.state(t0 + ms(10));
    assert_eq!(st.mode, Mode::Assist);
    assert_eq!(st.mode_change.unwrap().cause, modes::ModeCause::Cancelled);

    // Releasing control is the one way back to manual: nobody's assist stays.
    let mut c = assisted_drive(t0, vec![]);
    c.handle(Request::Release { client: A }, t0 + ms(10))
        .unwrap();
    let st = c.state(t0 + ms(10));
    assert_eq!(st.mode, Mode::Manual);
    let left = st.mode_change.unwrap();
    assert_eq!(left.cause, modes::ModeCause::ControlLeft);
    assert_eq!(left.text, "AUTO ended: control released");

    // Assist on and off by the operator are said too.
    let mut c = core_at(t0);
    take(&mut c, A, t0);
    assist_mode(&mut c, t0);
    assert_eq!(
        c.state(t0).mode_change.unwrap().text,
        "ASSIST on: client 1 turned it on"
    );
}

/// Auto mode's progress, live: the distance to go along the plan falls as the robot
/// drives; pinned against an obstacle, the seconds without progress count up (in the
/// drive's time: a lapse does not count) and at the stuck window (8 s) the drive fails
/// with what happened and what to do; assist comes back.
#[test]
fn no_progress_against_an_obstacle_counts_up_and_fails_the_drive_with_advice() {
    let t0 = Instant::now();
    let wall = crate::terrain::BoxObstacle {
        center: [1.4, 0.0, 0.2],
        size: [0.2, 2.0, 0.4],
        yaw: 0.0,
    };
    let mut c = assisted_drive(t0, vec![wall]);
    // Driving: 0.3 m/s for 3 s, to 0.9 m (the robot's nose 0.1 m short of the wall).
    let mut t = 0.0;
    let at = |t: f64| t0 + Duration::from_secs_f64(t);
    while t < 3.0 - 1e-9 {
        t += 0.02;
        c.on_sample(sample(t, 0.3 * t, 0.0), at(t));
    }
    let p = c.state(at(t)).progress.unwrap();
    assert!((p.to_go_m - 3.1).abs() < 0.01, "{p:?}");
    assert!(p.no_progress_s < 0.4, "{p:?}");
    assert_eq!(p.limit_s, 8.0);
    // Pinned: the pose stays (jostling by a centimetre).
    let pinned = |c: &mut Core, t: f64| {
        let x = 0.9 + 0.01 * (t * 7.0).sin();
        c.on_sample(sample(t, x, 0.0), at(t));
    };
    while t < 7.0 - 1e-9 {
        t += 0.02;
        pinned(&mut c, t);
    }
    let st = c.state(at(t));
    let p = st.progress.unwrap();
    assert!((p.no_progress_s - 4.0).abs() < 0.4, "{p:?}");
    assert_eq!(st.plan.status, PlanPhase::Driving);
    assert!(
        !st.plan.message.contains("m to go"),
        "the plan's text does not go stale: {}",
        st.plan.message
    );
    // The operator's dashboard freezes for 20 s: no driving, no progress counted.
    c.handle(Request::Lapsed { client: A }, at(t)).unwrap();
    c.on_sample(sample(t + 20.0, 0.9, 0.0), at(t + 20.0));
    c.handle(Request::Alive { client: A }, at(t + 20.0))
        .unwrap();
    t += 20.0;
    let p = c.state(at(t)).progress.unwrap();
    assert!(p.no_progress_s < 5.0, "a pause is not no progress: {p:?}");
    while c.state(at(t)).plan.status == PlanPhase::Driving {
        assert!(t < 40.0, "never failed: {:?}", c.state(at(t)).progress);
        t += 0.02;
        pinned(&mut c, t);
    }
    let st = c.state(at(t));
    assert_eq!((st.mode, st.plan.status), (Mode::Assist, PlanPhase::Failed));
    assert_eq!(st.plan.message, "no progress for 8 s against an obstacle");
    assert_eq!(
        st.plan.advice.as_deref(),
        Some("drive out by hand or pick another goal")
    );
    assert_eq!(st.progress, None);
    assert_eq!(st.cmd, Twist::ZERO);
    let failed = st.mode_change.unwrap();
    assert_eq!(
        (failed.cause, failed.to),
        (modes::ModeCause::Failed, Mode::Assist)
    );
    assert_eq!(
        failed.text,
        "AUTO stopped: no progress for 8 s against an obstacle — drive out by hand or pick another goal · assist back on"
    );
}

/// A goal the planner cannot reach fails at once: no path, why, and what to do.
#[test]
fn no_path_fails_the_drive_with_advice() {
    let t0 = Instant::now();
    let (mut c, _queue) = auto_core(t0);
    c.on_sample(sample(0.0, 0.0, 0.0), t0);
    goal(&mut c, t0).unwrap();
    let mut reply = found(1, [2.0, 0.0]);
    if let Ok(p) = &mut reply.result {
        p.found = false;
        p.waypoints.clear();
        p.reason = Some("the goal cell is occupied by an obstacle".into());
    }
    c.on_plan(reply, t0 + ms(5));
    let st = c.state(t0 + ms(5));
    assert_eq!((st.mode, st.plan.status), (Mode::Manual, PlanPhase::NoPath));
    assert_eq!(
        st.plan.advice.as_deref(),
        Some("pick a goal on open ground")
    );
    let change = st.mode_change.unwrap();
    assert_eq!(change.cause, modes::ModeCause::NoPath);
    assert_eq!(
        change.text,
        "AUTO stopped: the goal cell is occupied by an obstacle — pick a goal on open ground"
    );
}

#[test]
fn releasing_control_cancels_auto_mode() {
    let t0 = Instant::now();
    let (mut c, _queue) = auto_core(t0);
    c.on_sample(sample(0.0, 0.0, 0.0), t0);
    goal(&mut c, t0).unwrap();
    c.handle(Request::Release { client: A }, t0).unwrap();
    let st = c.state(t0);
    assert_eq!(
        (st.mode, st.plan.status),
        (Mode::Manual, PlanPhase::Cancelled)
    );
    assert_eq!(st.cmd_source, CmdSource::Idle);
    // The reply for the cancelled goal changes nothing.
    c.on_plan(found(1, [2.0, 0.0]), t0);
    assert_eq!(c.state(t0).plan.status, PlanPhase::Cancelled);
}

#[test]
fn without_a_planner_auto_mode_is_refused_in_plain_words() {
    let t0 = Instant::now();
    let mut c = core_at(t0);
    take(&mut c, A, t0);
    let e = c
        .handle(
            Request::Mode {
                client: A,
                mode: Mode::Auto,
            },
            t0,
        )
        .unwrap_err();
    assert_eq!(e.code(), "unsupported");
    assert!(e.to_string().contains("without a planner"), "{e}");
    // A watcher asking is told it is not in control, not what the server lacks.
    assert_eq!(
        c.handle(
            Request::Mode {
                client: B,
                mode: Mode::Auto
            },
            t0
        ),
        Err(ControlError::NotInControl)
    );
}

#[test]
fn the_gamepad_is_a_named_client() {
    assert_eq!(ClientId::GAMEPAD.to_string(), "the gamepad");
    assert_eq!(A.to_string(), "client 1");
    assert_eq!(serde_json::to_string(&A).unwrap(), "1");
}

#[test]
fn names_are_shown_for_the_controller_and_the_latch_and_go_with_their_client() {
    let t0 = Instant::now();
    let mut c = core_at(t0);
    let name = |c: &mut Core, who, n: &str| {
        c.handle(
            Request::Name {
                client: who,
                name: n.into(),
            },
            t0,
        )
        .unwrap()
    };
    name(&mut c, A, "Alice");
    name(&mut c, B, "Bob");
    assert_eq!(c.state(t0).controller_name, None, "nobody controls yet");
    take(&mut c, A, t0);
    c.handle(Request::Estop { client: B }, t0).unwrap();
    let st = c.state(t0);
    assert_eq!(st.controller_name.as_deref(), Some("Alice"));
    assert_eq!(st.estop_by_name.as_deref(), Some("Bob"));
    // Bob leaves: the latch he pressed still names him; Alice leaves: her name goes.
    c.handle(Request::Gone { client: B }, t0).unwrap();
    assert_eq!(c.state(t0).estop_by_name.as_deref(), Some("Bob"));
    c.handle(Request::Gone { client: A }, t0).unwrap();
    let st = c.state(t0);
    assert_eq!(st.controller_name, None);
    take(&mut c, A, t0);
    assert_eq!(
        c.state(t0).controller_name,
        None,
        "a new session gives its name anew"
    );
}

#[test]
fn a_watcher_asks_for_control_and_the_controller_hands_it_over_or_refuses() {
    let t0 = Instant::now();
    let mut c = core_at(t0);
    let ask = |c: &mut Core, who| {
        c.handle(
            Request::RequestControl {
                client: who,
                authorized: true,
            },
            t0,
        )
    };
    let answer = |c: &mut Core, who, accept| {
        c.handle(
            Request::AnswerControl {
                client: who,
                accept,
            },
            t0,
        )
    };
    // With nobody in control, asking is taking.
    ask(&mut c, A).unwrap();
    assert_eq!(c.state(t0).controller, Some(A));
    cmd(&mut c, A, 0.3, 0.0, t0).unwrap();
    // B asks: A still drives until it answers; only A may answer.
    ask(&mut c, B).unwrap();
    assert_eq!(c.state(t0).control_request, Some(B));
    assert_eq!(source(&c, t0), CmdSource::Operator);
    assert_eq!(answer(&mut c, B, true), Err(ControlError::NotInControl));
    answer(&mut c, A, false).unwrap();
    let st = c.state(t0);
    assert_eq!((st.controller, st.control_request), (Some(A), None));
    assert!(st.control_note.as_deref().unwrap().contains("refused"));
    assert!(matches!(
        answer(&mut c, A, true),
        Err(ControlError::Unavailable(_))
    ));
    // B asks again and A hands over: B controls, from a stop.
    ask(&mut c, B).unwrap();
    answer(&mut c, A, true).unwrap();
    let st = c.state(t0);
    assert_eq!(st.controller, Some(B));
    assert_eq!(st.cmd_source, CmdSource::Deadman, "B starts from a stop");
    assert_eq!(
        st.control_note.as_deref(),
        Some("control handed over by client 1 to client 2")
    );
    // A request goes with its client, and a watcher without the token cannot ask.
    ask(&mut c, A).unwrap();
    c.handle(Request::Gone { client: A }, t0).unwrap();
    assert_eq!(c.state(t0).control_request, None);
    assert_eq!(
        c.handle(
            Request::RequestControl {
                client: ClientId(3),
                authorized: false
            },
            t0
        ),
        Err(ControlError::Unauthorized)
    );
}
