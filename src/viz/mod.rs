//! All Rerun code: the observer that turns a run into a recording, its entity paths and its
//! default blueprint. Nothing else in the crate depends on rerun.
//!
//! Entity paths (stable; scripts may rely on them):
//!
//! | path | what | timeline |
//! |---|---|---|
//! | `/camera` | `world_from_camera` | static |
//! | `/camera/image` | pinhole; `rgb`, `depth` (metres), `mask` (instance ids) below it | static |
//! | `/world/table` | the table top | static |
//! | `/world/objects/<id>/mesh` | each object's mesh at its scene pose | static |
//! | `/world/objects/<id>/cloud` | its segmented cloud, coloured by role | static |
//! | `/world/region` | outline of the relation's region | static |
//! | `/world/sampler/candidate` (+ `/mesh`) | each candidate pose | `candidate` |
//! | `/world/sampler/candidates` | all candidate positions (green accepted, red rejected) | static |
//! | `/world/sampler/pose` (+ `/mesh`, `/cloud`) | the chosen goal pose, the movable cloud moved there | static |
//! | `/physics/objects/<id>` (+ `/mesh`) | every body during the settle | `sim_time` |
//! | `/physics/plots/{linear_speed_mps,angular_speed_radps,displacement_m}/<id>` | per-body plots | `sim_time` |
//! | `/plots/candidates/margin_m` | predicate margin per candidate | `candidate` |
//! | `/world/denoise/<k>` (+ `/axes`, `/cloud`) | diffusion sample k's pose at every step, the movable cloud moved there | `denoise_step` |
//! | `/world/denoise_path/<k>` | sample k's translation path so far | `denoise_step` |
//! | `/plots/denoise/{margin_m,inside}/<k>` | the relation's margin at sample k's pose, and 1 inside / 0 outside | `denoise_step` |
//! | `/world/ground_truth/goal` (+ `/mesh`) | a goal stored with the instruction (datasets) | static |
//! | `/parse`, `/verdict` | markdown: parse and grounding, what the model reads and how it sampled; the final verdict | static |
//! | `/world/capture/plane` | captured scenes: the table plane's inlier points | static |
//! | `/world/capture/clusters/<k>` | every cluster above the table, green kept / red dropped | static |
//! | `/capture` | markdown: the plane and why each cluster was kept or dropped | static |
//! | `/world/compare/goal` (+ `/mesh`), `/compare` | `eval --compare-model`: the second model's goal and both verdicts | static |
//! | `/density` | top-down density of the candidates (the K diffusion samples) over the table, region outlined | static |
//! | `/triage/...` | the triage recording of `eval --triage` (see [`write_triage`]) | `instance` |

/// The default layouts.
pub mod blueprint;
/// Stepping the sampler from a terminal.
pub mod interactive;
/// The recording as the observer of a run.
mod observer;
/// Failure triage: cases, thumbnails, the report page.
pub mod report;
/// The triage recording of `eval --triage`.
mod triage;

pub use blueprint::{blueprint, triage_blueprint};
pub use triage::{write_triage, INSTANCE_TIMELINE};

use crate::cloud::ObjectCloud;
use crate::geometry::{Mesh, Pose3, Vec3};
use crate::language::GroundedCommand;
use crate::language::Role;
use crate::physics::{BodyState, SettleObserver};
use crate::pipeline::{RunError, RunObserver, RunReport};
use crate::relation::Region;
use crate::sampler::{Candidate, DenoiseStep, SamplerObserver};
use crate::scene::Scene;
/// The Rerun SDK under the names of the `rerun` crate (which is `re_sdk` and these types, plus
/// a Data Platform client this product does not need; see Cargo.toml).
mod rerun {
    pub use re_sdk::*;
    pub use re_sdk_types::archetypes::*;
    pub use re_sdk_types::components::{Color, FillMode};
    pub use re_sdk_types::datatypes::{ChannelDatatype, Quaternion, Rgba32};
    pub use re_sdk_types::{components, datatypes};
}

