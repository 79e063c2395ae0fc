//! The scene: camera, images, objects with their poses and meshes, and instructions with their
//! ground truth; and its file format, one MCAP file that ROS 2 tools, Foxglove and Rerun read.
//!
//! A scene file holds ROS 2 messages (CDR, `ros2msg` schemas): colour and depth images
//! (`sensor_msgs/msg/Image`), intrinsics (`sensor_msgs/msg/CameraInfo`), the camera pose
//! (`tf2_msgs/msg/TFMessage`) and an instance mask (mono16 object ids); plus one JSON message
//! (with its JSON schema) that describes the objects, the table and the instructions.

mod io;
pub mod ros;

pub use io::{
    max_record_bytes, mcap_messages, mcap_messages_from, read_scene, read_scene_bytes, topics,
    write_scene, write_scene_bytes, McapMessages, SceneFileError,
};

use crate::assets::Shape;
use crate::geometry::{pose_from_xyzw, pose_to_xyzw, Mesh, Pose3, PoseJson, Vec3};
use crate::relation::Relation;
use serde::{Deserialize, Serialize};

/// Version of the scene description JSON; bumped on incompatible changes.
pub const SCENE_FORMAT_VERSION: u32 = 1;

/// Pinhole intrinsics (no distortion: simulated images are ideal).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    pub width: u32,
    pub height: u32,
    pub fx: f32,
    pub fy: f32,
    pub cx: f32,
    pub cy: f32,
}

impl Intrinsics {
    /// Intrinsics for a horizontal field of view, principal point at the image centre.
    pub fn from_fov(width: u32, height: u32, horizontal_fov_rad: f32) -> Self {
        let fx = width as f32 / 2.0 / (horizontal_fov_rad / 2.0).tan();
        Intrinsics {
            width,
            height,
            fx,
            fy: fx,
            cx: width as f32 / 2.0,
            cy: height as f32 / 2.0,
        }
    }

    /// Ray direction (camera optical frame: x right, y down, z forward) through pixel (u, v).
    pub fn ray_in_camera(&self, u: f32, v: f32) -> Vec3 {
        Vec3::new((u - self.cx) / self.fx, (v - self.cy) / self.fy, 1.0)
    }

    /// Where a point in the camera frame (z > 0) lands on the image, in pixels: the inverse of
    /// [`Self::ray_in_camera`].
    pub fn project(&self, point_in_camera: Vec3) -> glamx::Vec2 {
        glamx::Vec2::new(
            self.fx * point_in_camera.x / point_in_camera.z + self.cx,
            self.fy * point_in_camera.y / point_in_camera.z + self.cy,
        )
    }

    /// The ray through the centre of pixel `index` (row-major): the one pixel convention that
    /// rendering and back-projection share.
    pub fn ray_through_pixel(&self, index: usize) -> Vec3 {
        let (u, v) = (index as u32 % self.width, index as u32 / self.width);
        self.ray_in_camera(u as f32 + 0.5, v as f32 + 0.5)
    }
}

/// The camera: intrinsics and `world_from_camera` (camera optical frame, ROS convention).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Camera {
    pub intrinsics: Intrinsics,
    pub world_from_camera: Pose3,
}

impl Camera {
    /// A camera at `eye` looking at `target`, with world z up in the image.
    pub fn looking_at(intrinsics: Intrinsics, eye: Vec3, target: Vec3) -> Camera {
        let forward = (target - eye).normalize();
        let right = forward.cross(Vec3::Z).normalize();
        let down = forward.cross(right);
        let m = glamx::Mat3::from_cols(right, down, forward);
        Camera {
            intrinsics,
            world_from_camera: Pose3::from_parts(eye, glamx::Quat::from_mat3(&m).normalize()),
        }
    }

    /// The viewer's forward direction projected on the table (unit, xy): "behind" points along it.
    pub fn forward_on_table(&self) -> glamx::Vec2 {
        crate::relation::forward_on_table(&self.world_from_camera)
    }

    /// The viewer's frame on the table the relations are read in.
    pub fn view_frame(&self) -> crate::relation::ViewFrame {
        crate::relation::ViewFrame::from_world_from_camera(&self.world_from_camera)
    }
}

/// The images of one view. Depth is metric (metres), 0 or NaN where nothing was measured.
#[derive(Debug, Clone, PartialEq)]
pub struct Images {
    pub width: u32,
    pub height: u32,
    /// rgb8, row-major.
    pub color_rgb: Vec<u8>,
    pub depth_m: Vec<f32>,
    /// Instance ids (0 = background / table), where masks are known.
    pub instance_mask: Option<Vec<u16>>,
}

