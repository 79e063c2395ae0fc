//! Stepping the diffusion sampler from a terminal (`sport-viz SCENE --cmd ... --interactive`).
//!
//! The run is the ordinary [`pipeline::run_with`]; this module only sits between the sampler and
//! the recording, pausing after denoising steps and flushing the recording so a connected viewer
//! shows the step. Commands (one per line):
//!
//! | command | effect |
//! |---|---|
//! | `n` or empty | take the next step |
//! | `c` | continue to the end without pausing |
//! | `t N` | run to step N (0 = noise ... T = the final pose) |
//! | `p` | print each sample's pose and the relation's verdict at this step |
//! | `s SEED` | finish this sample silently, then resample with SEED |
//! | `q` | finish this run without pausing, then stop |
//! | `h` | list the commands |

use crate::cloud::ObjectCloud;
use crate::geometry::Pose3;
use crate::physics::{BodyState, SettleObserver};
use crate::pipeline::{self, RunError, RunObserver, RunOptions, RunReport};
use crate::relation::{Region, Verdict};
use crate::sampler::{Candidate, DenoiseStep, GoalSampler, SamplerObserver};
use crate::scene::Scene;
use crate::viz::Recording;
use std::io::{BufRead, Write};

const HELP: &str = "commands: n (next step), c (continue), t N (run to step N), p (print pose), s SEED (resample with SEED), q (finish and quit), h (help)";

/// What the user asked for at the last pause.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Mode {
    Step,
    RunTo(usize),
    Continue,
}

struct Stepper<'a, R: BufRead, W: Write> {
    recording: &'a mut Recording,
    input: R,
    output: W,
    mode: Mode,
    resample: Option<u64>,
    quit: bool,
}

fn print_step<W: Write>(out: &mut W, step: &DenoiseStep) {
    for (k, (pose, verdict)) in step.world_from_object.iter().zip(step.verdicts).enumerate() {
        let _ = writeln!(out, "  sample {k}: {}", describe(pose, verdict));
    }
}

fn describe(pose: &Option<Pose3>, verdict: &Option<Verdict>) -> String {
    match pose {
        None => "rotation vectors degenerate (no pose yet)".into(),
        Some(p) => {
            let t = p.translation;
            let (axis, angle) = p.rotation.to_axis_angle();
            let v = verdict
                .as_ref()
                .map(|v| {
                    format!(
                        "{} {} (margin {:+.1} mm)",
                        v.relation.as_str(),
                        if v.holds { "holds" } else { "does not hold" },
                        v.margin_m * 1e3
                    )
                })
                .unwrap_or_default();
            format!(
                "t = ({:.3}, {:.3}, {:.3}) m, rotation {:.1}° about ({:.2}, {:.2}, {:.2}); {v}",
                t.x,
                t.y,
                t.z,
                angle.to_degrees(),
                axis.x,
                axis.y,
                axis.z
            )
        }
    }
}

impl<R: BufRead, W: Write> Stepper<'_, R, W> {
    fn pause(&mut self, step: &DenoiseStep) {
        loop {
            let _ = write!(
                self.output,
                "step {}/{} (t = {}) > ",
                step.index, step.steps, step.t
            );
            let _ = self.output.flush();
            let mut line = String::new();
            // End of input: run on without pausing (a closed terminal must not hang the run).
            if self.input.read_line(&mut line).unwrap_or(0) == 0 {
                let _ = writeln!(self.output);
                self.mode = Mode::Continue;
                return;
            }
            let mut words = line.split_whitespace();
            match (words.next(), words.next()) {
                (None, _) | (Some("n"), _) => return,
                (Some("c"), _) => {
                    self.mode = Mode::Continue;
                    return;
                }
                (Some("t"), Some(n)) => match n.parse::<usize>() {
                    Ok(n) if n > step.index && n <= step.steps => {
                        self.mode = Mode::RunTo(n);
                        return;
                    }
                    _ => {
                        let _ = writeln!(
                            self.output,
                            "give a step after {} and at most {}",
                            step.index, step.steps
                        );
                    }
                },
                (Some("p"), _) => print_step(&mut self.output, step),
                (Some("s"), Some(seed)) => match seed.parse::<u64>() {
                    Ok(seed) => {
                        self.resample = Some(seed);
                        self.mode = Mode::Continue;
                        return;
                    }
                    Err(_) => {
                        let _ = writeln!(self.output, "the seed must be a whole number");
                    }
                },
                (Some("q"), _) => {
                    self.quit = true;
                    self.mode = Mode::Continue;
                    return;
                }
                _ => {
                    let _ = writeln!(self.output, "{HELP}");
                }
            }
        }
    }
}

