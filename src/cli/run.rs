//! The default command, `sport-viz SCENE --cmd "..."`: one placement on a scene file or a ROS 2
//! bag's frame, recorded to a `.rrd` file and/or a running viewer.

use super::args;
use anyhow::{bail, Context, Result};
use clap::Args;
use sport_viz::capture::{bag, CaptureReport};
use sport_viz::{pipeline, scene, viz};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

#[derive(Args)]
pub struct RunCommand {
    /// Scene file (.mcap) to run on.
    #[arg(required = true)]
    scene: Option<PathBuf>,
    /// The instruction, e.g. "put the red mug to the left of the bowl". Without it, the scene's
    /// stored instruction number --instruction is used.
    #[arg(long = "cmd")]
    cmd: Option<String>,
    /// Which of the scene's stored instructions to run when --cmd is not given.
    #[arg(long, default_value_t = 0)]
    instruction: usize,
    /// Where to save the recording (default: recordings/<scene>-<instruction>.rrd).
    #[arg(long)]
    save: Option<PathBuf>,
    /// Stream to a running Rerun viewer (optionally at this gRPC URL) instead of saving;
    /// with --save, do both.
    #[arg(long, num_args = 0..=1, default_missing_value = "")]
    connect: Option<String>,
    #[command(flatten)]
    sampler: args::SamplerArgs,
    /// Seed of the sampler.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Step the diffusion sampler from the terminal (n: next step, c: continue, t N: run to
    /// step N, s SEED: resample with another seed, p: print the pose), streaming to the viewer
    /// (saving a .rrd instead when none is running).
    #[arg(long)]
    interactive: bool,
    /// For a ROS 2 bag: the colour image topic (default: detected from driver names).
    #[arg(long)]
    color_topic: Option<String>,
    /// For a ROS 2 bag: the registered depth topic.
    #[arg(long)]
    depth_topic: Option<String>,
    /// For a ROS 2 bag: the colour camera_info topic.
    #[arg(long)]
    info_topic: Option<String>,
    /// For a ROS 2 bag: use the frame nearest to this many seconds after the bag's start
    /// (default: the first colour frame).
    #[arg(long)]
    at: Option<f64>,
    /// For a ROS 2 bag: fuse this many registered depth frames around --at (per-pixel median of
    /// the valid ones) before import: noise and holes drop. The camera must not move meanwhile.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..=255))]
    frames: u64,
}

impl RunCommand {
    /// Streams to a viewer (`--connect`, or `--interactive`, which streams unless saving).
    pub fn streams_to_viewer(&self) -> bool {
        self.connect.is_some() || self.interactive
    }

    /// Runs the placement on the scene (or a bag's frame) and writes its recording.
    pub fn run(self) -> Result<ExitCode> {
        let path = self.scene.clone().context("give a scene file (.mcap)")?;
        let (s, capture_report) = self.load_scene(&path)?;
        let command = self.command_of(&s, &path)?;
        let sinks = self.sinks(&path, &command)?;
        let spec = self.sampler.spec();
        let opts = pipeline::RunOptions {
            sampler: spec.kind,
            seed: self.seed,
            ..Default::default()
        };
        // Load the model before the recording starts: a bad model is an error, not a recording.
        let mut sampler = spec.build(self.seed)?;
        let mut recording = viz::Recording::start(&format!("{} — {}", s.name, command), &sinks)?;
        if let Some(report) = &capture_report {
            recording.log_capture(report);
        }
        if self.interactive {
            let stdin = std::io::stdin();
            let mut results = sport_viz::viz::interactive::run(
                &s,
                &command,
                &opts,
                sampler.as_mut(),
                &mut recording,
                stdin.lock(),
                std::io::stdout(),
            );
            if let Some(p) = finish_recording(recording)? {
                println!("recording: {}", p.display());
            }
            return Ok(match results.pop() {
                Some(Ok(_)) => ExitCode::SUCCESS,
                _ => ExitCode::from(2),
            });
        }
        let result = pipeline::run_with(&s, &command, &opts, sampler.as_mut(), &mut recording);
        // The recording is kept on failure too: it shows the scene and where the run stopped.
        let saved = finish_recording(recording)?;
        let where_ = saved
            .map(|p| format!("recording: {}", p.display()))
            .unwrap_or_else(|| "recording streamed to the viewer".into());
        match result {
            Ok(report) => {
                print!("{}", pipeline::summary(&s, &report));
                println!("{where_}");
                Ok(ExitCode::SUCCESS)
            }
            Err(e) => {
                eprintln!("error: {e}");
                eprintln!("{where_}");
                Ok(ExitCode::from(2))
            }
        }
    }

