//! The triage recording of `eval --triage`: every failure of an evaluation (or every instance)
//! on one `instance` timeline, so scrubbing walks through the cases.

use super::report::{self, Case};
use super::*;

/// The triage recording's timeline: one tick per case, at its instance index.
pub const INSTANCE_TIMELINE: &str = "instance";

/// One recording of all `cases` (in instance order), one tick of [`INSTANCE_TIMELINE`] each:
/// scrubbing walks through them. `results` are every instance's (index, relation, success), for
/// the running success rate per relation. Written to a temporary file, renamed when complete.
pub fn write_triage(
    path: &Path,
    title: &str,
    cases: &[Case],
    results: &[(u64, &str, bool)],
) -> Result<PathBuf, VizError> {
    let start = |e: &dyn std::fmt::Display| VizError::Start(e.to_string());
    let tmp = crate::util::temp_sibling(path);
    let rec = rerun::RecordingStreamBuilder::new(APPLICATION_ID)
        .recording_name(title)
        .save(&tmp)
        .map_err(|e| start(&e))?;
    send_layout(triage_blueprint(), &rec)?;
    let mut kinds_so_far: BTreeMap<&str, u64> = BTreeMap::new();
    for case in cases {
        rec.set_time_sequence(INSTANCE_TIMELINE, case.index as i64);
        log_case_world(&rec, case);
        log_case_document(&rec, case);
        *kinds_so_far.entry(case.kind).or_default() += 1;
        log_running_plots(&rec, case.index, &kinds_so_far, results);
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

/// A mesh at a pose, in world coordinates (the triage world has no transforms per object).
fn world_mesh(mesh: &Mesh, pose: &Pose3, rgb: [u8; 3], alpha: u8) -> rerun::Mesh3D {
    rerun::Mesh3D::new(mesh.vertices.iter().map(|v| (*pose * *v).to_array()))
        .with_triangle_indices(
            mesh.triangles
                .iter()
                .map(|t| rerun::datatypes::UVec3D::from(*t)),
        )
        .with_albedo_factor(Rgba32::from_unmultiplied_rgba(
            rgb[0], rgb[1], rgb[2], alpha,
        ))
}

/// The case in 3D: table, objects, region, the dataset's valid goal as a ghost, the sampled
/// goal and the failure kind as a label above it.
fn log_case_world(rec: &RecordingStream, case: &Case) {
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
            .with_colors([rgba(report::REGION_RGB)])
            .with_radii([0.002]),
        );
    }
    let movable = case.scene.object(case.movable_id);
    if let (Some(m), Some(g)) = (movable, &case.truth_goal) {
        let _ = rec.log(
            "/triage/world/truth_goal",
            &world_mesh(&m.mesh, g, report::TRUTH_RGB, 90),
        );
    }
    if let (Some(m), Some(g)) = (movable, &case.goal) {
        let _ = rec.log(
            "/triage/world/goal",
            &world_mesh(&m.mesh, g, report::GOAL_RGB, 230),
        );
        let top = m.mesh.world_aabb(g).max.z + 0.03;
        let _ = rec.log(
            "/triage/world/label",
            &rerun::Points3D::new([[g.translation.x, g.translation.y, top]])
                .with_colors([rgba(report::kind_rgb(case.kind))])
                .with_radii([0.006])
                .with_labels([case.kind])
                .with_show_labels(true),
        );
    }
}

/// The case's description: instruction, margin, penetration, detail and its own recording.
fn log_case_document(rec: &RecordingStream, case: &Case) {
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
}

/// The plots over `instance` up to instance `index`: cases so far per kind, and the success
/// rate so far per relation (over every instance, not only the cases).
fn log_running_plots(
    rec: &RecordingStream,
    index: u64,
    kinds_so_far: &BTreeMap<&str, u64>,
    results: &[(u64, &str, bool)],
) {
    for (kind, n) in kinds_so_far {
        let _ = rec.log(
            format!("/triage/plots/cases/{kind}"),
            &rerun::Scalars::single(*n as f64),
        );
    }
    for rel in crate::relation::Relation::ALL {
        let so_far: Vec<bool> = results
            .iter()
            .filter(|(i, r, _)| *i <= index && *r == rel.as_str())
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