impl<R: BufRead, W: Write> SamplerObserver for Stepper<'_, R, W> {
    fn on_region(&mut self, region: &Region) {
        self.recording.on_region(region)
    }
    fn on_candidate(&mut self, c: &Candidate) {
        self.recording.on_candidate(c)
    }
    fn on_model_text(&mut self, text: &str) {
        self.recording.on_model_text(text)
    }
    fn on_sampler_settings(&mut self, settings: &crate::sampler::SamplerSettings) {
        self.recording.on_sampler_settings(settings)
    }
    fn on_denoise_step(&mut self, step: &DenoiseStep) {
        self.recording.on_denoise_step(step);
        let stop = match self.mode {
            Mode::Step => true,
            Mode::RunTo(n) => step.index >= n,
            Mode::Continue => false,
        };
        if stop {
            self.mode = Mode::Step;
            self.recording.flush();
            self.pause(step);
        }
    }
}

impl<R: BufRead, W: Write> SettleObserver for Stepper<'_, R, W> {
    fn on_step(&mut self, step: usize, sim_time_secs: f32, states: &[BodyState]) {
        self.recording.on_step(step, sim_time_secs, states)
    }
}

impl<R: BufRead, W: Write> RunObserver for Stepper<'_, R, W> {
    fn on_scene(&mut self, scene: &Scene) {
        self.recording.on_scene(scene)
    }
    fn on_grounded(&mut self, scene: &Scene, command: &str, g: &crate::language::GroundedCommand) {
        self.recording.on_grounded(scene, command, g)
    }
    fn on_clouds(&mut self, clouds: &[ObjectCloud]) {
        self.recording.on_clouds(clouds)
    }
    fn on_observed_scene(&mut self, observed: &Scene) {
        self.recording.on_observed_scene(observed)
    }
    fn on_report(&mut self, scene: &Scene, report: &RunReport) {
        self.recording.on_report(scene, report)
    }
    fn on_error(&mut self, error: &RunError) {
        self.recording.on_error(error)
    }
}

/// Runs the command with pauses; after each run, `s SEED` starts another. Returns every run's
/// result in order.
pub fn run<R: BufRead, W: Write>(
    scene: &Scene,
    command: &str,
    opts: &RunOptions,
    sampler: &mut dyn GoalSampler,
    recording: &mut Recording,
    input: R,
    mut output: W,
) -> Vec<Result<RunReport, RunError>> {
    let _ = writeln!(output, "{HELP}");
    let mut stepper = Stepper {
        recording,
        input,
        output,
        mode: Mode::Step,
        resample: None,
        quit: false,
    };
    let mut results = Vec::new();
    loop {
        let result = pipeline::run_with(scene, command, opts, sampler, &mut stepper);
        match &result {
            Ok(report) => {
                let _ = write!(stepper.output, "{}", pipeline::summary(scene, report));
            }
            Err(e) => {
                let _ = writeln!(stepper.output, "error: {e}");
            }
        }
        stepper.recording.flush();
        results.push(result);
        match stepper.resample.take() {
            Some(seed) if !stepper.quit => {
                let _ = writeln!(stepper.output, "resampling with seed {seed}");
                sampler.set_seed(seed);
                stepper.mode = Mode::Step;
            }
            _ => break,
        }
    }
    results
}