/// The table's rectangle on z = 0, centred on the origin.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Table {
    pub size_m: [f32; 2],
    pub color_rgb: [u8; 3],
}

/// The table top's thickness (below its surface at z = 0), for rendering and physics alike.
pub const TABLE_THICKNESS_M: f32 = 0.04;

/// One object of the scene.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneObject {
    /// Instance id: the value of this object's pixels in the mask (1-based).
    pub id: u16,
    pub asset_id: String,
    pub label: String,
    pub category: String,
    pub synonyms: Vec<String>,
    pub color_name: String,
    pub color_rgb: [u8; 3],
    pub shape: Shape,
    /// The mesh built from `shape` (kept so it is built once).
    pub mesh: Mesh,
    pub world_from_object: Pose3,
    /// A static obstacle (a captured scene's furniture or an object too large or too partially
    /// seen to move): a fixed body in physics, an obstacle to samplers, never the object to move.
    pub fixed: bool,
}

impl SceneObject {
    /// This object at its scene pose, as the relation predicates see it.
    pub fn body(&self) -> crate::relation::Body<'_> {
        self.body_at(self.world_from_object)
    }

    /// This object at another pose.
    pub fn body_at(&self, world_from_object: Pose3) -> crate::relation::Body<'_> {
        crate::relation::Body {
            mesh: &self.mesh,
            world_from_object,
        }
    }

    /// Extents of the object's own (unrotated) bounding box, metres.
    pub fn size_m(&self) -> Vec3 {
        self.mesh.aabb().size()
    }
    /// "red mug (id 2)": how errors and summaries name an object.
    pub fn display_name(&self) -> String {
        format!("{} {} (id {})", self.color_name, self.label, self.id)
    }
}

/// An instruction with its ground truth, as stored in a scene.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Instruction {
    pub text: String,
    pub movable_id: u16,
    pub reference_ids: Vec<u16>,
    pub relation: Relation,
    /// A known goal pose of the movable object (e.g. a generated dataset's), if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub goal: Option<PoseJson>,
}

/// A whole scene.
#[derive(Debug, Clone, PartialEq)]
pub struct Scene {
    pub name: String,
    pub seed: Option<u64>,
    pub table: Table,
    pub camera: Camera,
    pub objects: Vec<SceneObject>,
    pub instructions: Vec<Instruction>,
    pub images: Option<Images>,
}

impl Scene {
    pub fn object(&self, id: u16) -> Option<&SceneObject> {
        self.objects.iter().find(|o| o.id == id)
    }
    /// A line per object, for error messages that must list what the scene holds.
    pub fn object_listing(&self) -> String {
        self.objects
            .iter()
            .map(|o| format!("  - {}", o.display_name()))
            .collect::<Vec<_>>()
            .join("\n")
    }
}

// ---- The JSON scene description (the `/sport/scene` channel). ----

/// The most objects a scene may hold. Cost grows faster than linearly with the objects (every
/// object is a collision body in each settle and a mesh in the recording): 1,000 objects take
/// about 13 s and 260 MB for one placement, 5,000 took 4 min and 1.6 GB (docs/reliability.md).
pub const MAX_OBJECTS: usize = 1000;

/// The scene description as stored in the file (everything but the images and camera, which
/// travel as ROS messages).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SceneDescription {
    pub format_version: u32,
    pub name: String,
    #[serde(default)]
    pub seed: Option<u64>,
    pub table: Table,
    pub objects: Vec<ObjectDescription>,
    #[serde(default)]
    pub instructions: Vec<Instruction>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ObjectDescription {
    pub id: u16,
    pub asset_id: String,
    pub label: String,
    pub category: String,
    #[serde(default)]
    pub synonyms: Vec<String>,
    pub color_name: String,
    pub color_rgb: [u8; 3],
    /// Extents of the object's bounding box in its own frame (informative; the shape rules).
    pub size_m: [f32; 3],
    pub shape: Shape,
    pub world_from_object: PoseJson,
    /// A static obstacle (see [`SceneObject::fixed`]); absent means false.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub fixed: bool,
}

/// The JSON schema of [`SceneDescription`], stored with the channel so other tools can
/// validate and display the description.
pub const SCENE_JSON_SCHEMA: &str = include_str!("scene.schema.json");

