//! `sport-viz dataset show|stats`: look at a generated dataset.

use anyhow::Result;
use clap::Subcommand;
use sport_viz::{datagen, scene};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Subcommand)]
pub enum DatasetCommand {
    /// Write one generated instance as a scene file (then record it with `sport-viz FILE`).
    Show {
        /// Dataset folder.
        dir: PathBuf,
        #[arg(long)]
        instance: u64,
        /// Scene file to write.
        #[arg(short, long)]
        out: PathBuf,
    },
    /// Summarise a dataset folder: instances, relations, rejection rates.
    Stats { dir: PathBuf },
}

impl DatasetCommand {
    pub fn run(self) -> Result<ExitCode> {
        match self {
            DatasetCommand::Show { dir, instance, out } => {
                let (s, meta, goal) = datagen::show_instance(&dir, instance)?;
                scene::write_scene(&s, &out)?;
                let t = goal.translation;
                println!(
                    "wrote {}: \"{}\" ({}), goal ({:.3}, {:.3}, {:.3}) m",
                    out.display(),
                    meta.instruction,
                    meta.relation.as_str(),
                    t.x,
                    t.y,
                    t.z
                );
                println!(
                    "record it with: sport-viz {} --instruction 0",
                    out.display()
                );
                Ok(ExitCode::SUCCESS)
            }
            DatasetCommand::Stats { dir } => {
                let shards = datagen::read_dataset(&dir)?;
                let mut stats = datagen::Stats::new();
                for (_, c) in &shards {
                    datagen::merge_stats(&mut stats, &c.stats);
                }
                let count: usize = shards.iter().map(|(_, c)| c.instances.len()).sum();
                println!(
                    "{}: {} shard(s), {count} instances",
                    dir.display(),
                    shards.len()
                );
                super::gen::print_stats(&stats);
                Ok(ExitCode::SUCCESS)
            }
        }
    }
}
