//! `tracksight`: parse the command line, start tracing, run, map errors to exit codes
//! (2 for bad input, 1 for other failures).

mod terrain_commands;

use clap::Parser;
use tracksight::config::{Cli, Command};

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| "info,tower_http=warn".into()),
        )
        .with_writer(std::io::stderr)
        .init();
    let args = match cli.command {
        Some(Command::Serve(a)) => *a,
        Some(Command::Predict(a)) => return predict(&a),
        Some(Command::Plan(a)) => return plan(&a),
        Some(Command::Drive(a)) => return drive(&a),
        Some(Command::EvalTracking(a)) => return eval_tracking(&a),
        Some(Command::Terrain { command }) => return terrain_commands::run(&command),
        Some(Command::Replay(a)) => return replay(&a),
        Some(Command::SimRobot(a)) => return sim_robot(&a),
        None => cli.serve,
    };
    let config = match args.check() {
        Ok(c) => c,
        Err(e) => {
            eprintln!("tracksight: {e}");
            return std::process::ExitCode::from(2);
        }
    };
    until_signal("tracksight", |shutdown| async move {
        let listener = tokio::net::TcpListener::bind(config.bind)
            .await
            .map_err(|e| anyhow::anyhow!("cannot listen on {}: {e} (is another tracksight running? try --bind 127.0.0.1:8081)", config.bind))?;
        tracksight::app::run(config, listener, shutdown).await
    })
}

/// Runs a long-lived command on a tokio runtime until Ctrl-C or SIGTERM (`shutdown`
/// resolves then); a failure exits 1 with `name: error`.
fn until_signal<F, Fut>(name: &str, run: F) -> std::process::ExitCode
where
    F: FnOnce(std::pin::Pin<Box<dyn std::future::Future<Output = ()> + Send>>) -> Fut,
    Fut: std::future::Future<Output = anyhow::Result<()>>,
{
    let runtime = match tokio::runtime::Runtime::new() {
        Ok(r) => r,
        Err(e) => {
            eprintln!("{name}: cannot start the async runtime: {e}");
            return std::process::ExitCode::from(1);
        }
    };
    let result = runtime.block_on(async {
        let shutdown = tracksight::app::shutdown_signal()
            .map_err(|e| anyhow::anyhow!("cannot install signal handlers: {e}"))?;
        run(Box::pin(shutdown)).await
    });
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("{name}: {e:#}");
            std::process::ExitCode::from(1)
        }
    }
}

/// `tracksight sim-robot --connect URL --token T`: the reference robot agent.
fn sim_robot(args: &tracksight::config::SimRobotArgs) -> std::process::ExitCode {
    let robot = match args
        .check()
        .map_err(|e| e.to_string())
        .and_then(|c| tracksight::app::embedded_robot(&c).map_err(|e| format!("{e:#}")))
    {
        Ok(r) => r,
        Err(e) => {
            eprintln!("tracksight sim-robot: {e}");
            return std::process::ExitCode::from(2);
        }
    };
    until_signal("tracksight sim-robot", |shutdown| async move {
        println!("tracksight sim-robot: linking to {}", args.connect);
        tracksight::bridge::agent::run(&args.connect, &args.token, robot, shutdown).await
    })
}

/// `tracksight replay FILE`: bad input exits 2 before anything is served.
fn replay(args: &tracksight::config::ReplayArgs) -> std::process::ExitCode {
    let checked = args.params().map_err(|e| e.to_string()).and_then(|p| {
        tracksight::replay::Log::read(&args.file)
            .map(|log| (p, log))
            .map_err(|e| e.to_string())
    });
    let (params, log) = match checked {
        Ok(x) => x,
        Err(e) => {
            eprintln!("tracksight replay: {e}");
            return std::process::ExitCode::from(2);
        }
    };
    until_signal("tracksight replay", |shutdown| async move {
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
        tracksight::replay::server::run(std::sync::Arc::new(log), params, listener, shutdown).await
    })
}

/// Runs a one-shot subcommand: bad input exits 2, a failure 1, the result is one JSON
/// document on stdout.
pub(crate) fn one_shot<T: serde::Serialize>(
    name: &str,
    run: impl FnOnce() -> Result<Result<T, String>, String>,
) -> std::process::ExitCode {
    let out = match run() {
        Err(e) => {
            eprintln!("tracksight {name}: {e}");
            return std::process::ExitCode::from(2);
        }
        Ok(Err(e)) => {
            eprintln!("tracksight {name}: {e}");
            return std::process::ExitCode::from(1);
        }
        Ok(Ok(out)) => out,
    };
    match serde_json::to_string(&out) {
        Ok(json) => {
            println!("{json}");
            std::process::ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("tracksight {name}: cannot write the result: {e}");
            std::process::ExitCode::from(1)
        }
    }
}

fn predict(args: &tracksight::config::PredictArgs) -> std::process::ExitCode {
    one_shot("predict", || {
        let config = args.check().map_err(|e| e.to_string())?;
        let start = tracksight::predict::StartState::at_rest(config.start);
        Ok(Ok(config.predictor.predict(&start, config.cmd)))
    })
}

fn plan(args: &tracksight::config::PlanArgs) -> std::process::ExitCode {
    one_shot("plan", || {
        let mut c = args.check().map_err(|e| e.to_string())?;
        let from = [c.start.x, c.start.y];
        c.planner
            .set_goal(from, c.goal)
            .map_err(|e| e.to_string())?;
        Ok(c.planner.plan(from).map_err(|e| e.to_string()))
    })
}

fn drive(args: &tracksight::config::DriveArgs) -> std::process::ExitCode {
    one_shot("drive", || {
        let (mut c, params, seed) = args.check().map_err(|e| e.to_string())?;
        let sim_params = tracksight::sim::SimParams {
            seed,
            ..Default::default()
        };
        let mut sim =
            tracksight::sim::SimRobot::new(c.terrain.clone(), c.robot.clone(), sim_params, c.start)
                .map_err(|e| format!("--start: {e}"))?;
        let truth = c.terrain.clone();
        Ok(
            tracksight::plan::drive::drive(&mut sim, &mut c.planner, &truth, c.goal, params)
                .map_err(|e| e.to_string()),
        )
    })
}

fn eval_tracking(args: &tracksight::config::EvalTrackingArgs) -> std::process::ExitCode {
    use tracksight::estimate::tracking;
    one_shot("eval-tracking", || {
        let c = args.check().map_err(|e| e.to_string())?;
        let groups = tracking::trials(
            &c.terrain,
            &c.robot,
            c.start,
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
                return Ok(Err(format!("cannot write {}: {e}", path.display())));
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
        Ok(Ok(out))
    })
}
