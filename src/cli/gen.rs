//! `sport-viz gen`: generate a dataset of physically valid placements with instructions.

use super::args;
use anyhow::{bail, Result};
use clap::Args;
use sport_viz::datagen;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Args)]
pub struct GenCommand {
    #[arg(long, value_enum, default_value_t = args::SplitArg::Train)]
    pub split: args::SplitArg,
    /// Total instances of the dataset (all machines together).
    #[arg(long)]
    pub instances: u64,
    /// Output folder (shards resume: complete ones are kept).
    #[arg(long)]
    pub out: PathBuf,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Make only the shards k, k+n, k+2n, ... (one of n machines), e.g. 3/8.
    #[arg(long, default_value = "0/1")]
    pub shard: String,
    /// Instances per shard file.
    #[arg(long, default_value_t = 500)]
    pub per_shard: usize,
    /// Phrasings: the training ones, or only those held out of training.
    #[arg(long, value_enum, default_value_t = args::PhrasingArg::Train)]
    pub phrasing: args::PhrasingArg,
    /// Points per object cloud.
    #[arg(long, default_value_t = 256)]
    pub points: usize,
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Store as goal the roomiest of this many valid samples of the relation's region (the
    /// smaller of its margin inside the region and its gap to the neighbours); 1: the first.
    #[arg(long, default_value_t = 1)]
    pub roomiest_goal_of: usize,
}

impl GenCommand {
    pub fn run(self) -> Result<ExitCode> {
        let GenCommand {
            split,
            instances,
            out,
            seed,
            shard,
            per_shard,
            phrasing,
            points,
            threads,
            roomiest_goal_of,
        } = self;
        let part = datagen::parse_shard_spec(&shard)?;
        if instances == 0 || per_shard == 0 || points == 0 || roomiest_goal_of == 0 {
            bail!("--instances, --per-shard, --points and --roomiest-goal-of must be positive");
        }
        let cfg = datagen::GenConfig {
            split: split.into(),
            phrasing: phrasing.into(),
            seed,
            points_per_object: points,
            per_shard,
            roomiest_goal_of,
            ..Default::default()
        };
        let threads = args::threads_or_all(threads);
        let bar = args::Bar::counting("generating", 0);
        let summary = datagen::run(&cfg, instances, &out, part, threads, &bar);
        bar.clear();
        let summary = summary?;
        println!(
                "{} shard(s) written, {} already complete; {} instances in {:.1} s ({:.2} valid instances/s/core on {threads} thread(s))",
                summary.shards_written,
                summary.shards_skipped,
                summary.instances_written,
                summary.seconds,
                summary.instances_written as f64 / summary.seconds.max(1e-9) / threads as f64
            );
        print_stats(&summary.stats);
        Ok(ExitCode::SUCCESS)
    }
}

pub(super) fn print_stats(stats: &datagen::Stats) {
    println!("relation      accepted  attempts  rejected  (no pose / collision / unstable / displaced / lost in settle / unnameable / hidden / other)");
    for (r, s) in stats {
        println!(
            "{:<12} {:>9} {:>9} {:>8.1}%  ({} / {} / {} / {} / {} / {} / {} / {})",
            r.as_str(),
            s.accepted,
            s.attempts,
            s.rejection_rate() * 100.0,
            s.no_pose,
            s.collision,
            s.unstable,
            s.others_displaced,
            s.relation_lost_in_settle,
            s.unnameable,
            s.not_visible,
            s.other
        );
    }
}
