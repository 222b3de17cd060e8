//! `armplan` command line: glue between clap and the library (one module per subcommand in
//! `cli/`).

use std::process::ExitCode;

use clap::Parser;

mod cli;

fn main() -> ExitCode {
    let args = cli::Cli::parse();
    match cli::execute(args.command) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("armplan: error: {e:#}");
            ExitCode::from(cli::EXIT_INPUT)
        }
    }
}