    /// The scene file, or a ROS 2 bag's frame imported (table plane, clusters) with its capture
    /// report. Streamed, never read whole: a bag may be many GiB. A file that is not a readable
    /// bag is read as a scene file (whose reader names what is wrong with it).
    fn load_scene(&self, path: &Path) -> Result<(scene::Scene, Option<CaptureReport>)> {
        let bag_index = bag::BagIndex::of_file(path).ok();
        let Some(index) = bag_index.filter(|i| i.is_bag()) else {
            return Ok((scene::read_scene(path)?, None));
        };
        let choice = bag::TopicChoice {
            color: self.color_topic.clone(),
            depth: self.depth_topic.clone(),
            info: self.info_topic.clone(),
        };
        let (s, report, topics) =
            bag::scene_from_bag_file(&index, path, &choice, self.at, self.frames as usize)?;
        println!(
            "bag: colour {}, depth {}, camera_info {}; {} object(s) found",
            topics[0],
            topics[1],
            topics[2],
            s.objects.len()
        );
        for c in report.clusters.iter().filter(|c| c.kept) {
            println!("  {}", c.reason);
        }
        Ok((s, Some(report)))
    }

    /// `--cmd`, else the scene's stored instruction number `--instruction`.
    fn command_of(&self, s: &scene::Scene, path: &Path) -> Result<String> {
        if let Some(c) = &self.cmd {
            return Ok(c.clone());
        }
        match s.instructions.get(self.instruction) {
            Some(ins) => Ok(ins.text.clone()),
            None if s.instructions.is_empty() => bail!(
                "{} stores no instructions: give one with --cmd \"...\"",
                path.display()
            ),
            None => bail!(
                "{} has {} instruction(s) (0..{}), not {}: pick one with --instruction or give --cmd",
                path.display(),
                s.instructions.len(),
                s.instructions.len() - 1,
                self.instruction
            ),
        }
    }

    /// Where the recording goes. --interactive streams to a viewer unless told to save; with no
    /// viewer listening it saves instead (the gRPC sink would drop everything without a word).
    fn sinks(&self, path: &Path, command: &str) -> Result<viz::Sinks> {
        let mut connect = match (&self.connect, self.interactive && self.save.is_none()) {
            (Some(u), _) if !u.is_empty() => Some(u.clone()),
            (Some(_), _) | (None, true) => Some(viz::DEFAULT_VIEWER_URL.to_owned()),
            (None, false) => None,
        };
        if let Some(url) = &connect {
            if !viz::viewer_reachable(url)? {
                if self.connect.is_some() {
                    bail!(
                        "no Rerun viewer is listening at {url}: start one first (`rerun`, from \
                         pip install rerun-sdk==0.36.3), or leave out --connect to save a .rrd file"
                    );
                }
                eprintln!(
                    "note: no Rerun viewer is listening at {url} (start one with `rerun` to watch \
                     live); saving the recording to a file instead"
                );
                connect = None;
            }
        }
        Ok(viz::Sinks {
            save: match (&self.save, &connect) {
                (Some(p), _) => Some(p.clone()),
                (None, Some(_)) => None,
                (None, None) => Some(default_recording_path(path, command)?),
            },
            connect,
        })
    }
}

fn slug(text: &str) -> String {
    let s: String = text
        .to_lowercase()
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '-' })
        .collect();
    let parts: Vec<&str> = s.split('-').filter(|p| !p.is_empty()).collect();
    parts.join("-").chars().take(60).collect()
}

/// Completes the recording; a viewer that went away mid-stream is a warning when the file was
/// saved anyway (the run's result still stands).
fn finish_recording(recording: viz::Recording) -> Result<Option<PathBuf>> {
    match recording.finish() {
        Err(viz::VizError::StreamLost { saved, detail }) => {
            eprintln!(
                "warning: the viewer stream was cut ({detail}); the recording is saved whole"
            );
            Ok(Some(saved))
        }
        other => Ok(other?),
    }
}

fn default_recording_path(scene_path: &Path, command: &str) -> Result<PathBuf> {
    let dir = PathBuf::from("recordings");
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let stem = scene_path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "scene".into());
    Ok(dir.join(format!("{stem}-{}.rrd", slug(command))))
}
