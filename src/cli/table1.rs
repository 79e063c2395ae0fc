//! `sport-viz table1`: Table 1 in README.md and the model card, from the committed reports.

use anyhow::Result;
use clap::Args;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Args)]
pub struct Table1Command {
    /// Fail (exit 1) when README.md or the model card differs from the reports.
    #[arg(long)]
    pub check: bool,
    /// The repository root.
    #[arg(long, default_value = ".")]
    pub root: PathBuf,
}

impl Table1Command {
    pub fn run(self) -> Result<ExitCode> {
        let Table1Command { check, root } = self;
        let paths = sport_viz::eval::table1::update(&root, check)?;
        for p in paths {
            println!(
                "{} {}",
                if check { "checked" } else { "wrote" },
                p.display()
            );
        }
        Ok(ExitCode::SUCCESS)
    }
}
