//! `sport-viz objects list`: the object library with sizes and synonyms.

use super::args;
use anyhow::Result;
use clap::Subcommand;
use sport_viz::assets;
use std::process::ExitCode;

#[derive(Subcommand)]
pub enum ObjectsCommand {
    /// List the objects with their sizes.
    List {
        #[arg(long, value_enum)]
        split: Option<args::SplitArg>,
    },
}

impl ObjectsCommand {
    pub fn run(self) -> Result<ExitCode> {
        match self {
            ObjectsCommand::List { split } => {
                let splits: Vec<assets::Split> = match split {
                    Some(s) => vec![s.into()],
                    None => vec![assets::Split::Train, assets::Split::Test],
                };
                for sp in splits {
                    match assets::library(sp) {
                        Ok(lib) => {
                            println!("{} split: {} object kinds", sp.as_str(), lib.len());
                            for a in lib {
                                let size = a.nominal_size_m();
                                println!(
                                    "  {:<52} {:<8} {:<18} {:<22} ~{:.3} x {:.3} x {:.3} m",
                                    a.asset_id,
                                    a.color.map(|c| c.0).unwrap_or("any"),
                                    a.label,
                                    a.synonyms.join(", "),
                                    size[0],
                                    size[1],
                                    size[2]
                                );
                            }
                        }
                        Err(e) => println!("{} split: unavailable: {e}", sp.as_str()),
                    }
                }
                Ok(ExitCode::SUCCESS)
            }
        }
    }
}
