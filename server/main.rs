//! `tracksight`: parse the command line, start tracing, run, map errors to exit codes
//! (2 for bad input, 1 for other failures).

use clap::Parser;
use tracksight::config::{Cli, Command, ServeArgs};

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
        Some(Command::Serve(a)) => a,
        Some(Command::Predict(a)) => return predict(&a),
        None => ServeArgs::default(),
    };
    let config = match args.check() {
        Ok(c) => c,
        Err(e) => {
            eprintln!("tracksight: {e}");
            return std::process::ExitCode::from(2);
        }
    };
    let runtime = match tokio::runtime::Runtime::new() {
        Ok(r) => r,
        Err(e) => {
            eprintln!("tracksight: cannot start the async runtime: {e}");
            return std::process::ExitCode::from(1);
        }
    };
    let result = runtime.block_on(async {
        let shutdown = tracksight::app::shutdown_signal().map_err(|e| anyhow::anyhow!("cannot install signal handlers: {e}"))?;
        let listener = tokio::net::TcpListener::bind(config.bind)
            .await
            .map_err(|e| anyhow::anyhow!("cannot listen on {}: {e} (is another tracksight running? try --bind 127.0.0.1:8081)", config.bind))?;
        tracksight::app::run(config, listener, shutdown).await
    });
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("tracksight: {e:#}");
            std::process::ExitCode::from(1)
        }
    }
}

fn predict(args: &tracksight::config::PredictArgs) -> std::process::ExitCode {
    let config = match args.check() {
        Ok(c) => c,
        Err(e) => {
            eprintln!("tracksight predict: {e}");
            return std::process::ExitCode::from(2);
        }
    };
    let start = tracksight::predict::StartState::at_rest(config.start);
    let prediction = config.predictor.predict(&start, config.cmd);
    match serde_json::to_string(&prediction) {
        Ok(json) => {
            println!("{json}");
            std::process::ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("tracksight predict: cannot write the result: {e}");
            std::process::ExitCode::from(1)
        }
    }
}
