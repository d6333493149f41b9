//! The safety rules of the control core, with synthetic instants: no tokio, no sleeping,
//! no physics. Each test is a rule a robot's safety depends on.

use super::predict::{Alert, LivePrediction};
use super::*;
use crate::bridge::LinkHealth;
use crate::geom::Twist;
use crate::predict::{Prediction, Verdict};
use crate::robot::RobotDescription;
use crate::sim::RobotSample;
use std::sync::Arc;
use std::time::{Duration, Instant};

pub(super) const A: ClientId = ClientId(1);
pub(super) const B: ClientId = ClientId(2);

pub(super) fn ms(n: u64) -> Duration {
    Duration::from_millis(n)
}

pub(super) fn limits() -> crate::robot::Limits {
    RobotDescription::storm().limits
}

/// A core at `t0` with a robot that has reported once, healthy.
pub(super) fn core_at(t0: Instant) -> Core {
    let mut c = Core::new(ControlParams::default(), limits(), t0, None);
    c.set_health(
        LinkHealth {
            connected: true,
            connections: 1,
            ..LinkHealth::default()
        },
        t0,
    );
    c.on_sample(sample(0.0, 0.0, 0.0), t0);
    c
}

pub(super) fn sample(t: f64, x: f64, y: f64) -> RobotSample {
    RobotSample::at_rest(t, x, y)
}

/// `A` (in control) switches to assist mode.
pub(super) fn assist_mode(c: &mut Core, now: Instant) {
    c.handle(
        Request::Mode {
            client: A,
            mode: Mode::Assist,
        },
        now,
    )
    .unwrap();
}

pub(super) fn take(c: &mut Core, who: ClientId, now: Instant) {
    c.handle(
        Request::TakeControl {
            client: who,
            authorized: true,
        },
        now,
    )
    .unwrap();
}

pub(super) fn cmd(
    c: &mut Core,
    who: ClientId,
    v: f64,
    w: f64,
    now: Instant,
) -> Result<(), ControlError> {
    c.handle(
        Request::Cmd {
            client: who,
            twist: Twist::new(v, w),
            seq: 1,
        },
        now,
    )
}

pub(super) fn source(c: &Core, now: Instant) -> CmdSource {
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
    c.set_health(
        LinkHealth {
            connected: false,
            connections: 1,
            ..LinkHealth::default()
        },
        t0 + ms(1010),
    );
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
pub(super) fn failing(t: f64, cmd: Twist, assist: Twist) -> Arc<LivePrediction> {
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
        adapted: None,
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

#[test]
fn a_standing_robot_is_at_rest_whatever_its_encoders_noise() {
    let t0 = Instant::now();
    let mut st = core_at(t0).state(t0);
    let params = crate::runtime::predict::LiveParams::default();
    let storm = crate::robot::RobotDescription::storm();
    let at_rest = |st: &RobotState, r: &crate::robot::RobotDescription| {
        crate::runtime::predict::at_rest(st, &params, r)
    };
    // STORM's encoder noise (2 mm/s a track) reads 0.03 rad/s one sample in sixty.
    st.twist = Twist::new(0.005, 0.03);
    assert!(at_rest(&st, &storm));
    // Turning for real, or told to move: not at rest.
    st.twist = Twist::new(0.0, 0.06);
    assert!(!at_rest(&st, &storm));
    st.twist = Twist::new(0.005, 0.03);
    st.cmd_operator = Twist::new(0.1, 0.0);
    assert!(!at_rest(&st, &storm));
    // Encoders without noise: 0.02 is the line.
    st.cmd_operator = Twist::ZERO;
    let mut exact = storm.clone();
    exact.sensors.encoder_noise_mps = 0.0;
    assert!(!at_rest(&st, &exact));
}
