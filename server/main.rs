//! `tracksight`: parse the command line, start tracing, run the command, exit with its
//! code (2 for bad input, 1 for other failures). The commands live in [`tracksight::cli`].

use clap::Parser;

fn main() -> std::process::ExitCode {
    let cli = tracksight::config::Cli::parse();
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| "info,tower_http=warn".into()),
        )
        .with_writer(std::io::stderr)
        // Colour codes only for a terminal: not in `docker logs`, a file or a pipe.
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .init();
    match tracksight::cli::run(cli) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("{e}");
            std::process::ExitCode::from(e.exit_code())
        }
    }
}