use rerun::blueprint::{Blueprint, BlueprintActivation};
use rerun::{RecordingStream, Rgba32};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

pub const APPLICATION_ID: &str = "sport-viz";
pub const CANDIDATE_TIMELINE: &str = "candidate";
pub const SIM_TIMELINE: &str = "sim_time";
/// 0 = `x_T` (noise) ... T = the final sample `x_0`.
pub const DENOISE_TIMELINE: &str = "denoise_step";

const MOVABLE_RGB: [u8; 3] = [255, 140, 0];
const REFERENCE_RGB: [u8; 3] = [30, 144, 255];
const IRRELEVANT_RGB: [u8; 3] = [150, 150, 150];
const ACCEPTED_RGB: [u8; 3] = [40, 200, 60];
const REJECTED_RGB: [u8; 3] = [220, 40, 40];
const COMPARE_RGB: [u8; 3] = [150, 60, 220];
const COLLISION_RGB: [u8; 3] = [255, 200, 40];

fn candidate_rgb(accepted: bool) -> [u8; 3] {
    if accepted {
        ACCEPTED_RGB
    } else {
        REJECTED_RGB
    }
}

#[derive(Debug, thiserror::Error)]
pub enum VizError {
    #[error("cannot start the recording: {0}")]
    Start(String),
    #[error("cannot finish the recording {path}: {detail}")]
    Finish { path: String, detail: String },
    /// The viewer went away mid-stream; the file sink still got everything.
    #[error("the viewer stream was cut ({detail}); the recording is saved whole in {}", saved.display())]
    StreamLost { saved: PathBuf, detail: String },
}

/// Where a recording goes.
#[derive(Debug, Clone, Default)]
pub struct Sinks {
    /// Save to this `.rrd` (written to a temporary file and renamed when complete).
    pub save: Option<PathBuf>,
    /// Stream to a running viewer at this gRPC URL (`rerun` listens on [`DEFAULT_VIEWER_URL`]).
    pub connect: Option<String>,
}

/// The viewer's default gRPC address (what `rerun` listens on when started plainly).
pub const DEFAULT_VIEWER_URL: &str = "rerun+http://127.0.0.1:9876/proxy";

/// Whether something accepts TCP connections at a viewer URL's host and port: the gRPC sink
/// itself queues silently when nobody listens, so a run streaming "to the viewer" would show
/// nothing and say nothing.
pub fn viewer_reachable(url: &str) -> Result<bool, VizError> {
    use std::net::ToSocketAddrs;
    let bad = || {
        VizError::Start(format!(
            "'{url}' is not a viewer URL like {DEFAULT_VIEWER_URL}"
        ))
    };
    let rest = url.split_once("://").map_or(url, |(_, r)| r);
    let authority = rest
        .split('/')
        .next()
        .filter(|a| !a.is_empty())
        .ok_or_else(bad)?;
    let addrs = authority.to_socket_addrs().map_err(|_| bad())?;
    let timeout = std::time::Duration::from_millis(500);
    Ok(addrs
        .into_iter()
        .any(|a| std::net::TcpStream::connect_timeout(&a, timeout).is_ok()))
}

