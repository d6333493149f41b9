//! The command line's commands: `serve` (the default), `predict`, `plan`, `drive`,
//! `eval-tracking`, `replay`, `sim-robot` and `terrain ...`. [`run`] dispatches a parsed
//! [`Cli`]; every body fails with a [`Fail`] that says whether the input was bad (exit 2) or
//! the work failed (exit 1), and [`CliError`] names the command. `main.rs` only parses,
//! starts tracing and exits with the code.

mod calibrate;
mod health;
pub mod study;
mod terrain;
pub mod traversability;

use crate::config::{Cli, Command};
use std::fmt::Display;

/// How a command ended badly.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Fail {
    /// Bad input: flags, files, values (exit 2). Nothing was done.
    Usage(String),
    /// The work itself failed (exit 1).
    Failed(String),
}

impl Fail {
    pub fn failed(e: impl Display) -> Self {
        Fail::Failed(e.to_string())
    }
}

/// A `String` error in a command body is bad input unless said otherwise.
impl From<String> for Fail {
    fn from(e: String) -> Self {
        Fail::Usage(e)
    }
}

/// A command that ended badly, as the user is told.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{command}: {message}")]
pub struct CliError {
    /// `tracksight`, `tracksight predict`, ...
    pub command: String,
    pub usage: bool,
    pub message: String,
}

impl CliError {
    /// 2 for bad input, 1 for a failure.
    pub fn exit_code(&self) -> u8 {
        if self.usage {
            2
        } else {
            1
        }
    }
}

fn named(command: &str, f: Fail) -> CliError {
    let (usage, message) = match f {
        Fail::Usage(m) => (true, m),
        Fail::Failed(m) => (false, m),
    };
    CliError {
        command: command.to_string(),
        usage,
        message,
    }
}

/// Runs the command `cli` names (the server when it names none).
pub fn run(cli: Cli) -> Result<(), CliError> {
    let (name, r) = match cli.command {
        Some(Command::Serve(a)) => ("tracksight", serve(*a)),
        None => ("tracksight", serve(cli.serve)),
        Some(Command::Predict(a)) => ("tracksight predict", predict(&a)),
        Some(Command::Plan(a)) => ("tracksight plan", plan(&a)),
        Some(Command::Drive(a)) => ("tracksight drive", drive(&a)),
        Some(Command::EvalTracking(a)) => ("tracksight eval-tracking", eval_tracking(&a)),
        Some(Command::Terrain { command }) => (terrain::name(&command), terrain::run(&command)),
        Some(Command::Traversability { command }) => (
            traversability::name(&command),
            traversability::run(&command),
        ),
        Some(Command::Study { command }) => (study::name(&command), study::run(&command)),
        Some(Command::Calibrate(a)) => ("tracksight calibrate", calibrate::calibrate(&a)),
        Some(Command::Simulate(a)) => ("tracksight simulate", calibrate::simulate(&a)),
        Some(Command::Replay(a)) => ("tracksight replay", replay(&a)),
        Some(Command::SimRobot(a)) => ("tracksight sim-robot", sim_robot(&a)),
        Some(Command::Recover(a)) => ("tracksight recover", recover(&a)),
        Some(Command::Health(a)) => ("tracksight health", health::run(&a)),
    };
    r.map_err(|f| named(name, f))
}

/// One progress line on stderr, redrawn in place on a terminal.
fn progress_line(text: &str, done: bool) {
    use std::io::Write;
    let mut e = std::io::stderr().lock();
    // Progress is best effort: a closed or full stderr must not stop the work.
    write!(e, "\r\x1b[2K{text}{}", if done { "\n" } else { "" }).ok();
    // Best effort too, for the same reason.
    e.flush().ok();
}

fn bar(done: usize, total: usize) -> String {
    let w = 24;
    let k = (done * w).checked_div(total).unwrap_or(w).min(w);
    format!("[{}{}]", "#".repeat(k), "-".repeat(w - k))
}

fn serve(args: crate::config::ServeArgs) -> Result<(), Fail> {
    let config = args.check().map_err(|e| Fail::Usage(e.to_string()))?;
    until_signal(|shutdown| async move {
        let listener = tokio::net::TcpListener::bind(config.bind)
            .await
            .map_err(|e| anyhow::anyhow!("cannot listen on {}: {e} (is another tracksight running? try --bind 127.0.0.1:8081)", config.bind))?;
        crate::app::run(config, listener, shutdown).await
    })
}

/// Runs a long-lived command on a tokio runtime until Ctrl-C or SIGTERM (`shutdown`
/// resolves then); a failure exits 1 with `name: error`.
fn until_signal<F, Fut>(run: F) -> Result<(), Fail>
where
    F: FnOnce(std::pin::Pin<Box<dyn std::future::Future<Output = ()> + Send>>) -> Fut,
    Fut: std::future::Future<Output = anyhow::Result<()>>,
{
    let runtime = tokio::runtime::Runtime::new()
        .map_err(|e| Fail::failed(format!("cannot start the async runtime: {e}")))?;
    let result = runtime.block_on(async {
        let shutdown = crate::app::shutdown_signal()
            .map_err(|e| anyhow::anyhow!("cannot install signal handlers: {e}"))?;
        run(Box::pin(shutdown)).await
    });
    result.map_err(|e| Fail::failed(format!("{e:#}")))
}

/// `tracksight sim-robot --connect URL --token T`: the reference robot agent.
fn sim_robot(args: &crate::config::SimRobotArgs) -> Result<(), Fail> {
    let robot = args
        .check()
        .map_err(|e| e.to_string())
        .and_then(|c| crate::app::embedded_robot(&c).map_err(|e| format!("{e:#}")))?;
    until_signal(|shutdown| async move {
        println!("tracksight sim-robot: linking to {}", args.connect);
        crate::bridge::agent::run(&args.connect, &args.token, robot, shutdown).await
    })
}

