//! `cyolo`: serve, detect, encode, inspect, export, train and evaluate (see `cyolo --help`).
mod cli;

fn main() -> anyhow::Result<()> {
    cli::main()
}
