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

/// Stepping the sampler from a terminal.
pub mod interactive;
/// Failure triage: cases, thumbnails, the report page.
pub mod report;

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

use rerun::blueprint::{
    Blueprint, BlueprintActivation, Horizontal, Spatial2DView, Spatial3DView, Tabs,
    TextDocumentView, TimeSeriesView, Vertical,
};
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

/// The default layout: the scene as loaded (clouds, region, candidates, goal pose) and the
/// rapier settle replay side by side in 3D above the settle plots; on the right the camera
/// images, the verdict and parse documents and the per-candidate plot.
pub fn blueprint() -> Blueprint {
    Blueprint::new(Horizontal::new([
        Vertical::new([
            Horizontal::new([
                Spatial3DView::new("Scene and goal")
                    .with_origin("/")
                    .with_contents(["/world/**", "/camera", "/camera/image", "/camera/image/rgb"])
                    .into(),
                Spatial3DView::new("Settle replay")
                    .with_origin("/")
                    .with_contents(["/world/table", "/world/region", "/physics/objects/**"])
                    .into(),
            ])
            .into(),
            // Each timeline's plots in one tab set, the denoising plots first: a plot view whose
            // data is on another timeline than the selected one shows an error marker, so only
            // the tab the user picks is drawn.
            Tabs::new([
                TimeSeriesView::new("Denoising")
                    .with_origin("/plots/denoise")
                    .into(),
                TimeSeriesView::new("Settle")
                    .with_origin("/physics/plots")
                    .into(),
                TimeSeriesView::new("Candidates")
                    .with_origin("/plots/candidates")
                    .into(),
            ])
            .into(),
        ])
        .with_row_shares([0.65, 0.35])
        .into(),
        Vertical::new([
            Tabs::new([
                Spatial2DView::new("Camera")
                    .with_origin("/camera/image")
                    .with_contents(["/camera/image/rgb"])
                    .into(),
                Spatial2DView::new("Mask")
                    .with_origin("/camera/image")
                    .with_contents(["/camera/image/mask"])
                    .into(),
                Spatial2DView::new("Depth")
                    .with_origin("/camera/image")
                    .with_contents(["/camera/image/depth"])
                    .into(),
                Spatial2DView::new("Sample density")
                    .with_origin("/density")
                    .into(),
            ])
            .into(),
            Tabs::new([
                TextDocumentView::new("Verdict")
                    .with_origin("/verdict")
                    .into(),
                TextDocumentView::new("Parse").with_origin("/parse").into(),
                TextDocumentView::new("Capture")
                    .with_origin("/capture")
                    .into(),
                TextDocumentView::new("Compare")
                    .with_origin("/compare")
                    .into(),
            ])
            .into(),
        ])
        .into(),
    ]))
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

impl RunObserver for Recording {
    fn on_scene(&mut self, scene: &Scene) {
        self.sampler_from_object.clear();
        self.scene_poses = scene
            .objects
            .iter()
            .map(|o| (o.id, o.world_from_object))
            .collect();
        let cam = &scene.camera;
        let k = &cam.intrinsics;
        self.log_static("/camera", &transform(&cam.world_from_camera));
        self.log_static(
            "/camera/image",
            &rerun::Pinhole::from_focal_length_and_resolution(
                [k.fx, k.fy],
                [k.width as f32, k.height as f32],
            )
            .with_principal_point([k.cx, k.cy]),
        );
        let classes: Vec<(u16, String, Rgba32)> = scene
            .objects
            .iter()
            .map(|o| (o.id, o.display_name(), rgba(o.color_rgb)))
            .collect();
        self.log_static(
            "/",
            &rerun::AnnotationContext::new(
                classes.iter().map(|(id, name, c)| (*id, name.as_str(), *c)),
            ),
        );
        if let Some(img) = &scene.images {
            let size = [img.width, img.height];
            self.log_static(
                "/camera/image/rgb",
                &rerun::Image::from_rgb24(img.color_rgb.clone(), size),
            );
            let depth: Vec<u8> = img.depth_m.iter().flat_map(|d| d.to_le_bytes()).collect();
            self.log_static(
                "/camera/image/depth",
                &rerun::DepthImage::from_data_type_and_bytes(
                    depth,
                    size,
                    rerun::ChannelDatatype::F32,
                )
                .with_meter(1.0),
            );
            if let Some(mask) = &img.instance_mask {
                let bytes: Vec<u8> = mask.iter().flat_map(|d| d.to_le_bytes()).collect();
                self.log_static(
                    "/camera/image/mask",
                    &rerun::SegmentationImage::new(
                        bytes,
                        rerun::components::ImageFormat::segmentation(
                            size,
                            rerun::ChannelDatatype::U16,
                        ),
                    )
                    .with_opacity(1.0),
                );
            }
        }
        let [sx, sy] = scene.table.size_m;
        let t = crate::scene::TABLE_THICKNESS_M;
        self.log_static(
            "/world/table",
            &rerun::Boxes3D::from_centers_and_half_sizes(
                [[0.0, 0.0, -t / 2.0]],
                [[sx / 2.0, sy / 2.0, t / 2.0]],
            )
            .with_colors([rgba(scene.table.color_rgb)])
            .with_fill_mode(rerun::FillMode::Solid),
        );
        for o in &scene.objects {
            let path = format!("/world/objects/{}/mesh", o.id);
            self.log_static(&path, &transform(&o.world_from_object));
            self.log_static(&path, &mesh3d(&o.mesh, o.color_rgb));
            self.meshes.insert(o.id, o.mesh.clone());
            // The judge's idea of the object: its own entity, to toggle against the mesh.
            if let Ok(collision) = crate::physics::collision_mesh(o.id, &o.shape) {
                let path = format!("/world/objects/{}/collision", o.id);
                self.log_static(&path, &transform(&o.world_from_object));
                self.log_static(&path, &collision_mesh3d(&collision));
                self.collision_meshes.insert(o.id, collision);
            }
        }
    }

    fn on_grounded(&mut self, scene: &Scene, command: &str, g: &GroundedCommand) {
        let name = |id: u16| {
            scene
                .object(id)
                .map(|o| o.display_name())
                .unwrap_or_default()
        };
        let mut md = format!(
            "# Parse\n\n**command:** {command}\n\n| part | phrase | grounded to |\n|---|---|---|\n| movable | {} | {} |\n",
            g.parsed.movable,
            name(g.movable_id)
        );
        for (phrase, id) in g.parsed.references.iter().zip(&g.reference_ids) {
            md.push_str(&format!("| reference | {phrase} | {} |\n", name(*id)));
        }
        md.push_str(&format!(
            "\n**relation:** `{}` ({})\n\n**confidence:** {:.2} (the reading's score less the best rival meaning's; below {:.2} or with a rival within {:.2} the run stops and asks)\n\n## Readings considered\n\n{}\n\n## Scene objects\n\n",
            g.parsed.relation.as_str(),
            g.parsed.relation.phrase(),
            g.confidence,
            crate::language::CONFIDENT_SCORE,
            crate::language::COMPETITOR_GAP,
            g.readings
                .iter()
                .map(|r| format!("- {r}"))
                .collect::<Vec<_>>()
                .join("\n")
        ));
        for o in &scene.objects {
            self.roles.insert(o.id, Role::of(o.id, g));
            md.push_str(&format!(
                "- {} — {}\n",
                o.display_name(),
                Role::of(o.id, g).as_str()
            ));
        }
        self.log_static("/parse", &rerun::TextDocument::from_markdown(md.clone()));
        self.parse_md = md;
        // A goal stored with this instruction (a dataset's ground truth), for comparison.
        let known_goal = scene
            .instructions
            .iter()
            .find(|i| i.text == command)
            .and_then(|i| i.goal.as_ref());
        if let (Some(goal), Some(o)) = (
            known_goal.and_then(|g| crate::geometry::pose_from_xyzw(g).ok()),
            scene.object(g.movable_id),
        ) {
            self.log_static("/world/ground_truth/goal", &transform(&goal));
            self.log_static(
                "/world/ground_truth/goal/mesh",
                &mesh3d(&o.mesh, [160, 32, 240]),
            );
        }
    }

    fn on_observed_scene(&mut self, observed: &Scene) {
        // What the sampler believed each object to be: the hull of its cloud, translucent over
        // the true mesh, so a collision behind a neighbour's unseen back is visible at once.
        for o in &observed.objects {
            if let Some(true_pose) = self.scene_poses.get(&o.id).copied() {
                self.sampler_from_object
                    .insert(o.id, o.world_from_object.inverse() * true_pose);
                // Denoising poses are of the observed frame: the cloud rides in that frame.
                self.scene_poses.insert(o.id, o.world_from_object);
            }
            let path = format!("/world/objects/{}/observed", o.id);
            self.log_static(&path, &transform(&o.world_from_object));
            let [r, g, b] = o.color_rgb;
            self.log_static(
                &path,
                &mesh3d(&o.mesh, [r, g, b])
                    .with_albedo_factor(Rgba32::from_unmultiplied_rgba(r, g, b, 90)),
            );
        }
    }

    fn on_clouds(&mut self, clouds: &[ObjectCloud]) {
        for ObjectCloud {
            id,
            role,
            points: pts,
        } in clouds
        {
            self.log_static(
                &format!("/world/objects/{id}/cloud"),
                &rerun::Points3D::new(pts.iter().map(|p| p.to_array()))
                    .with_colors([rgba(role_rgb(*role))])
                    .with_radii([0.002]),
            );
            if *role == Role::Movable {
                self.movable_cloud = Some(pts.clone());
            }
        }
    }

    fn on_report(&mut self, scene: &Scene, report: &RunReport) {
        let _ = self.rec.reset_time();
        let movable_id = report.grounded.movable_id;
        // Where the samples went: the model's mode against its spread.
        if self.candidates.len() >= 2 {
            let img = crate::viz::report::density_image(
                scene,
                movable_id,
                &self.region_outline,
                &self.candidates,
                360,
                0.02,
            );
            let flat: Vec<u8> = img.pixels.iter().flatten().copied().collect();
            self.log_static(
                "/density",
                &rerun::Image::from_rgb24(flat, [img.width as u32, img.height as u32]),
            );
        }
        let goal = report.goal_pose;
        self.log_static("/world/sampler/pose", &transform(&goal));
        if let Some(o) = scene.object(movable_id) {
            self.log_static("/world/sampler/pose/mesh", &mesh3d(&o.mesh, MOVABLE_RGB));
            if let Some(pts) = &self.movable_cloud {
                // Cloud points are in the world at the object's scene pose; carry them to the goal.
                let object_from_world = o.world_from_object.inverse();
                let moved = pts
                    .iter()
                    .map(|p| object_from_world.transform_point(*p).to_array());
                self.log_static(
                    "/world/sampler/pose/cloud",
                    &rerun::Points3D::new(moved)
                        .with_colors([rgba(MOVABLE_RGB)])
                        .with_radii([0.002]),
                );
            }
        }
        self.log_static(
            "/world/sampler/candidates",
            &rerun::Points3D::new(self.candidates.iter().map(|c| c.0))
                .with_colors(self.candidates.iter().map(|c| rgba(candidate_rgb(c.1))))
                .with_radii([0.004]),
        );
        let yes = |b: bool| if b { "✅ yes" } else { "❌ no" };
        let mut md = format!(
            "# Verdict\n\n| | |\n|---|---|\n| pose accuracy | {} |\n| physical realism | {} |\n| **overall success** | **{}** |\n\n## Relation `{}`\n\nmargin at the goal pose: {:+.1} mm; after settling: {:+.1} mm\n\n| constraint | slack (mm) |\n|---|---|\n",
            yes(report.pose_accurate()),
            yes(report.realism.realistic),
            yes(report.success()),
            report.verdict.relation.as_str(),
            report.verdict.margin_m * 1e3,
            report.settled_verdict.margin_m * 1e3,
        );
        for c in &report.verdict.constraints {
            md.push_str(&format!("| {} | {:+.1} |\n", c.name, c.slack_m * 1e3));
        }
        let r = &report.realism;
        md.push_str(&format!(
            "\n## Physics\n\n| check | value |\n|---|---|\n| initial penetration | {:.1} mm |\n| at rest | {} after {:.2} s ({} steps) |\n| movable drift | {:.1} mm, {:.1}° |\n| largest other displacement | {:.1} mm |\n",
            r.initial_penetration_m * 1e3,
            yes(r.settle.at_rest),
            r.settle.duration_secs,
            r.settle.steps,
            r.movable_drift_m * 1e3,
            r.movable_turn_rad.to_degrees(),
            r.max_other_displacement_m * 1e3,
        ));
        for f in r.failures() {
            md.push_str(&format!("\n- {f}"));
        }
        md.push_str(&format!(
            "\n\n{} candidate(s) tried by the sampler.\n",
            report.candidates_tried
        ));
        self.log_static("/verdict", &rerun::TextDocument::from_markdown(md));
    }

    fn on_error(&mut self, error: &RunError) {
        let _ = self.rec.reset_time();
        if let RunError::Language(crate::language::LanguageError::Uncertain { command, readings }) =
            error
        {
            self.log_static(
                "/parse",
                &rerun::TextDocument::from_markdown(format!(
                    "# Parse: uncertain\n\n**command:** {command}\n\nThe command can be read more than one way, and no reading is clearly best, so nothing was placed. Readings:\n\n{readings}\n\nSay which (e.g. \"to the left of\" instead of \"next to\").\n"
                )),
            );
        }
        self.log_static(
            "/verdict",
            &rerun::TextDocument::from_markdown(format!("# Run failed\n\n{error}\n")),
        );
    }
}

impl SamplerObserver for Recording {
    fn on_region(&mut self, region: &Region) {
        self.region_outline = region.outline();
        self.log_static(
            "/world/region",
            &rerun::LineStrips3D::new([region
                .outline()
                .iter()
                .map(|p| p.to_array())
                .collect::<Vec<_>>()])
            .with_colors([rgba([255, 215, 0])])
            .with_radii([0.002]),
        );
    }

    fn on_sampler_settings(&mut self, s: &crate::sampler::SamplerSettings) {
        let steps = if s.steps == s.trained_steps {
            format!("{} steps of DDPM (the paper's Algorithm 1)", s.steps)
        } else {
            format!(
                "{} {} steps (the model was trained with {})",
                s.steps, s.solver, s.trained_steps
            )
        };
        self.sampler_md = format!(
            "\n## How it sampled\n\n- model: `{}` (training step {})\n- {steps}\n- physics guidance {}\n- {} sample(s), selection `{}`\n- text: `{}`, seed {}\n",
            s.model_dir, s.train_step, s.guidance, s.samples, s.select, s.text, s.seed
        );
    }

    fn on_model_text(&mut self, text: &str) {
        let md = format!(
            "{}\n## What the model reads\n\n{text}\n{}",
            self.parse_md, self.sampler_md
        );
        self.log_static("/parse", &rerun::TextDocument::from_markdown(md));
    }

    fn on_denoise_step(&mut self, step: &DenoiseStep) {
        let _ = self.rec.reset_time();
        if step.index == 0 {
            self.denoise_paths = vec![Vec::new(); step.world_from_object.len()];
            self.x0_inside_since = vec![None; step.world_from_object.len()];
            // The movable cloud in its own frame, static under each sample's moving transform.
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
                    for k in 0..step.world_from_object.len() {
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
                                .with_colors([rerun::Color::from_unmultiplied_rgba(
                                    255, 255, 255, 110,
                                )])
                                .with_radii([0.0012]),
                        );
                    }
                }
            }
        }
        self.rec
            .set_time_sequence(DENOISE_TIMELINE, step.index as i64);
        for (k, pose) in step.world_from_object.iter().enumerate() {
            let Some(pose) = pose else { continue };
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

    fn on_candidate(&mut self, c: &Candidate) {
        self.mark_x0_entries();
        self.rec
            .set_time_sequence(CANDIDATE_TIMELINE, c.index as i64);
        let movable = self
            .roles
            .iter()
            .find(|(_, r)| **r == Role::Movable)
            .map(|(id, _)| *id);
        let offset = movable
            .and_then(|id| self.sampler_from_object.get(&id))
            .copied()
            .unwrap_or(Pose3::IDENTITY);
        // Where the real object would go (the sampler's pose is of its observed frame).
        let drawn = c.world_from_object * offset;
        let t = drawn.translation;
        self.candidates.push(([t.x, t.y, t.z], c.accepted));
        self.log("/world/sampler/candidate", &transform(&drawn));
        if let Some(mesh) = movable.and_then(|id| self.meshes.get(&id)) {
            self.log(
                "/world/sampler/candidate/mesh",
                &mesh3d(mesh, candidate_rgb(c.accepted)),
            );
        }
        self.log(
            "/plots/candidates/margin_m",
            &rerun::Scalars::single(c.verdict.margin_m as f64),
        );
        self.log(
            "/plots/candidates/penetration_m",
            &rerun::Scalars::single(c.penetration_m as f64),
        );
        if let Some(score) = c.score {
            self.log(
                "/plots/candidates/score",
                &rerun::Scalars::single(score as f64),
            );
        }
    }
}