impl SceneDescription {
    pub fn from_scene(scene: &Scene) -> Self {
        SceneDescription {
            format_version: SCENE_FORMAT_VERSION,
            name: scene.name.clone(),
            seed: scene.seed,
            table: scene.table,
            objects: scene
                .objects
                .iter()
                .map(|o| ObjectDescription {
                    id: o.id,
                    asset_id: o.asset_id.clone(),
                    label: o.label.clone(),
                    category: o.category.clone(),
                    synonyms: o.synonyms.clone(),
                    color_name: o.color_name.clone(),
                    color_rgb: o.color_rgb,
                    size_m: o.size_m().to_array(),
                    shape: o.shape.clone(),
                    world_from_object: pose_to_xyzw(&o.world_from_object),
                    fixed: o.fixed,
                })
                .collect(),
            instructions: scene.instructions.clone(),
        }
    }

    /// Objects with their meshes built; every problem names the object it is in.
    pub fn objects(&self) -> Result<Vec<SceneObject>, SceneError> {
        if self.objects.len() > MAX_OBJECTS {
            return Err(SceneError::TooManyObjects(self.objects.len()));
        }
        let mut out: Vec<SceneObject> = Vec::with_capacity(self.objects.len());
        for o in &self.objects {
            if o.id == 0 {
                return Err(SceneError::BackgroundId(o.label.clone()));
            }
            if out.iter().any(|p| p.id == o.id) {
                return Err(SceneError::DuplicateId(o.id));
            }
            let mesh = o.shape.to_mesh().map_err(|source| SceneError::BadShape {
                id: o.id,
                label: o.label.clone(),
                source,
            })?;
            let world_from_object =
                pose_from_xyzw(&o.world_from_object).map_err(|source| SceneError::BadPose {
                    id: o.id,
                    label: o.label.clone(),
                    source,
                })?;
            out.push(SceneObject {
                id: o.id,
                asset_id: o.asset_id.clone(),
                label: o.label.clone(),
                category: o.category.clone(),
                synonyms: o.synonyms.clone(),
                color_name: o.color_name.clone(),
                color_rgb: o.color_rgb,
                shape: o.shape.clone(),
                mesh,
                world_from_object,
                fixed: o.fixed,
            });
        }
        for (k, ins) in self.instructions.iter().enumerate() {
            let ids = std::iter::once(ins.movable_id).chain(ins.reference_ids.iter().copied());
            for id in ids {
                if !out.iter().any(|o| o.id == id) {
                    return Err(SceneError::UnknownObject {
                        instruction: k,
                        text: ins.text.clone(),
                        id,
                    });
                }
            }
            if ins.reference_ids.len() != ins.relation.reference_count() {
                return Err(SceneError::ReferenceCount {
                    instruction: k,
                    text: ins.text.clone(),
                    relation: ins.relation.as_str(),
                    takes: ins.relation.reference_count(),
                    given: ins.reference_ids.len(),
                });
            }
        }
        Ok(out)
    }
}

/// What is wrong with a scene description (each names the object or instruction it is in).
#[derive(Debug, thiserror::Error)]
pub enum SceneError {
    #[error("the scene holds {0} objects; sport-viz reads at most {MAX_OBJECTS} (a tabletop scene has tens: split the scene, or drop what is far from the table)")]
    TooManyObjects(usize),
    #[error("object '{0}' has id 0, which the mask reserves for the background")]
    BackgroundId(String),
    #[error("two objects share id {0}")]
    DuplicateId(u16),
    #[error("object {id} ('{label}'): bad shape: {source}")]
    BadShape {
        id: u16,
        label: String,
        source: crate::assets::ShapeError,
    },
    #[error("object {id} ('{label}'): bad pose: {source}")]
    BadPose {
        id: u16,
        label: String,
        source: crate::geometry::Pose9Error,
    },
    #[error("instruction {instruction} ('{text}') names object id {id}, which the scene lacks")]
    UnknownObject {
        instruction: usize,
        text: String,
        id: u16,
    },
    #[error("instruction {instruction} ('{text}'): relation '{relation}' takes {takes} reference(s), the file gives {given}")]
    ReferenceCount {
        instruction: usize,
        text: String,
        relation: &'static str,
        takes: usize,
        given: usize,
    },
}

/// Depth noise of a structured-light / time-of-flight camera at `z_m` (Kinect-like: about 1.5 mm
/// at 0.5 m, 3.5 mm at 1.5 m, growing with the square of the distance).
pub fn depth_noise_m(z_m: f32) -> f32 {
    0.0012 + 0.0019 * (z_m - 0.4).powi(2)
}
