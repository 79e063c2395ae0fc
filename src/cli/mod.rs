//! The commands of the binary: one file per command, each an args struct with a `run`. This is
//! the only part of the crate that uses clap and indicatif.

mod args;
mod bench;
mod dataset;
mod eval;
mod gen;
mod model;
mod objects;
mod run;
mod scene;
mod table1;

use anyhow::Result;
use clap::{Parser, Subcommand};
use std::process::ExitCode;

/// Debug language-conditioned object placements (SPORT): run a placement on a scene and write a
/// Rerun recording of every stage.
#[derive(Parser)]
#[command(
    name = "sport-viz",
    version,
    args_conflicts_with_subcommands = true,
    subcommand_negates_reqs = true
)]
pub struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
    #[command(flatten)]
    run: run::RunCommand,
}

#[derive(Subcommand)]
enum Command {
    /// Create or inspect scene files.
    #[command(subcommand)]
    Scene(scene::SceneCommand),
    /// Generate a dataset of physically valid placements with instructions (safetensors shards).
    Gen(gen::GenCommand),
    /// Look at a generated dataset.
    #[command(subcommand)]
    Dataset(dataset::DatasetCommand),
    /// Measure pose accuracy, physical realism and overall success on unseen objects (Table 1).
    Eval(eval::EvalCommand),
    /// Regenerate Table 1 in README.md and the model card from the committed reports
    /// (reports/table1/table.json lists the rows); --check only compares.
    Table1(table1::Table1Command),
    /// The object library.
    #[command(subcommand)]
    Objects(objects::ObjectsCommand),
    /// Model folders (encoder.onnx, denoiser.onnx): check one against the interface.
    #[command(subcommand)]
    Model(model::ModelCommand),
    /// Print render time and settle-check throughput.
    Bench(bench::BenchCommand),
}

impl Cli {
    /// A run that streams to a viewer (a closed socket must not kill it by SIGPIPE).
    pub fn streams_to_viewer(&self) -> bool {
        self.command.is_none() && self.run.streams_to_viewer()
    }

    /// The long runs that stop at a safe point on Ctrl-C.
    pub fn stops_on_ctrl_c(&self) -> bool {
        matches!(self.command, Some(Command::Gen(_) | Command::Eval(_)))
    }

    pub fn run(self) -> Result<ExitCode> {
        match self.command {
            None => self.run.run(),
            Some(Command::Scene(c)) => c.run(),
            Some(Command::Gen(c)) => c.run(),
            Some(Command::Dataset(c)) => c.run(),
            Some(Command::Eval(c)) => c.run(),
            Some(Command::Table1(c)) => c.run(),
            Some(Command::Objects(c)) => c.run(),
            Some(Command::Model(c)) => c.run(),
            Some(Command::Bench(c)) => c.run(),
        }
    }
}
