//! A captured frame to a scene: the table plane and the part of it seen, the segments above it
//! (geometric clusters or external masks), touching objects split, each piece judged (noise,
//! background, static obstacle or object) and given a collision shape fitted to its partial view.

use super::segmentation::{self, ShapeClass};
use super::{CaptureError, ExternalMasks};
use crate::geometry::{Pose3, Vec3};
use crate::scene::{Camera, Images, Intrinsics, Scene, SceneObject, Table};

/// Why a cluster was kept or dropped (the recording shows it).
#[derive(Debug, Clone, PartialEq)]
pub struct ClusterVerdict {
    pub centroid_world_m: Vec3,
    pub points: usize,
    /// The cluster's points in the world (table) frame.
    pub points_world_m: Vec<Vec3>,
    /// Became a scene object (movable, or a static obstacle when `fixed`).
    pub kept: bool,
    /// Kept as a static obstacle (never moved, never the object to move).
    pub fixed: bool,
    pub reason: String,
}

/// Limits of what counts as a movable tabletop object in a captured frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObjectLimits {
    /// Clusters whose largest extent is below this are noise (a speck, a cable end).
    pub min_size_m: f32,
    /// Footprints wider than this are furniture, walls or devices, not objects to move.
    pub max_footprint_m: f32,
    pub max_height_m: f32,
    /// An object rests on the table: its lowest seen point is at most this high (objects in
    /// front hide the base of those behind them, so not much less).
    pub max_base_height_m: f32,
    /// Pixels this close to the image border mean the cluster is only partly in view.
    pub border_px: u32,
}

impl Default for ObjectLimits {
    fn default() -> Self {
        ObjectLimits {
            min_size_m: 0.015,
            max_footprint_m: 0.45,
            max_height_m: 0.45,
            max_base_height_m: 0.05,
            border_px: 2,
        }
    }
}

/// What the import found.
#[derive(Debug, Clone)]
pub struct CaptureReport {
    /// A sample of the table plane's inlier points, world frame (for the recording).
    pub plane_points_world_m: Vec<Vec3>,
    pub plane_inliers: usize,
    pub valid_pixels: usize,
    /// Depth pixels removed as flying pixels before clustering.
    pub flying_pixels_removed: usize,
    /// Area of the table surface actually seen (the workspace), m².
    pub workspace_area_m2: f32,
    pub clusters: Vec<ClusterVerdict>,
}

/// Nouns a user may call a cluster of this rough shape ("the blue cube", "the tall bottle").
fn shape_synonyms(c: ShapeClass) -> &'static [&'static str] {
    match c {
        ShapeClass::Flat => &["plate", "tray", "book", "lid"],
        ShapeClass::Tall => &["bottle", "can", "cylinder", "carton"],
        ShapeClass::Compact => &["box", "cube", "block", "package"],
    }
}

fn shape_word(c: ShapeClass) -> &'static str {
    match c {
        ShapeClass::Flat => "flat object",
        ShapeClass::Tall => "tall object",
        ShapeClass::Compact => "object",
    }
}

/// Builds a scene from an undistorted, registered RGB-D frame (no ground truth used).
pub fn scene_from_frame(
    name: &str,
    k: Intrinsics,
    rgb: Vec<u8>,
    depth_m: Vec<f32>,
    seed: u64,
) -> Result<(Scene, CaptureReport), CaptureError> {
    scene_from_frame_with_masks(name, k, rgb, depth_m, None, seed)
}

