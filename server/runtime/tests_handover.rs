//! Hand-over requests and names (issue 43, item 8), with synthetic instants: a request for
//! control the controller leaves unanswered is refused by itself after
//! [`ControlParams::request_timeout`], and no two clients go by the same name.

use super::*;
use crate::robot::RobotDescription;
use std::time::{Duration, Instant};

const A: ClientId = ClientId(1);
const B: ClientId = ClientId(2);
const C: ClientId = ClientId(3);

fn core(t0: Instant) -> Core {
    Core::new(
        ControlParams::default(),
        RobotDescription::storm().limits,
        t0,
        None,
    )
}

fn ask(c: &mut Core, who: ClientId, now: Instant) {
    c.handle(
        Request::RequestControl {
            client: who,
            authorized: true,
        },
        now,
    )
    .unwrap();
}

fn name(c: &mut Core, who: ClientId, name: &str, now: Instant) {
    c.handle(
        Request::Name {
            client: who,
            name: name.into(),
        },
        now,
    )
    .unwrap();
}

fn s(secs: f64) -> Duration {
    Duration::from_secs_f64(secs)
}

/// Alice in control, Bob asking at `t0`.
fn bob_asks_alice(t0: Instant) -> Core {
    let mut c = core(t0);
    name(&mut c, A, "alice", t0);
    name(&mut c, B, "bob", t0);
    ask(&mut c, A, t0);
    ask(&mut c, B, t0);
    c
}

#[test]
fn the_default_timeout_is_30_s() {
    assert_eq!(ControlParams::default().request_timeout, s(30.0));
    assert_eq!(REQUEST_TIMEOUT, s(30.0));
}

#[test]
fn an_unanswered_request_is_refused_at_30_s_not_before() {
    let t0 = Instant::now();
    let mut c = bob_asks_alice(t0);
    let st = c.state(t0);
    assert_eq!(st.control_request, Some(B));
    assert_eq!(st.control_request_deadline, Some(30.0));
    assert_eq!(st.request_timeout_s, 30.0);
    assert_eq!(st.control_request_end, None);
    // 29.9 s: still asking, 0.1 s left.
    c.tick(t0 + s(29.9));
    let st = c.state(t0 + s(29.9));
    assert_eq!((st.controller, st.control_request), (Some(A), Some(B)));
    let left = protocol_expires_in(&st);
    assert!((left - 0.1).abs() < 1e-6, "{left}");
    // 30 s: refused by itself, Alice keeps control, both are told.
    c.tick(t0 + s(30.0));
    let st = c.state(t0 + s(30.0));
    assert_eq!((st.controller, st.control_request), (Some(A), None));
    assert_eq!(st.control_request_deadline, None);
    assert_eq!(
        st.control_note.as_deref(),
        Some("bob's request expired after 30 s: alice kept control")
    );
    let end = st.control_request_end.unwrap();
    assert_eq!(
        (end.from, end.to, end.outcome),
        (B, A, RequestOutcome::Expired)
    );
    assert_eq!(end.from_name.as_deref(), Some("bob"));
    // Alice has nothing left to answer.
    assert!(c
        .handle(
            Request::AnswerControl {
                client: A,
                accept: true
            },
            t0 + s(30.0)
        )
        .is_err());
}

/// The seconds left, as the `control` message says them (its deadline less the state's
/// time).
fn protocol_expires_in(st: &RobotState) -> f64 {
    st.control_request_deadline
        .map(|d| (d - st.t).max(0.0))
        .unwrap()
}