impl SettleObserver for Recording {
    fn on_step(&mut self, step: usize, sim_time_secs: f32, states: &[BodyState]) {
        let _ = self.rec.reset_time();
        if step == 0 {
            self.start_poses.clear();
            for s in states {
                self.start_poses.insert(s.id, s.pose);
                let color = self
                    .roles
                    .get(&s.id)
                    .copied()
                    .map(role_rgb)
                    .unwrap_or(IRRELEVANT_RGB);
                if let Some(mesh) = self.meshes.get(&s.id) {
                    self.log_static(
                        &format!("/physics/objects/{}/mesh", s.id),
                        &mesh3d(mesh, color),
                    );
                }
                if let Some(mesh) = self.collision_meshes.get(&s.id) {
                    self.log_static(
                        &format!("/physics/objects/{}/collision", s.id),
                        &collision_mesh3d(mesh),
                    );
                }
            }
        }
        self.rec
            .set_duration_secs(SIM_TIMELINE, sim_time_secs as f64);
        for s in states {
            self.log(&format!("/physics/objects/{}", s.id), &transform(&s.pose));
            self.log(
                &format!("/physics/plots/linear_speed_mps/{}", s.id),
                &rerun::Scalars::single(s.linvel_mps.length() as f64),
            );
            self.log(
                &format!("/physics/plots/angular_speed_radps/{}", s.id),
                &rerun::Scalars::single(s.angvel_radps.length() as f64),
            );
            let moved = self
                .start_poses
                .get(&s.id)
                .map(|p0| (s.pose.translation - p0.translation).length())
                .unwrap_or(0.0);
            self.log(
                &format!("/physics/plots/displacement_m/{}", s.id),
                &rerun::Scalars::single(moved as f64),
            );
        }
    }
}

