//! `capture`: one binary, many subcommands. `main` only parses arguments and dispatches;
//! each subcommand lives in `commands/` and calls into the library crates.

mod commands;
mod config;

use clap::Parser;

fn main() -> std::process::ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .init();
    let cli = commands::Cli::parse();
    match commands::run(cli) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(error) => {
            eprintln!("capture: error: {error:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
