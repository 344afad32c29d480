//! `cyolo`: serve, detect, encode, inspect, export, train and evaluate (see `cyolo --help`).
mod cli;

use std::process::ExitCode;

fn main() -> ExitCode {
    match cli::main() {
        Ok(()) => ExitCode::SUCCESS,
        // `cyolo info MODEL | head -1`: the reader has what it wanted.
        Err(e) if cli::closed_stdout(&e) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("{}", cli::report(&e));
            let trace = e.backtrace();
            if trace.status() == std::backtrace::BacktraceStatus::Captured {
                eprintln!("\nStack backtrace:\n{trace}");
            }
            ExitCode::FAILURE
        }
    }
}