/// As [`scene_from_frame`]; with `masks`, objects are the masks' instances (points above the
/// table only) with their labels instead of the geometric clusters.
pub fn scene_from_frame_with_masks(
    name: &str,
    k: Intrinsics,
    rgb: Vec<u8>,
    depth_m: Vec<f32>,
    masks: Option<&ExternalMasks>,
    seed: u64,
) -> Result<(Scene, CaptureReport), CaptureError> {
    let mut depth_m = depth_m;
    let flying_pixels_removed = segmentation::remove_flying_pixels(&k, &mut depth_m);
    let pts = segmentation::camera_points_with_pixels(&k, &depth_m)?;
    if pts.is_empty() {
        return Err(CaptureError::EmptyDepth);
    }
    let cam_pts: Vec<Vec3> = pts.iter().map(|p| p.0).collect();
    let table = TableView::find(&cam_pts, seed)?;
    let pieces = split_touching(segments(&pts, &table.plane, &k, masks), &rgb, &table.plane);
    let limits = ObjectLimits::default();
    let mut mask = vec![0u16; depth_m.len()];
    let mut objects = Vec::new();
    let mut verdicts = Vec::new();
    for piece in &pieces {
        let id = objects.len() as u16 + 1;
        let (verdict, object) = judge_piece(piece, id, &table, &k, &rgb, &limits);
        verdicts.push(verdict);
        if let Some((object, pixels)) = object {
            for px in pixels {
                mask[px] = id;
            }
            objects.push(object);
        }
    }
    if !objects.iter().any(|o| !o.fixed) {
        return Err(CaptureError::NoObjects);
    }
    let scene = Scene {
        name: name.to_string(),
        seed: None,
        table: Table {
            size_m: table.size_m(),
            color_rgb: [200, 200, 200],
        },
        camera: Camera {
            intrinsics: k,
            world_from_camera: table.world_from_camera,
        },
        objects,
        instructions: vec![],
        images: Some(Images {
            width: k.width,
            height: k.height,
            color_rgb: rgb,
            depth_m,
            instance_mask: Some(mask),
        }),
    };
    let to_world = Pose3::from_translation(-table.centre);
    let step = (table.inliers.len() / 4000).max(1);
    let report = CaptureReport {
        plane_points_world_m: table
            .inliers
            .iter()
            .step_by(step)
            .map(|p| to_world * *p)
            .collect(),
        plane_inliers: table.plane.inliers,
        valid_pixels: pts.len(),
        flying_pixels_removed,
        workspace_area_m2: table.workspace.area_m2(),
        clusters: verdicts,
    };
    Ok((scene, report))
}

/// The table a frame shows: its plane, the part of it actually seen (not the infinite plane),
/// and the world frame, centred on that part so the table rectangle is centred at the origin.
struct TableView {
    plane: segmentation::Plane,
    world_from_camera: Pose3,
    workspace: segmentation::Workspace,
    /// The workspace's centre in the plane's own frame (the world origin).
    centre: Vec3,
    /// The plane's inliers in the plane's own frame.
    inliers: Vec<Vec3>,
}

impl TableView {
    fn find(cam_pts: &[Vec3], seed: u64) -> Result<TableView, CaptureError> {
        let plane = segmentation::fit_plane(cam_pts, seed)?;
        let table_from_camera = segmentation::camera_from_table(&plane).inverse();
        let inliers: Vec<Vec3> = cam_pts
            .iter()
            .filter(|p| plane.height(**p).abs() < segmentation::PLANE_INLIER_M)
            .map(|p| table_from_camera * *p)
            .collect();
        let inliers_xy: Vec<[f32; 2]> = inliers.iter().map(|p| [p.x, p.y]).collect();
        let workspace =
            segmentation::Workspace::from_inliers(&inliers_xy).ok_or(CaptureError::NoObjects)?;
        let (lo, hi) = workspace.bounds_m();
        let centre = Vec3::new((lo[0] + hi[0]) * 0.5, (lo[1] + hi[1]) * 0.5, 0.0);
        Ok(TableView {
            plane,
            world_from_camera: Pose3::from_translation(-centre) * table_from_camera,
            workspace,
            centre,
            inliers,
        })
    }

    /// The seen table's extents (x, y), metres.
    fn size_m(&self) -> [f32; 2] {
        let (lo, hi) = self.workspace.bounds_m();
        [hi[0] - lo[0], hi[1] - lo[1]]
    }

    /// Whether a world point stands over the seen table (within `margin` grid cells).
    fn over_workspace(&self, p: Vec3, margin: i64) -> bool {
        self.workspace
            .contains(p.x + self.centre.x, p.y + self.centre.y, margin)
    }
}

