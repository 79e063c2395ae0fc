//! `sport-viz scene new|info|import`: make a simulated scene, list one, or import a captured
//! RGB-D frame.

use anyhow::{bail, Result};
use clap::Subcommand;
use sport_viz::{scene, sim};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Subcommand)]
pub enum SceneCommand {
    /// Generate a random simulated tabletop scene.
    New {
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Number of objects (1-8).
        #[arg(long, default_value_t = 4)]
        objects: usize,
        #[arg(long, default_value_t = 320)]
        width: u32,
        #[arg(long, default_value_t = 240)]
        height: u32,
        /// Output file.
        #[arg(short, long)]
        out: PathBuf,
    },
    /// List a scene's objects and instructions.
    Info { scene: PathBuf },
    /// Import a captured RGB-D frame: undistort, find the table and the objects, write a scene.
    /// Depth must be registered to the colour camera (same size and intrinsics).
    Import {
        /// Colour image (PNG or JPEG).
        #[arg(long)]
        color: PathBuf,
        /// Depth image: 16-bit PNG (units of --depth-scale metres) or a float .npy in metres.
        #[arg(long)]
        depth: PathBuf,
        /// Intrinsics: JSON (fx, fy, cx, cy, width, height, distortion_model, distortion) or a
        /// ROS camera_info YAML (plumb_bob / rational_polynomial).
        #[arg(long)]
        intrinsics: PathBuf,
        /// Metres per depth unit of a 16-bit depth PNG.
        #[arg(long, default_value_t = 0.001)]
        depth_scale: f32,
        /// Instance masks from an external segmenter (single-channel PNG of ids, 0 = none):
        /// objects are these instead of the geometric clusters.
        #[arg(long)]
        mask: Option<PathBuf>,
        /// Labels of the mask's ids (JSON object, e.g. {"1": "mug", "2": "plate"}).
        #[arg(long, requires = "mask")]
        labels: Option<PathBuf>,
        /// Output scene file (.mcap).
        #[arg(short, long)]
        out: PathBuf,
    },
}

impl SceneCommand {
    pub fn run(self) -> Result<ExitCode> {
        match self {
            SceneCommand::New {
                seed,
                objects,
                width,
                height,
                out,
            } => {
                let cfg = sim::SceneConfig::default()
                    .seed(seed)
                    .object_count(objects)
                    .image_size(width, height);
                let s = sim::generate(&cfg)?;
                scene::write_scene(&s, &out)?;
                println!(
                    "wrote {} ({} objects, {} instructions)",
                    out.display(),
                    s.objects.len(),
                    s.instructions.len()
                );
                print_info(&s);
                Ok(ExitCode::SUCCESS)
            }
            SceneCommand::Import {
                color,
                depth,
                intrinsics,
                depth_scale,
                mask,
                labels,
                out,
            } => {
                if !(depth_scale.is_finite() && depth_scale > 0.0) {
                    bail!("--depth-scale must be a positive number of metres per unit");
                }
                let name = out
                    .file_stem()
                    .map(|s| s.to_string_lossy().into_owned())
                    .unwrap_or_else(|| "captured".into());
                let (s, report) = sport_viz::capture::import_with_masks(
                    &color,
                    &depth,
                    &intrinsics,
                    depth_scale,
                    mask.as_deref().map(|m| (m, labels.as_deref())),
                    &name,
                )?;
                scene::write_scene(&s, &out)?;
                println!(
                    "wrote {}: table plane from {} of {} valid pixels, {} object(s)",
                    out.display(),
                    report.plane_inliers,
                    report.valid_pixels,
                    s.objects.len()
                );
                for c in &report.clusters {
                    let p = c.centroid_world_m;
                    println!(
                        "  cluster at ({:.3}, {:.3}, {:.3}) m, {} points: {} {}",
                        p.x,
                        p.y,
                        p.z,
                        c.points,
                        if c.kept { "kept," } else { "dropped:" },
                        c.reason
                    );
                }
                print_info(&s);
                Ok(ExitCode::SUCCESS)
            }
            SceneCommand::Info { scene: path } => {
                print_info(&scene::read_scene(&path)?);
                Ok(ExitCode::SUCCESS)
            }
        }
    }
}

fn print_info(s: &scene::Scene) {
    println!("scene '{}': {} objects", s.name, s.objects.len());
    for o in &s.objects {
        let t = o.world_from_object.translation;
        let size = o.size_m();
        println!(
            "  {:>2}  {:<16} {:<8} at ({:+.3}, {:+.3}, {:+.3}) m, size {:.3} x {:.3} x {:.3} m",
            o.id,
            format!("{} {}", o.color_name, o.label),
            o.category,
            t.x,
            t.y,
            t.z,
            size.x,
            size.y,
            size.z
        );
    }
    for (k, ins) in s.instructions.iter().enumerate() {
        println!("  instruction {k}: \"{}\"", ins.text);
    }
}