/// A Rerun recording of one run. Call [`Recording::finish`] to complete the file.
pub struct Recording {
    rec: RecordingStream,
    tmp_and_final: Option<(PathBuf, PathBuf)>,
    meshes: BTreeMap<u16, Mesh>,
    /// What the settle collides for each object (`physics::collision_mesh`).
    collision_meshes: BTreeMap<u16, Mesh>,
    roles: BTreeMap<u16, Role>,
    /// The movable object's segmented cloud (world frame, at its scene pose).
    movable_cloud: Option<Vec<Vec3>>,
    candidates: Vec<([f32; 3], bool)>,
    start_poses: BTreeMap<u16, Pose3>,
    /// Each diffusion sample's translation path so far.
    denoise_paths: Vec<Vec<[f32; 3]>>,
    /// Per sample: the denoising step since which its predicted x0 has been inside the region.
    x0_inside_since: Vec<Option<usize>>,
    /// Every object's `world_from_object` in the scene as loaded.
    scene_poses: BTreeMap<u16, Pose3>,
    /// Per object, `sampler_from_object`: the sampler's (observed) frame from the true one, so
    /// a candidate pose of the observed frame draws the true mesh where the robot would put it.
    sampler_from_object: BTreeMap<u16, Pose3>,
    /// The Parse document so far (the model's text is appended when a sampler reports it).
    parse_md: String,
    /// The learned sampler's settings, appended to `/parse`.
    sampler_md: String,
    /// The relation's region outline (world frame), for the density image.
    region_outline: Vec<Vec3>,
}

fn rgba(c: [u8; 3]) -> Rgba32 {
    Rgba32::from_rgb(c[0], c[1], c[2])
}

fn transform(p: &Pose3) -> rerun::Transform3D {
    let (t, q) = (p.translation, p.rotation);
    rerun::Transform3D::from_translation_rotation(
        [t.x, t.y, t.z],
        rerun::Quaternion::from_xyzw([q.x, q.y, q.z, q.w]),
    )
}

fn mesh3d(mesh: &Mesh, color: [u8; 3]) -> rerun::Mesh3D {
    rerun::Mesh3D::new(mesh.vertices.iter().map(|v| v.to_array()))
        .with_triangle_indices(
            mesh.triangles
                .iter()
                .map(|t| rerun::datatypes::UVec3D::from(*t)),
        )
        .with_albedo_factor(rgba(color))
}

/// A collision shape: translucent amber over the object's mesh.
fn collision_mesh3d(mesh: &Mesh) -> rerun::Mesh3D {
    mesh3d(mesh, COLLISION_RGB).with_albedo_factor(Rgba32::from_unmultiplied_rgba(
        COLLISION_RGB[0],
        COLLISION_RGB[1],
        COLLISION_RGB[2],
        110,
    ))
}

fn role_rgb(role: Role) -> [u8; 3] {
    match role {
        Role::Movable => MOVABLE_RGB,
        Role::Reference => REFERENCE_RGB,
        Role::Irrelevant => IRRELEVANT_RGB,
    }
}

impl Recording {
    pub fn start(recording_name: &str, sinks: &Sinks) -> Result<Recording, VizError> {
        let start = |e: &dyn std::fmt::Display| VizError::Start(e.to_string());
        let builder =
            rerun::RecordingStreamBuilder::new(APPLICATION_ID).recording_name(recording_name);
        if let Some(dir) = sinks
            .save
            .as_ref()
            .and_then(|p| p.parent())
            .filter(|d| !d.as_os_str().is_empty())
        {
            if !dir.is_dir() {
                return Err(VizError::Start(format!(
                    "cannot save the recording: folder {} does not exist",
                    dir.display()
                )));
            }
        }
        let mut tmp_and_final = None;
        let rec = match (&sinks.save, &sinks.connect) {
            (None, None) => {
                return Err(VizError::Start(
                    "no sink: give a file to save to or a viewer to connect to".into(),
                ))
            }
            (Some(path), None) => {
                let tmp = crate::util::temp_sibling(path);
                tmp_and_final = Some((tmp.clone(), path.clone()));
                builder.save(&tmp).map_err(|e| start(&e))?
            }
            (None, Some(url)) => builder
                .connect_grpc_opts(url.clone())
                .map_err(|e| start(&e))?,
            (Some(path), Some(url)) => {
                let tmp = crate::util::temp_sibling(path);
                tmp_and_final = Some((tmp.clone(), path.clone()));
                let rec = builder.buffered().map_err(|e| start(&e))?;
                let uri = url.parse().map_err(|e| start(&e))?;
                let file = rerun::sink::FileSink::new(&tmp).map_err(|e| start(&e))?;
                rec.set_sinks((file, rerun::sink::GrpcSink::new(uri)));
                rec
            }
        };
        send_layout(blueprint(), &rec)?;
        Ok(Recording {
            rec,
            tmp_and_final,
            meshes: BTreeMap::new(),
            collision_meshes: BTreeMap::new(),
            roles: BTreeMap::new(),
            movable_cloud: None,
            candidates: Vec::new(),
            start_poses: BTreeMap::new(),
            denoise_paths: Vec::new(),
            x0_inside_since: Vec::new(),
            scene_poses: BTreeMap::new(),
            sampler_from_object: BTreeMap::new(),
            parse_md: String::new(),
            sampler_md: String::new(),
            region_outline: Vec::new(),
        })
    }