#[test]
fn a_later_request_restarts_the_countdown() {
    let t0 = Instant::now();
    let mut c = bob_asks_alice(t0);
    // Bob asks again at 20 s: 30 s from then.
    ask(&mut c, B, t0 + s(20.0));
    c.tick(t0 + s(35.0));
    let st = c.state(t0 + s(35.0));
    assert_eq!(st.control_request, Some(B), "expired from the first ask");
    assert_eq!(st.control_request_deadline, Some(50.0));
    assert_eq!(st.control_request_end, None);
    // Carol asks at 40 s: hers replaces Bob's (he is told), and runs 30 s from then.
    ask(&mut c, C, t0 + s(40.0));
    let st = c.state(t0 + s(40.0));
    assert_eq!(st.control_request, Some(C));
    assert_eq!(st.control_request_deadline, Some(70.0));
    let end = st.control_request_end.clone().unwrap();
    assert_eq!((end.from, end.outcome), (B, RequestOutcome::Replaced));
    assert_eq!(
        st.control_note.as_deref(),
        Some("bob's request was replaced by client 3's")
    );
    c.tick(t0 + s(69.9));
    assert_eq!(c.state(t0 + s(69.9)).control_request, Some(C));
    c.tick(t0 + s(70.0));
    let st = c.state(t0 + s(70.0));
    assert_eq!(st.control_request, None);
    assert_eq!(
        st.control_request_end.map(|e| (e.from, e.outcome)),
        Some((C, RequestOutcome::Expired))
    );
}

#[test]
fn the_controller_leaving_clears_the_request_and_nothing_expires_later() {
    let t0 = Instant::now();
    // Alice releases: Bob's request ends with her, nobody is in control.
    let mut c = bob_asks_alice(t0);
    c.handle(Request::Release { client: A }, t0 + s(5.0))
        .unwrap();
    let st = c.state(t0 + s(5.0));
    assert_eq!((st.controller, st.control_request), (None, None));
    assert_eq!(st.control_request_deadline, None);
    assert_eq!(
        st.control_request_end.map(|e| (e.from, e.outcome)),
        Some((B, RequestOutcome::ControllerLeft))
    );
    assert_eq!(
        st.control_note.as_deref(),
        Some("bob's request ended: control released")
    );
    // Nothing expires at 30 s, even once someone is in control again.
    c.handle(
        Request::TakeControl {
            client: C,
            authorized: true,
        },
        t0 + s(10.0),
    )
    .unwrap();
    c.tick(t0 + s(31.0));
    let st = c.state(t0 + s(31.0));
    assert_eq!((st.controller, st.control_request), (Some(C), None));
    assert_eq!(st.control_note, None);

    // Alice disconnects: the same, and the note says she did.
    let mut c = bob_asks_alice(t0);
    c.handle(Request::Gone { client: A }, t0 + s(5.0)).unwrap();
    let st = c.state(t0 + s(5.0));
    assert_eq!((st.controller, st.control_request), (None, None));
    let end = st.control_request_end.unwrap();
    assert_eq!(end.outcome, RequestOutcome::ControllerLeft);
    assert_eq!(end.to_name.as_deref(), Some("alice"), "named as she was");
    assert!(st.control_note.unwrap().contains("disconnected"));

    // Bob disconnects: his request is withdrawn, Alice keeps control.
    let mut c = bob_asks_alice(t0);
    c.handle(Request::Gone { client: B }, t0 + s(5.0)).unwrap();
    c.tick(t0 + s(30.0));
    let st = c.state(t0 + s(30.0));
    assert_eq!((st.controller, st.control_request), (Some(A), None));
    assert_eq!(
        st.control_request_end.map(|e| (e.from, e.outcome)),
        Some((B, RequestOutcome::Withdrawn))
    );
}