/// `tracksight recover FILE [--out F]`: what cannot be read or would be overwritten exits
/// 2; a failed write exits 1.
fn recover(args: &crate::config::RecoverArgs) -> Result<(), Fail> {
    use crate::record::recover::{default_out, recover, RecoverError};
    let out = args.out.clone().unwrap_or_else(|| default_out(&args.file));
    one_shot(|| match recover(&args.file, &out) {
        Ok(r) => {
            eprintln!(
                "tracksight recover: {} messages{} into {}",
                r.messages,
                if r.was_cut {
                    " up to the cut"
                } else {
                    " (the file was whole)"
                },
                r.file.display()
            );
            Ok(r)
        }
        Err(e @ RecoverError::Write { .. }) => Err(Fail::failed(e)),
        Err(e) => Err(Fail::Usage(e.to_string())),
    })
}

/// `tracksight replay FILE`: bad input exits 2 before anything is served.
fn replay(args: &crate::config::ReplayArgs) -> Result<(), Fail> {
    let checked = args.params().map_err(|e| e.to_string()).and_then(|p| {
        crate::replay::Log::read(&args.file)
            .map(|log| (p, log))
            .map_err(|e| e.to_string())
    });
    let (params, log) = checked?;
    until_signal(|shutdown| async move {
        let listener = tokio::net::TcpListener::bind(args.bind)
            .await
            .map_err(|e| {
                anyhow::anyhow!(
                    "cannot listen on {}: {e} (try --bind 127.0.0.1:8081)",
                    args.bind
                )
            })?;
        let addr = listener.local_addr()?;
        println!(
            "tracksight: replaying {} ({} messages, {:.1} s{}) on http://{addr}",
            log.source,
            log.messages.len(),
            log.duration_s(),
            if log.cut {
                ", cut short: the server did not stop cleanly"
            } else {
                ""
            }
        );
        crate::replay::server::run(std::sync::Arc::new(log), params, listener, shutdown).await
    })
}

/// Runs a one-shot subcommand whose result is one JSON document on stdout.
fn one_shot<T: serde::Serialize>(run: impl FnOnce() -> Result<T, Fail>) -> Result<(), Fail> {
    let out = run()?;
    let json = serde_json::to_string(&out)
        .map_err(|e| Fail::failed(format!("cannot write the result: {e}")))?;
    println!("{json}");
    Ok(())
}

fn predict(args: &crate::config::PredictArgs) -> Result<(), Fail> {
    one_shot(|| {
        let config = args.check().map_err(|e| e.to_string())?;
        let start = crate::predict::StartState::at_rest(config.start);
        Ok(config.predictor.predict(&start, config.cmd))
    })
}

fn plan(args: &crate::config::PlanArgs) -> Result<(), Fail> {
    one_shot(|| {
        let mut c = args.check().map_err(|e| e.to_string())?;
        let from = [c.start.x, c.start.y];
        c.planner
            .set_goal(from, c.goal)
            .map_err(|e| e.to_string())?;
        c.planner.plan(from).map_err(Fail::failed)
    })
}

fn drive(args: &crate::config::DriveArgs) -> Result<(), Fail> {
    one_shot(|| {
        let (mut c, params, seed, network) = args.check().map_err(|e| e.to_string())?;
        let sim_params = crate::sim::SimParams {
            seed,
            ..Default::default()
        };
        let mut sim =
            crate::sim::SimRobot::new(c.terrain.clone(), c.robot.clone(), sim_params, c.start)
                .map_err(|e| format!("--start: {e}"))?;
        let truth = c.terrain.clone();
        crate::lab::drive::drive_with(
            &mut sim,
            &mut c.planner,
            &truth,
            c.goal,
            params,
            network.as_deref(),
        )
        .map_err(Fail::failed)
    })
}

fn eval_tracking(args: &crate::config::EvalTrackingArgs) -> Result<(), Fail> {
    use crate::lab::tracking;
    one_shot(|| {
        let c = args.check().map_err(|e| e.to_string())?;
        let course = tracking::Course {
            terrain: &c.terrain,
            robot: &c.robot,
            start: c.start,
        };
        let groups = tracking::trials(
            &course,
            &c.controllers,
            &c.params,
            c.trials,
            |controller, k| {
                eprintln!(
                    "eval-tracking: {controller:?} trial {} of {}",
                    k + 1,
                    c.trials
                )
            },
        )
        .map_err(|e| format!("--start: {e}"))?;
        if let Some(path) = &c.plot {
            let title = format!(
                "{} on {}: {} m square, {} trial(s)",
                c.robot.name, c.terrain.name, c.params.side_m, c.trials
            );
            if let Err(e) = std::fs::write(path, tracking::plot_svg(&title, &groups)) {
                return Err(Fail::failed(format!(
                    "cannot write {}: {e}",
                    path.display()
                )));
            }
            eprintln!("eval-tracking: wrote {}", path.display());
        }
        let out = match &groups[..] {
            [(one, _)] => serde_json::to_value(one).unwrap_or_default(),
            many => {
                let mut m = serde_json::Map::new();
                for (g, _) in many {
                    let key = format!("{:?}", g.controller).to_lowercase();
                    m.insert(key, serde_json::to_value(g).unwrap_or_default());
                }
                if let [(pd, _), (adrc, _)] = many {
                    if pd.mcte > 0.0 {
                        m.insert("mcte_reduction".into(), (1.0 - adrc.mcte / pd.mcte).into());
                    }
                }
                serde_json::Value::Object(m)
            }
        };
        Ok(out)
    })
}