    /// What the import of a captured frame found: the plane, every cluster and its verdict.
    pub fn log_capture(&mut self, report: &crate::capture::CaptureReport) {
        let _ = self.rec.reset_time();
        self.log_static(
            "/world/capture/plane",
            &rerun::Points3D::new(report.plane_points_world_m.iter().map(|p| p.to_array()))
                .with_colors([rgba([120, 120, 120])])
                .with_radii([0.001]),
        );
        let mut md = format!(
            "# Captured frame\n\nTable plane from {} of {} valid pixels; {} flying pixels removed at depth edges; seen table surface (the workspace) {:.2} m².\n\n| cluster | points | centroid (m) | verdict |\n|---|---|---|---|\n",
            report.plane_inliers, report.valid_pixels, report.flying_pixels_removed, report.workspace_area_m2
        );
        for (k, c) in report.clusters.iter().enumerate() {
            self.log_static(
                &format!("/world/capture/clusters/{k}"),
                &rerun::Points3D::new(c.points_world_m.iter().map(|p| p.to_array()))
                    .with_colors([rgba(if c.fixed {
                        [150, 110, 60]
                    } else {
                        candidate_rgb(c.kept)
                    })])
                    .with_radii([0.0015]),
            );
            let p = c.centroid_world_m;
            md.push_str(&format!(
                "| {k} | {} | ({:.3}, {:.3}, {:.3}) | {} {} |\n",
                c.points,
                p.x,
                p.y,
                p.z,
                match (c.kept, c.fixed) {
                    (true, false) => "kept:",
                    (true, true) => "static obstacle:",
                    (false, _) => "dropped:",
                },
                c.reason
            ));
        }
        self.log_static("/capture", &rerun::TextDocument::from_markdown(md));
    }

    /// A second model's run of the same instance, beside this recording's own: its goal as
    /// `/world/compare/goal` (purple) and both verdicts in the Compare document. `(model,
    /// outcome, report)` for model A (the run recorded here) and model B.
    pub fn log_comparison(
        &mut self,
        scene: &Scene,
        a: (&str, &str, Option<&RunReport>),
        b: (&str, &str, Option<&RunReport>),
    ) {
        let _ = self.rec.reset_time();
        if let Some(rep) = b.2 {
            if let Some(o) = scene.object(rep.grounded.movable_id) {
                self.log_static("/world/compare/goal", &transform(&rep.goal_pose));
                self.log_static("/world/compare/goal/mesh", &mesh3d(&o.mesh, COMPARE_RGB));
            }
        }
        let row = |(model, outcome, rep): (&str, &str, Option<&RunReport>)| {
            let (margin, realism) = rep
                .map(|r| {
                    (
                        format!("{:+.1} mm", r.verdict.margin_m * 1e3),
                        if r.realism.realistic {
                            "realistic".to_string()
                        } else {
                            r.realism.failures().join("; ")
                        },
                    )
                })
                .unwrap_or_else(|| ("—".into(), "—".into()));
            format!("| `{model}` | {outcome} | {margin} | {realism} |\n")
        };
        let md = format!(
            "# Two models on this instance\n\nA's run is the recording (goal in orange, `/world/sampler/pose`); B's goal is in purple (`/world/compare/goal`).\n\n| model | outcome | margin | realism |\n|---|---|---|---|\n{}{}",
            row(a),
            row(b)
        );
        self.log_static("/compare", &rerun::TextDocument::from_markdown(md));
    }

