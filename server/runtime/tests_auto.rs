//! Auto mode in the control core, with synthetic instants: the plan driven, an operator's
//! takeover, what stops it, the assist it gives back, and a drive that makes no progress.

use super::plan::{PlanHandle, PlanReply, PlanRequest};
use super::tests::*;
use super::*;
use crate::bridge::LinkHealth;
use crate::control::follow::StuckParams;
use crate::control::GoToGoalParams;
use crate::geom::Twist;
use crate::plan::Plan;
use std::sync::{mpsc::Receiver, Arc};
use std::time::{Duration, Instant};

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
    c.set_health(
        LinkHealth {
            connected: true,
            connections: 1,
            ..LinkHealth::default()
        },
        t0,
    );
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
    let (mut c, _queue) = auto_driving(t0);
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
    c.set_health(
        LinkHealth {
            connected: true,
            connections: 1,
            ..LinkHealth::default()
        },
        t0,
    );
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

/// The robot's own e-stop (`--ros-robot-estop-topic`): stops while it is set, whatever the
/// mode; auto mode ends and says why; once it clears, a command held through it counts as a
/// stop until the controls rest (the release never by itself makes the robot move).
#[test]
fn the_robots_own_estop_stops_ends_auto_and_holds_off_after() {
    let t0 = Instant::now();
    let (mut c, _queue) = auto_driving(t0);
    let health = |robot_estop| LinkHealth {
        connected: true,
        connections: 1,
        robot_estop,
        ..LinkHealth::default()
    };
    c.set_health(health(true), t0 + ms(30));
    assert_eq!(c.command(t0 + ms(30)), (Twist::ZERO, CmdSource::RobotEstop));
    assert!(!c.robot_command(t0 + ms(30)).estop, "ours is not latched");
    let st = c.state(t0 + ms(30));
    assert_eq!(st.mode, Mode::Manual);
    let change = st.mode_change.unwrap();
    assert_eq!(change.cause, modes::ModeCause::RobotEstop);
    assert!(
        change
            .text
            .starts_with("AUTO ended: the robot's own e-stop"),
        "{}",
        change.text
    );
    // Held through it: a stop while set, and after it clears until a command at rest.
    cmd(&mut c, A, 0.3, 0.0, t0 + ms(40)).unwrap();
    assert_eq!(source(&c, t0 + ms(40)), CmdSource::RobotEstop);
    c.set_health(health(false), t0 + ms(50));
    cmd(&mut c, A, 0.3, 0.0, t0 + ms(60)).unwrap();
    assert_eq!(c.command(t0 + ms(60)), (Twist::ZERO, CmdSource::HeldOff));
    cmd(&mut c, A, 0.0, 0.0, t0 + ms(70)).unwrap();
    cmd(&mut c, A, 0.3, 0.0, t0 + ms(80)).unwrap();
    assert_eq!(source(&c, t0 + ms(80)), CmdSource::Operator);
    // Ours, latched, goes to the robot as such.
    c.handle(Request::Estop { client: A }, t0 + ms(90)).unwrap();
    assert!(c.robot_command(t0 + ms(90)).estop);
}

/// An auto-mode core at `t0`, driving a plan to (2, 0) at 20 ms.
fn auto_driving(t0: Instant) -> (Core, Receiver<PlanRequest>) {
    let (mut c, queue) = auto_core(t0);
    c.on_sample(sample(0.0, 0.0, 0.0), t0);
    goal(&mut c, t0).unwrap();
    c.on_plan(found(1, [2.0, 0.0]), t0);
    c.on_sample(sample(0.02, 0.0, 0.0), t0 + ms(20));
    assert!(c.command(t0 + ms(20)).0.v > 0.0);
    (c, queue)
}