/// The frame's segments with the segmenter's label: the external masks' ids when given, else
/// the geometric clusters above the table.
fn segments(
    pts: &[(Vec3, usize)],
    plane: &segmentation::Plane,
    k: &Intrinsics,
    masks: Option<&ExternalMasks>,
) -> Vec<(segmentation::Cluster, Option<String>)> {
    let Some(m) = masks else {
        return segmentation::cluster_above_with_pixels(pts, plane, Some(k.fx.min(k.fy)))
            .into_iter()
            .map(|c| (c, None))
            .collect();
    };
    let mut groups: std::collections::BTreeMap<u16, (Vec<Vec3>, Vec<usize>)> = Default::default();
    for (p, px) in pts {
        let id = m.ids.get(*px).copied().unwrap_or(0);
        if id != 0 && plane.height(*p) > segmentation::ABOVE_TABLE_M {
            let g = groups.entry(id).or_default();
            g.0.push(*p);
            g.1.push(*px);
        }
    }
    groups
        .into_iter()
        .filter(|(_, (p, _))| p.len() >= segmentation::MIN_CLUSTER_POINTS)
        .map(|(id, (points, pixels))| {
            (
                segmentation::Cluster::new(points, pixels),
                m.labels.get(&id).cloned(),
            )
        })
        .collect()
}

/// A segment to judge as an object: its cluster, the segmenter's label, and a note when it was
/// split from a larger cluster.
struct Piece {
    cluster: segmentation::Cluster,
    label: Option<String>,
    split_note: Option<String>,
}

/// Touching objects (two colours side by side, or a waist or height valley in one colour's
/// footprint): one piece each, with a note for the Capture verdict. Labelled masks stay whole.
fn split_touching(
    segments: Vec<(segmentation::Cluster, Option<String>)>,
    rgb: &[u8],
    plane: &segmentation::Plane,
) -> Vec<Piece> {
    let mut pieces = Vec::new();
    for (c, label) in segments {
        let split = label.is_none().then(|| {
            segmentation::split_by_colour(&c, rgb, plane.normal)
                .map(|(a, b, [wa, wb])| (a, b, format!("{wa} and {wb} side by side")))
                .or_else(|| {
                    segmentation::split_by_shape(&c, plane)
                        .map(|(a, b, why)| (a, b, why.to_string()))
                })
        });
        match split.flatten() {
            Some((a, b, why)) => {
                let note = format!("split from one cluster: {why}");
                for cluster in [a, b] {
                    pieces.push(Piece {
                        cluster,
                        label: None,
                        split_note: Some(note.clone()),
                    });
                }
            }
            None => pieces.push(Piece {
                cluster: c,
                label,
                split_note: None,
            }),
        }
    }
    pieces
}

/// Width, depth and height above the table of world points' bounding box.
fn extents(pts: &[Vec3]) -> [f32; 3] {
    let bb = crate::geometry::Aabb::from_points(pts.iter().copied());
    bb.map(|b| [b.size().x, b.size().y, b.max.z.max(0.0)])
        .unwrap_or([0.0; 3])
}

/// Drops the outliers of an object-sized cloud (stray depth, flying pixels that survived):
/// statistical outliers, then the outer 0.5% per side along each table axis (depth noise
/// spreads a face by a few sigma; the hull would take its extreme point).
fn trim_outliers(world: &mut Vec<Vec3>, pixels: &mut Vec<usize>) {
    let mut keep = segmentation::statistical_inliers(world, 8, 2.0);
    let kept: Vec<Vec3> = keep.iter().map(|&i| world[i]).collect();
    let bounds: Vec<(f32, f32)> = (0..3)
        .map(|a| {
            let v: Vec<f32> = kept.iter().map(|p| p[a]).collect();
            (percentile(v.clone(), 0.005), percentile(v, 0.995))
        })
        .collect();
    keep.retain(|&i| {
        let p = world[i];
        (0..2).all(|a| (bounds[a].0..=bounds[a].1).contains(&p[a])) && p.z <= bounds[2].1
    });
    if keep.len() < world.len() && keep.len() >= segmentation::MIN_CLUSTER_POINTS {
        *world = keep.iter().map(|&i| world[i]).collect();
        if !pixels.is_empty() {
            *pixels = keep.iter().map(|&i| pixels[i]).collect();
        }
    }
}