    /// Sends what is buffered (the interactive mode calls this at every pause).
    pub fn flush(&self) {
        let _ = self.rec.flush_blocking();
    }

    /// Flushes and closes the stream; a saved file is renamed into place only now, so a crash
    /// midway never leaves a truncated `.rrd` under the requested name.
    pub fn finish(self) -> Result<Option<PathBuf>, VizError> {
        let Recording {
            rec, tmp_and_final, ..
        } = self;
        let fail = |path: &Path, detail: String| VizError::Finish {
            path: path.display().to_string(),
            detail,
        };
        let flushed = rec.flush_blocking();
        // The footer is written when the file sink drops: the stream must be gone first.
        drop(rec);
        match (tmp_and_final, flushed) {
            (None, Ok(())) => Ok(None),
            (None, Err(e)) => Err(fail(
                Path::new("(viewer stream)"),
                format!("{e}; is a viewer running? start one with `rerun` (pip install rerun-sdk==0.36.3)"),
            )),
            (Some((tmp, path)), flushed) => {
                // A viewer gone mid-stream (`--connect` with `--save`) fails the flush of the
                // gRPC sink only: the file sink has every message, so the file is kept.
                move_into_place(&tmp, &path)?;
                match flushed {
                    Ok(()) => Ok(Some(path)),
                    Err(e) => Err(VizError::StreamLost {
                        saved: path,
                        detail: e.to_string(),
                    }),
                }
            }
        }
    }

    /// Removes the temporary file of a recording that is abandoned.
    pub fn abandon(self) {
        let tmp = self.tmp_and_final.as_ref().map(|(t, _)| t.clone());
        drop(self.rec);
        if let Some(t) = tmp {
            let _ = std::fs::remove_file(t);
        }
    }

    // Logging errors are not fatal for a debugger (rerun itself only warns); they are
    // reported once through rerun's own log, so every call site stays readable.
    fn log_static(&self, path: &str, what: &impl rerun::AsComponents) {
        let _ = self.rec.log_static(path, what);
    }
    fn log(&self, path: &str, what: &impl rerun::AsComponents) {
        let _ = self.rec.log(path, what);
    }
}

impl Recording {
    /// Marks, on `denoise_step`, the step from which each sample's predicted x0 stayed inside
    /// the region (once, when the candidates follow the last step).
    fn mark_x0_entries(&mut self) {
        let since = std::mem::take(&mut self.x0_inside_since);
        for (k, s) in since.iter().enumerate() {
            let Some(index) = s else { continue };
            self.rec.set_time_sequence(DENOISE_TIMELINE, *index as i64);
            self.log(
                &format!("/plots/denoise/x0_enters/{k}"),
                &rerun::Scalars::single(1.0),
            );
            self.log(
                "/denoise/log",
                &rerun::TextLog::new(format!(
                    "sample {k}: the predicted x0 enters the region at step {index} and stays"
                )),
            );
        }
        if !since.is_empty() {
            let _ = self.rec.reset_time();
        }
    }
}

