use clap::Parser;
use std::process::ExitCode;

fn main() -> ExitCode {
    let cli = rehab_console::cli::Cli::parse();
    match rehab_console::cli::run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
