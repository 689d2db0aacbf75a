//! The `ites` command.

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(name = "ites", version, about = "Train, evaluate and benchmark the ITES agent")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// List the built-in environments.
    Envs,
}

fn main() {
    let cli = Cli::parse();
    match cli.command {
        Command::Envs => println!("(the environment registry is being built)"),
    }
}
