//! The `kerrain` command line: parses arguments, calls the library crates, prints
//! errors as one line and maps them to exit codes (0 ok, 1 error, 2 usage).

mod bench;
mod cli;
mod config;
mod eval;
mod experiment;
mod figure;
mod ingest;
mod predict;
mod run;
mod synth;

use std::process::ExitCode;

use clap::Parser;

/// The command as typed (program name normalised to `kerrain`), recorded in results so
/// every table names the command that made it.
pub fn command_line() -> String {
    std::iter::once("kerrain".to_string())
        .chain(std::env::args().skip(1))
        .collect::<Vec<_>>()
        .join(" ")
}

fn main() -> ExitCode {
    let args = cli::Cli::parse();
    kerrain_pipeline::outputs::ignore_sigxfsz();
    let result = match args.command {
        cli::Command::Predict(a) => predict::run(&a),
        cli::Command::Experiment(a) => experiment::run(&a),
        cli::Command::Synth(a) => synth::run(&a),
        cli::Command::Bench(a) => bench::run(&a),
        cli::Command::Eval(a) => eval::run(&a),
        cli::Command::Figure(a) => figure::run(&a),
        cli::Command::Run(a) => run::run(&a),
        cli::Command::Plan(a) => run::plan(&a),
        cli::Command::Learn(a) => run::learn(&a),
        cli::Command::Tiles(a) => run::tiles(&a),
        cli::Command::Stitch(a) => run::stitch(&a),
        cli::Command::Status(a) => run::status(&a),
        cli::Command::Info(a) => ingest::info(&a),
        cli::Command::Reduce(a) => ingest::reduce(&a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            // One line: the context chain joined, outermost first.
            let chain: Vec<String> = e.chain().map(|c| c.to_string()).collect();
            eprintln!("kerrain: error: {}", chain.join(": "));
            ExitCode::from(1)
        }
    }
}