#[test]
fn an_answer_ends_the_request_and_says_how() {
    let t0 = Instant::now();
    let answer = |c: &mut Core, accept, now| {
        c.handle(Request::AnswerControl { client: A, accept }, now)
            .unwrap()
    };
    let mut c = bob_asks_alice(t0);
    answer(&mut c, false, t0 + s(3.0));
    let st = c.state(t0 + s(3.0));
    assert_eq!(
        st.control_request_end.map(|e| (e.from, e.to, e.outcome)),
        Some((B, A, RequestOutcome::Refused))
    );
    assert_eq!(
        st.control_note.as_deref(),
        Some("alice kept control: bob's request was refused")
    );
    ask(&mut c, B, t0 + s(4.0));
    answer(&mut c, true, t0 + s(5.0));
    c.tick(t0 + s(40.0));
    let st = c.state(t0 + s(40.0));
    assert_eq!((st.controller, st.control_request), (Some(B), None));
    assert_eq!(
        st.control_request_end.map(|e| (e.from, e.to, e.outcome)),
        Some((B, A, RequestOutcome::HandedOver))
    );
    assert_eq!(
        st.control_note.as_deref(),
        Some("control handed over by alice to bob")
    );
}

#[test]
fn a_timeout_of_another_length_is_said_as_it_is() {
    let t0 = Instant::now();
    let params = ControlParams {
        request_timeout: s(2.5),
        ..ControlParams::default()
    };
    let mut c = Core::new(params, RobotDescription::storm().limits, t0, None);
    ask(&mut c, A, t0);
    ask(&mut c, B, t0);
    c.tick(t0 + s(2.4));
    assert_eq!(c.state(t0 + s(2.4)).control_request, Some(B));
    c.tick(t0 + s(2.5));
    let st = c.state(t0 + s(2.5));
    assert_eq!(st.control_request, None);
    assert_eq!(
        st.control_note.as_deref(),
        Some("client 2's request expired after 2.5 s: client 1 kept control")
    );
}

#[test]
fn a_name_another_client_goes_by_gets_a_suffix() {
    let t0 = Instant::now();
    let mut c = core(t0);
    let names = |c: &mut Core| {
        let st = c.state(t0);
        [A, B, C, ClientId(4)].map(|k| st.names.get(&k).map(|n| n.to_string()))
    };
    name(&mut c, A, "alice", t0);
    name(&mut c, B, "Alice", t0);
    name(&mut c, C, "ALICE", t0);
    assert_eq!(
        names(&mut c),
        [
            Some("alice".into()),
            Some("Alice (2)".into()),
            Some("ALICE (3)".into()),
            None
        ]
    );
    // Renaming to the name one has keeps it; to a free one, takes it as given.
    name(&mut c, B, "alice", t0);
    assert_eq!(names(&mut c)[1].as_deref(), Some("alice (2)"));
    name(&mut c, B, "bob", t0);
    assert_eq!(names(&mut c)[1].as_deref(), Some("bob"));
    name(&mut c, A, "alice", t0);
    assert_eq!(names(&mut c)[0].as_deref(), Some("alice"));
    // A name given literally with a suffix that is taken gets one of its own.
    name(&mut c, ClientId(4), "ALICE (3)", t0);
    assert_eq!(names(&mut c)[3].as_deref(), Some("ALICE (3) (2)"));
    // Once the first alice has gone, the first client that got a suffix for her name goes
    // by the name it gave (a dashboard that reconnected before its old session closed).
    name(&mut c, B, "Alice", t0);
    assert_eq!(names(&mut c)[1].as_deref(), Some("Alice (2)"));
    c.handle(Request::Gone { client: A }, t0).unwrap();
    let now = names(&mut c);
    assert_eq!(now[0], None);
    assert_eq!(now[1].as_deref(), Some("Alice"));
    assert_eq!(
        now[2].as_deref(),
        Some("ALICE (3)"),
        "the name is taken again"
    );
    assert_eq!(now[3].as_deref(), Some("ALICE (3) (2)"));
    // Each client is told the name it goes by; the controller is shown by it.
    ask(&mut c, C, t0);
    let st = c.state(t0);
    assert_eq!(st.names.get(&C).map(|n| &**n), Some("ALICE (3)"));
    assert_eq!(st.controller_name.as_deref(), Some("ALICE (3)"));
}