// ---- The triage recording: every failure of an evaluation on one `instance` timeline. ----

/// The triage recording's timeline: one tick per case, at its instance index.
pub const INSTANCE_TIMELINE: &str = "instance";

/// The triage recording's layout: the case in 3D (scene, region, sampled goal, ground-truth
/// ghost, failure label) beside its description and the plots over `instance`.
pub fn triage_blueprint() -> Blueprint {
    Blueprint::new(Horizontal::new([
        Spatial3DView::new("Case")
            .with_origin("/triage/world")
            .into(),
        Vertical::new([
            TextDocumentView::new("Case")
                .with_origin("/triage/case")
                .into(),
            TimeSeriesView::new("Success rate so far, per relation")
                .with_origin("/triage/plots/success_rate")
                .into(),
            TimeSeriesView::new("Cases so far, per kind")
                .with_origin("/triage/plots/cases")
                .into(),
        ])
        .into(),
    ]))
}

/// One recording of all `cases` (in instance order), one tick of [`INSTANCE_TIMELINE`] each:
/// scrubbing walks through them. `results` are every instance's (index, relation, success), for
/// the running success rate per relation. Written to a temporary file, renamed when complete.
pub fn write_triage(
    path: &Path,
    title: &str,
    cases: &[crate::viz::report::Case],
    results: &[(u64, &str, bool)],
) -> Result<PathBuf, VizError> {
    let start = |e: &dyn std::fmt::Display| VizError::Start(e.to_string());
    let tmp = crate::util::temp_sibling(path);
    let rec = rerun::RecordingStreamBuilder::new(APPLICATION_ID)
        .recording_name(title)
        .save(&tmp)
        .map_err(|e| start(&e))?;
    send_layout(triage_blueprint(), &rec)?;
    let world_mesh = |mesh: &Mesh, pose: &Pose3, rgb: [u8; 3], alpha: u8| {
        rerun::Mesh3D::new(mesh.vertices.iter().map(|v| (*pose * *v).to_array()))
            .with_triangle_indices(
                mesh.triangles
                    .iter()
                    .map(|t| rerun::datatypes::UVec3D::from(*t)),
            )
            .with_albedo_factor(Rgba32::from_unmultiplied_rgba(
                rgb[0], rgb[1], rgb[2], alpha,
            ))
    };
    let mut kinds_so_far: BTreeMap<&str, u64> = BTreeMap::new();
    for case in cases {
        rec.set_time_sequence(INSTANCE_TIMELINE, case.index as i64);
        let _ = rec.log("/triage/world", &rerun::Clear::recursive());
        let [tx, ty] = case.scene.table.size_m.map(|s| s / 2.0);
        let _ = rec.log(
            "/triage/world/table",
            &rerun::Boxes3D::from_centers_and_half_sizes([[0.0, 0.0, -0.01]], [[tx, ty, 0.01]])
                .with_colors([rgba([200, 195, 185])]),
        );
        for o in &case.scene.objects {
            let _ = rec.log(
                format!("/triage/world/objects/{}", o.id),
                &world_mesh(&o.mesh, &o.world_from_object, o.color_rgb, 255),
            );
        }
        if case.region.len() >= 2 {
            let _ = rec.log(
                "/triage/world/region",
                &rerun::LineStrips3D::new([case
                    .region
                    .iter()
                    .map(|p| p.to_array())
                    .collect::<Vec<_>>()])
                .with_colors([rgba(crate::viz::report::REGION_RGB)])
                .with_radii([0.002]),
            );
        }
        let movable = case.scene.object(case.movable_id);
        if let (Some(m), Some(g)) = (movable, &case.truth_goal) {
            let _ = rec.log(
                "/triage/world/truth_goal",
                &world_mesh(&m.mesh, g, crate::viz::report::TRUTH_RGB, 90),
            );
        }
        let kind_rgb = crate::viz::report::kind_rgb(case.kind);
        if let (Some(m), Some(g)) = (movable, &case.goal) {
            let _ = rec.log(
                "/triage/world/goal",
                &world_mesh(&m.mesh, g, crate::viz::report::GOAL_RGB, 230),
            );
            let top = m.mesh.world_aabb(g).max.z + 0.03;
            let _ = rec.log(
                "/triage/world/label",
                &rerun::Points3D::new([[g.translation.x, g.translation.y, top]])
                    .with_colors([rgba(kind_rgb)])
                    .with_radii([0.006])
                    .with_labels([case.kind])
                    .with_show_labels(true),
            );
        }
        let margin = case
            .margin_m
            .map(|m| format!("{:+.1} mm", m * 1e3))
            .unwrap_or_else(|| "—".into());
        let _ = rec.log(
            "/triage/case",
            &rerun::TextDocument::from_markdown(format!(
                "# #{} {} — {}\n\n**instruction:** {}\n\n**margin:** {margin}; **penetration:** {}\n\n{}\n\n{}\n\nGreen ghost: the dataset's valid goal. Red: the sampled goal. Yellow: the region.\n",
                case.index,
                case.relation,
                case.kind,
                case.instruction,
                case.penetration_m
                    .map(|p| format!("{:.1} mm", p * 1e3))
                    .unwrap_or_else(|| "—".into()),
                case.detail,
                case.recording
                    .as_ref()
                    .map(|r| format!("Recording of this run: `{r}`"))
                    .unwrap_or_default()
            )),
        );
        *kinds_so_far.entry(case.kind).or_default() += 1;
        for (kind, n) in &kinds_so_far {
            let _ = rec.log(
                format!("/triage/plots/cases/{kind}"),
                &rerun::Scalars::single(*n as f64),
            );
        }
        for rel in crate::relation::Relation::ALL {
            let so_far: Vec<bool> = results
                .iter()
                .filter(|(i, r, _)| *i <= case.index && *r == rel.as_str())
                .map(|(_, _, s)| *s)
                .collect();
            if !so_far.is_empty() {
                let rate = so_far.iter().filter(|s| **s).count() as f64 / so_far.len() as f64;
                let _ = rec.log(
                    format!("/triage/plots/success_rate/{}", rel.as_str()),
                    &rerun::Scalars::single(rate),
                );
            }
        }
    }
    rec.flush_blocking().map_err(|e| VizError::Finish {
        path: path.display().to_string(),
        detail: e.to_string(),
    })?;
    // The footer is written when the file sink drops: the stream must be gone first.
    drop(rec);
    move_into_place(&tmp, path)?;
    Ok(path.to_path_buf())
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