/// Why a piece is a static obstacle rather than an object to move, if it is.
fn why_static(
    base_z_m: f32,
    on_border: bool,
    large: bool,
    size_cm: &str,
    limits: &ObjectLimits,
) -> Option<String> {
    // Written as "not resting" so a NaN base counts as not resting.
    if !(base_z_m <= limits.max_base_height_m) {
        Some(format!(
            "does not rest on the table (lowest point {:.0} cm above it)",
            base_z_m * 100.0
        ))
    } else if on_border {
        Some("touches the image border: only partly in view".to_string())
    } else if large {
        Some(format!("larger than a tabletop object ({size_cm})"))
    } else {
        None
    }
}

/// What a kept piece is called: the segmenter's label, else its shape's word; obstacles are
/// "obstacle".
fn object_label(piece: &Piece, fixed: bool, desc: &segmentation::ClusterDescription) -> String {
    if fixed {
        "obstacle".to_string()
    } else {
        piece
            .label
            .clone()
            .unwrap_or_else(|| shape_word(desc.shape).to_string())
    }
}

/// The words an instruction may name a kept piece by. Obstacles are named only as obstacles,
/// so "the white object" never grounds to a wall; a segmenter's label names the object, and
/// shape nouns beside it would make it ambiguous.
fn object_synonyms(
    piece: &Piece,
    fixed: bool,
    desc: &segmentation::ClusterDescription,
    label: &str,
) -> Vec<String> {
    if fixed {
        return vec!["background".to_string()];
    }
    (if piece.label.is_some() {
        &[][..]
    } else {
        shape_synonyms(desc.shape)
    })
    .iter()
    .map(|w| w.to_string())
    .chain(["thing".to_string(), "item".to_string(), label.to_string()])
    .collect()
}

/// The Capture document's line for a kept piece: colour, label, fitted size and kind, its id,
/// and why it is a static obstacle when it is one.
fn kept_reason(
    desc: &segmentation::ClusterDescription,
    label: &str,
    fitted: &crate::cloud::fit::Fitted,
    id: u16,
    why_static: Option<&str>,
) -> String {
    let size = fitted.size_m;
    format!(
        "{} {} ({:.1}x{:.1}x{:.1} cm, {}) as object {id}{}",
        desc.color_name,
        label,
        size[0] * 100.0,
        size[1] * 100.0,
        size[2] * 100.0,
        fitted.kind.as_str(),
        why_static
            .map(|why| format!(", a static obstacle: {why}"))
            .unwrap_or_default()
    )
}