impl Recording {
    /// Before the first denoising step: the movable cloud in its own frame, static under each of
    /// `samples` moving transforms, and a pale ghost of it for the predicted clean pose x0.
    fn start_denoise_samples(&mut self, samples: usize) {
        self.denoise_paths = vec![Vec::new(); samples];
        self.x0_inside_since = vec![None; samples];
        if let Some((pts, id)) = self.movable_cloud.as_ref().zip(
            self.roles
                .iter()
                .find(|(_, r)| **r == Role::Movable)
                .map(|(id, _)| *id),
        ) {
            if let Some(object_from_world) = self.scene_poses.get(&id).map(|p| p.inverse()) {
                let local: Vec<[f32; 3]> = pts
                    .iter()
                    .map(|p| object_from_world.transform_point(*p).to_array())
                    .collect();
                for k in 0..samples {
                    self.log_static(
                        &format!("/world/denoise/{k}/cloud"),
                        &rerun::Points3D::new(local.iter().copied())
                            .with_colors([rgba(MOVABLE_RGB)])
                            .with_radii([0.0015]),
                    );
                    self.log_static(
                        &format!("/world/denoise/{k}/axes"),
                        &rerun::TransformAxes3D::new(0.05),
                    );
                    // The predicted clean pose x0: a pale ghost of the same cloud.
                    self.log_static(
                        &format!("/world/denoise_x0/{k}/cloud"),
                        &rerun::Points3D::new(local.iter().copied())
                            .with_colors([rerun::Color::from_unmultiplied_rgba(255, 255, 255, 110)])
                            .with_radii([0.0012]),
                    );
                }
            }
        }
    }

    /// Sample `k` at one denoising step: its pose, path, predicted x0 and the plots.
    fn log_denoise_sample(&mut self, step: &DenoiseStep, k: usize, pose: &Pose3) {
        self.log(&format!("/world/denoise/{k}"), &transform(pose));
        let t = pose.translation;
        if let Some(path) = self.denoise_paths.get_mut(k) {
            path.push([t.x, t.y, t.z]);
            let strip = rerun::LineStrips3D::new([path.clone()])
                .with_colors([rgba([255, 0, 255])])
                .with_radii([0.001]);
            self.log(&format!("/world/denoise_path/{k}"), &strip);
        }
        if let Some(Some(x0)) = step.predicted_x0.get(k) {
            self.log(&format!("/world/denoise_x0/{k}"), &transform(x0));
        }
        if let Some(Some(v)) = step.predicted_x0_verdicts.get(k) {
            self.log(
                &format!("/plots/denoise/x0_margin_m/{k}"),
                &rerun::Scalars::single(v.margin_m as f64),
            );
            if let Some(since) = self.x0_inside_since.get_mut(k) {
                *since = if v.holds {
                    since.or(Some(step.index))
                } else {
                    None
                };
            }
        }
        if let Some((cost_m, push_m)) = step.guidance.get(k) {
            self.log(
                &format!("/plots/denoise/guidance_cost_m/{k}"),
                &rerun::Scalars::single(*cost_m as f64),
            );
            self.log(
                &format!("/plots/denoise/guidance_push_m/{k}"),
                &rerun::Scalars::single(*push_m as f64),
            );
        }
        if let Some(Some(v)) = step.verdicts.get(k) {
            self.log(
                &format!("/plots/denoise/margin_m/{k}"),
                &rerun::Scalars::single(v.margin_m as f64),
            );
            self.log(
                &format!("/plots/denoise/inside/{k}"),
                &rerun::Scalars::single(if v.holds { 1.0 } else { 0.0 }),
            );
        }
    }
}

/// Sends `layout` as the recording's active and default blueprint.
fn send_layout(layout: Blueprint, rec: &RecordingStream) -> Result<(), VizError> {
    layout
        .send(
            rec,
            BlueprintActivation {
                make_active: true,
                make_default: true,
            },
        )
        .map_err(|e| VizError::Start(e.to_string()))
}

/// Renames a complete recording's temporary file to its name (removing it on failure).
fn move_into_place(tmp: &Path, path: &Path) -> Result<(), VizError> {
    std::fs::rename(tmp, path).map_err(|e| {
        let _ = std::fs::remove_file(tmp);
        VizError::Finish {
            path: path.display().to_string(),
            detail: e.to_string(),
        }
    })
}