/// Judges one piece: the verdict for the report, and (when kept) the scene object with id `id`
/// and its pixels for the instance mask.
fn judge_piece(
    piece: &Piece,
    id: u16,
    table: &TableView,
    k: &Intrinsics,
    rgb: &[u8],
    limits: &ObjectLimits,
) -> (ClusterVerdict, Option<(SceneObject, Vec<usize>)>) {
    let c = &piece.cluster;
    let world_from_camera = table.world_from_camera;
    let mut world: Vec<Vec3> = c.points.iter().map(|p| world_from_camera * *p).collect();
    let mut pixels = c.pixels.clone();
    let mut verdict = ClusterVerdict {
        centroid_world_m: mean(&world),
        points: world.len(),
        points_world_m: world.clone(),
        kept: false,
        fixed: false,
        reason: String::new(),
    };
    let size = extents(&world);
    if size[0].max(size[1]).max(size[2]) < limits.min_size_m {
        verdict.reason = format!(
            "smaller than {:.1} cm: noise, not an object",
            limits.min_size_m * 100.0
        );
        return (verdict, None);
    }
    let large = size[0].max(size[1]) > limits.max_footprint_m || size[2] > limits.max_height_m;
    if !large {
        trim_outliers(&mut world, &mut pixels);
    }
    let size = extents(&world);
    let base_z = percentile(world.iter().map(|p| p.z).collect(), 0.02);
    let base: Vec<Vec3> = world
        .iter()
        .copied()
        .filter(|p| p.z <= base_z + 0.01)
        .collect();
    let base_over =
        base.iter().filter(|p| table.over_workspace(**p, 2)).count() * 2 >= base.len().max(1);
    let on_border = pixels.iter().any(|&px| {
        let (u, v) = (px as u32 % k.width, px as u32 / k.width);
        u < limits.border_px
            || v < limits.border_px
            || u + limits.border_px >= k.width
            || v + limits.border_px >= k.height
    });
    let size_cm = format!(
        "{:.0}x{:.0}x{:.0} cm",
        size[0] * 100.0,
        size[1] * 100.0,
        size[2] * 100.0
    );
    if !base_over {
        verdict.reason = format!("not over the table's seen surface: background ({size_cm})");
        return (verdict, None);
    }
    let fixed_because = why_static(base_z, on_border, large, &size_cm, limits);
    let fixed = fixed_because.is_some();
    if fixed {
        // Only what stands over the table matters to placements there.
        let keep: Vec<usize> = (0..world.len())
            .filter(|&i| table.over_workspace(world[i], 1))
            .collect();
        if keep.len() < segmentation::MIN_CLUSTER_POINTS {
            verdict.reason = format!(
                "{}, and too little of it over the table to matter",
                fixed_because.unwrap_or_default()
            );
            return (verdict, None);
        }
        world = keep.iter().map(|&i| world[i]).collect();
        if !pixels.is_empty() {
            pixels = keep.iter().map(|&i| pixels[i]).collect();
        }
        // Big clouds: a stride sample is enough for a hull.
        let stride = (world.len() / 20_000).max(1);
        world = world.into_iter().step_by(stride).collect();
    }
    verdict.centroid_world_m = mean(&world);
    verdict.points = world.len();
    verdict.points_world_m = world.clone();
    let camera_from_world = world_from_camera.inverse();
    let segment = segmentation::Cluster::new(
        world.iter().map(|p| camera_from_world * *p).collect(),
        pixels.clone(),
    );
    let desc = segmentation::describe(&segment, &table.plane, rgb);
    // The collision shape the settle judges with (`cloud::fit`: base on the table, boxes and
    // cylinders fitted as such, the unseen back completed; obstacles down to the table).
    let fitted = if fixed {
        crate::cloud::fit::fit_obstacle(&world, world_from_camera.translation)
    } else {
        crate::cloud::fit::fit_resting(&world, world_from_camera.translation)
    };
    let Some((fitted, mesh)) = fitted.and_then(|f| f.shape.to_mesh().ok().map(|mesh| (f, mesh)))
    else {
        verdict.reason = "too thin for a collision shape".into();
        return (verdict, None);
    };
    let label = object_label(piece, fixed, &desc);
    verdict.kept = true;
    verdict.fixed = fixed;
    verdict.reason = kept_reason(&desc, &label, &fitted, id, fixed_because.as_deref());
    if let Some(note) = &piece.split_note {
        verdict.reason.push_str(&format!(" ({note})"));
    }
    let synonyms = object_synonyms(piece, fixed, &desc, &label);
    let object = SceneObject {
        id,
        asset_id: format!("captured/cluster-{id}"),
        label: label.rsplit(' ').next().unwrap_or("object").to_string(),
        category: if fixed { "obstacle" } else { "object" }.into(),
        synonyms,
        color_name: desc.color_name.to_string(),
        color_rgb: mean_rgb(rgb, &pixels),
        shape: fitted.shape,
        mesh,
        world_from_object: fitted.world_from_object,
        fixed,
    };
    (verdict, Some((object, pixels)))
}

fn mean(points: &[Vec3]) -> Vec3 {
    points.iter().copied().sum::<Vec3>() / points.len().max(1) as f32
}

/// The `q` quantile (0..1) of `values` (0 when empty).
fn percentile(mut values: Vec<f32>, q: f32) -> f32 {
    crate::cloud::fit::quantile(&mut values, q)
}

fn mean_rgb(rgb: &[u8], pixels: &[usize]) -> [u8; 3] {
    let mut s = [0u64; 3];
    for &p in pixels {
        for c in 0..3 {
            s[c] += rgb.get(p * 3 + c).copied().unwrap_or(0) as u64;
        }
    }
    let n = pixels.len().max(1) as u64;
    [(s[0] / n) as u8, (s[1] / n) as u8, (s[2] / n) as u8]
}
