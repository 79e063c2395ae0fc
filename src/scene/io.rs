//! Reading and writing scene files (MCAP). Writes are atomic: a temporary file beside the
//! target is renamed over it only once complete, so a failed write never loses an old scene.

use super::ros::{self, CameraInfo, Header, Image, TfMessage, Time, TransformStamped};
use super::{
    Camera, Images, Intrinsics, Scene, SceneDescription, SCENE_FORMAT_VERSION, SCENE_JSON_SCHEMA,
};
use crate::geometry::{Pose3, Quat, Vec3};
use std::collections::BTreeMap;
use std::io::Cursor;
use std::path::Path;

/// Topic names (RealSense-style, depth aligned to colour).
pub mod topics {
    pub const COLOR: &str = "/camera/color/image_raw";
    pub const DEPTH: &str = "/camera/aligned_depth_to_color/image_raw";
    pub const CAMERA_INFO: &str = "/camera/color/camera_info";
    pub const INSTANCE_MASK: &str = "/camera/instance_mask";
    pub const TF_STATIC: &str = "/tf_static";
    pub const SCENE: &str = "/sport/scene";
}

/// TF frame names.
pub const WORLD_FRAME: &str = "table";
pub const CAMERA_FRAME: &str = "camera_color_optical_frame";

#[derive(Debug, thiserror::Error)]
pub enum SceneFileError {
    #[error("cannot read scene file {path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("cannot write scene file {path}: {source}")]
    Write {
        path: String,
        source: std::io::Error,
    },
    #[error("{path} is not a readable MCAP file ({source}); it may be truncated or corrupt — regenerate it with `sport-viz scene new`")]
    Mcap {
        path: String,
        source: mcap::McapError,
    },
    #[error("{path} has no '{topic}' channel ({what}); channels present: {present}")]
    MissingChannel {
        path: String,
        topic: &'static str,
        what: &'static str,
        present: String,
    },
    #[error("{path}: message on '{topic}' cannot be decoded: {detail}")]
    BadMessage {
        path: String,
        topic: String,
        detail: String,
    },
    #[error("{path}: {detail}")]
    Inconsistent { path: String, detail: String },
    #[error("cannot encode scene: {0}")]
    Encode(String),
}

const STAMP: Time = Time { sec: 0, nanosec: 0 };

fn header() -> Header {
    Header {
        stamp: STAMP,
        frame_id: CAMERA_FRAME.into(),
    }
}

fn image_msg(images: &Images, encoding: &str, bytes_per_px: u32, data: Vec<u8>) -> Image {
    Image {
        header: header(),
        height: images.height,
        width: images.width,
        encoding: encoding.into(),
        is_bigendian: 0,
        step: images.width * bytes_per_px,
        data,
    }
}

/// The scene as MCAP bytes.
pub fn write_scene_bytes(scene: &Scene) -> Result<Vec<u8>, SceneFileError> {
    let enc = |e: &dyn std::fmt::Display| SceneFileError::Encode(e.to_string());
    let mut buf = Cursor::new(Vec::new());
    {
        let opts = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .profile("ros2");
        let mut w = opts.create(&mut buf).map_err(|e| enc(&e))?;
        let no_meta = BTreeMap::new();
        let channel =
            |w: &mut mcap::Writer<_>, topic: &str, (name, text): (&str, String), encoding: &str| {
                let schema = w.add_schema(name, encoding, text.as_bytes())?;
                w.add_channel(
                    schema,
                    topic,
                    if encoding == "jsonschema" {
                        "json"
                    } else {
                        "cdr"
                    },
                    &no_meta,
                )
            };
        let mut messages: Vec<(u16, Vec<u8>)> = Vec::new();

        let info = camera_info(&scene.camera.intrinsics);
        let ch = channel(
            &mut w,
            topics::CAMERA_INFO,
            ros::camera_info_schema(),
            "ros2msg",
        )
        .map_err(|e| enc(&e))?;
        messages.push((ch, ros::encode(&info).map_err(|e| enc(&e))?));

        let tf = tf_message(&scene.camera.world_from_camera);
        let ch =
            channel(&mut w, topics::TF_STATIC, ros::tf_schema(), "ros2msg").map_err(|e| enc(&e))?;
        messages.push((ch, ros::encode(&tf).map_err(|e| enc(&e))?));

        if let Some(images) = &scene.images {
            let n = (images.width * images.height) as usize;
            if images.color_rgb.len() != n * 3 || images.depth_m.len() != n {
                return Err(SceneFileError::Encode(
                    "image buffers do not match the image size".into(),
                ));
            }
            let color = image_msg(images, "rgb8", 3, images.color_rgb.clone());
            let depth = image_msg(
                images,
                "32FC1",
                4,
                images
                    .depth_m
                    .iter()
                    .flat_map(|d| d.to_le_bytes())
                    .collect(),
            );
            let ch = channel(&mut w, topics::COLOR, ros::image_schema(), "ros2msg")
                .map_err(|e| enc(&e))?;
            messages.push((ch, ros::encode(&color).map_err(|e| enc(&e))?));
            let ch = channel(&mut w, topics::DEPTH, ros::image_schema(), "ros2msg")
                .map_err(|e| enc(&e))?;
            messages.push((ch, ros::encode(&depth).map_err(|e| enc(&e))?));
            if let Some(mask) = &images.instance_mask {
                if mask.len() != n {
                    return Err(SceneFileError::Encode(
                        "mask does not match the image size".into(),
                    ));
                }
                let m = image_msg(
                    images,
                    "mono16",
                    2,
                    mask.iter().flat_map(|d| d.to_le_bytes()).collect(),
                );
                let ch = channel(
                    &mut w,
                    topics::INSTANCE_MASK,
                    ros::image_schema(),
                    "ros2msg",
                )
                .map_err(|e| enc(&e))?;
                messages.push((ch, ros::encode(&m).map_err(|e| enc(&e))?));
            }
        }

        let desc =
            serde_json::to_vec_pretty(&SceneDescription::from_scene(scene)).map_err(|e| enc(&e))?;
        let ch = channel(
            &mut w,
            topics::SCENE,
            ("sport_viz/SceneDescription", SCENE_JSON_SCHEMA.to_string()),
            "jsonschema",
        )
        .map_err(|e| enc(&e))?;
        messages.push((ch, desc));

        for (channel_id, data) in messages {
            let header = mcap::records::MessageHeader {
                channel_id,
                sequence: 0,
                log_time: 0,
                publish_time: 0,
            };
            w.write_to_known_channel(&header, &data)
                .map_err(|e| enc(&e))?;
        }
        w.finish().map_err(|e| enc(&e))?;
    }
    Ok(buf.into_inner())
}

/// Writes the scene to `path` atomically.
pub fn write_scene(scene: &Scene, path: &Path) -> Result<(), SceneFileError> {
    let bytes = write_scene_bytes(scene)?;
    crate::util::write_atomic(path, &bytes).map_err(|source| SceneFileError::Write {
        path: path.display().to_string(),
        source,
    })
}

fn camera_info(k: &Intrinsics) -> CameraInfo {
    let (fx, fy, cx, cy) = (k.fx as f64, k.fy as f64, k.cx as f64, k.cy as f64);
    CameraInfo {
        header: header(),
        height: k.height,
        width: k.width,
        distortion_model: "plumb_bob".into(),
        d: vec![0.0; 5],
        k: [fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0],
        r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p: [fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0],
        binning_x: 0,
        binning_y: 0,
        roi: Default::default(),
    }
}

fn tf_message(world_from_camera: &Pose3) -> TfMessage {
    let t = world_from_camera.translation;
    let q = world_from_camera.rotation;
    TfMessage {
        transforms: vec![TransformStamped {
            header: Header {
                stamp: STAMP,
                frame_id: WORLD_FRAME.into(),
            },
            child_frame_id: CAMERA_FRAME.into(),
            transform: ros::Transform {
                translation: ros::Vector3 {
                    x: t.x as f64,
                    y: t.y as f64,
                    z: t.z as f64,
                },
                rotation: ros::Quaternion {
                    x: q.x as f64,
                    y: q.y as f64,
                    z: q.z as f64,
                    w: q.w as f64,
                },
            },
        }],
    }
}

/// Reads a scene file.
pub fn read_scene(path: &Path) -> Result<Scene, SceneFileError> {
    let io = |source| SceneFileError::Io {
        path: path.display().to_string(),
        source,
    };
    let file = std::fs::File::open(path).map_err(io)?;
    let len = file.metadata().map_err(io)?.len();
    read_scene_from(
        mcap_messages_from(std::io::BufReader::new(file), len),
        &path.display().to_string(),
    )
}

/// The messages of an MCAP file, in file order. Bounded on hostile input: a record may claim at
/// most [`max_record_bytes`], and only schema, channel and message records are parsed, each
/// string checked to fit its record first. (The `mcap` crate's own readers reserve what a
/// length field claims: 4e17 bytes for a record inside a compressed chunk, found by the
/// `scene_file` fuzz target, and 2.6 GB for a channel's topic string, found by `bag`; and they
/// parse index, summary and attachment records a scene never needs.)
pub fn mcap_messages(bytes: &[u8]) -> McapMessages<&[u8]> {
    mcap_messages_from(bytes, bytes.len() as u64)
}

/// [`mcap_messages`] streamed from a reader of a `file_len`-byte file: memory holds one record
/// (or one decompressed chunk) at a time, however large the file, so a bag of many GiB is read
/// in a bounded footprint.
pub fn mcap_messages_from<R: std::io::Read>(source: R, file_len: u64) -> McapMessages<R> {
    McapMessages {
        source,
        reader: mcap::sans_io::LinearReader::new_with_options(
            mcap::sans_io::LinearReaderOptions::default().with_record_length_limit(
                max_record_bytes(usize::try_from(file_len).unwrap_or(usize::MAX)),
            ),
        ),
        channels: Default::default(),
        payloads: true,
        done: false,
    }
}

/// See [`mcap_messages`].
pub struct McapMessages<R> {
    source: R,
    reader: mcap::sans_io::LinearReader,
    channels: mcap::read::ChannelAccumulator<'static>,
    /// Whether messages carry their data (a pass that needs only topics and times skips the
    /// copy of every payload).
    payloads: bool,
    done: bool,
}

impl<R> McapMessages<R> {
    /// The same messages with empty `data`: for a pass over a large file that needs only each
    /// message's channel and times.
    pub fn without_payloads(mut self) -> Self {
        self.payloads = false;
        self
    }
}

/// Whether every length-prefixed string and byte field of a schema or channel record fits in
/// the record (what `mcap::parse_record` would otherwise allocate before finding out).
fn strings_fit(opcode: u8, data: &[u8]) -> bool {
    let field = |at: &mut usize| -> Option<usize> {
        let len = u32::from_le_bytes(data.get(*at..*at + 4)?.try_into().ok()?) as usize;
        *at = at.checked_add(4 + len).filter(|end| *end <= data.len())?;
        Some(len)
    };
    match opcode {
        mcap::records::op::SCHEMA => {
            let mut at = 2;
            field(&mut at)
                .and(field(&mut at))
                .and(field(&mut at))
                .is_some()
        }
        mcap::records::op::CHANNEL => {
            let mut at = 4;
            (|| {
                field(&mut at)?;
                field(&mut at)?;
                let map_start = at + 4;
                let map_end = map_start.checked_add(field(&mut at)?)?;
                let mut entry = map_start;
                while entry < map_end {
                    field(&mut entry)?;
                    field(&mut entry)?;
                }
                (entry == map_end).then_some(())
            })()
            .is_some()
        }
        _ => true,
    }
}

impl<R: std::io::Read> Iterator for McapMessages<R> {
    type Item = Result<mcap::Message<'static>, mcap::McapError>;

    fn next(&mut self) -> Option<Self::Item> {
        use mcap::records::{op, Record};
        use mcap::sans_io::LinearReadEvent;
        if self.done {
            return None;
        }
        let fail = |e| Some(Err(e));
        loop {
            let event = match self.reader.next_event() {
                None => {
                    self.done = true;
                    return None;
                }
                Some(Err(e)) => {
                    self.done = true;
                    return fail(e);
                }
                Some(Ok(event)) => event,
            };
            match event {
                LinearReadEvent::ReadRequest(need) => {
                    // At most 1 MiB per read: the request is what the next record claims.
                    let buf = self.reader.insert(need.min(1 << 20));
                    let n = loop {
                        match self.source.read(buf) {
                            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                            Err(e) => {
                                self.done = true;
                                return fail(mcap::McapError::Io(e));
                            }
                            Ok(n) => break n,
                        }
                    };
                    self.reader.notify_read(n);
                }
                LinearReadEvent::Record { opcode, data } => {
                    if !matches!(opcode, op::SCHEMA | op::CHANNEL | op::MESSAGE) {
                        continue; // indexes, summary, metadata, attachments: not a scene's
                    }
                    if !strings_fit(opcode, data) {
                        self.done = true;
                        return fail(mcap::McapError::RecordTooLarge {
                            opcode,
                            len: data.len() as u64,
                        });
                    }
                    let record = match mcap::parse_record(opcode, data) {
                        Ok(r) => r,
                        Err(e) => {
                            self.done = true;
                            return fail(e);
                        }
                    };
                    let result = match record {
                        Record::Schema { header, data } => self
                            .channels
                            .add_schema(header, std::borrow::Cow::Owned(data.into_owned())),
                        Record::Channel(c) => self.channels.add_channel(c),
                        Record::Message { header, data } => {
                            return Some(match self.channels.get(header.channel_id) {
                                Some(channel) => Ok(mcap::Message {
                                    channel,
                                    sequence: header.sequence,
                                    log_time: header.log_time,
                                    publish_time: header.publish_time,
                                    data: if self.payloads {
                                        std::borrow::Cow::Owned(data.into_owned())
                                    } else {
                                        std::borrow::Cow::Borrowed(&[])
                                    },
                                }),
                                None => {
                                    self.done = true;
                                    Err(mcap::McapError::UnknownChannel(
                                        header.sequence,
                                        header.channel_id,
                                    ))
                                }
                            });
                        }
                        _ => Ok(()),
                    };
                    if let Err(e) = result {
                        self.done = true;
                        return fail(e);
                    }
                }
            }
        }
    }
}

/// The largest record [`mcap_messages`] accepts from a file of `file_len` bytes: 64 times the
/// file (chunks compress images a few times, not more), at least 64 MiB, at most 1 GiB.
pub fn max_record_bytes(file_len: usize) -> usize {
    file_len.saturating_mul(64).clamp(64 << 20, 1 << 30)
}

/// A JSON error with the text around it, and what a bare `NaN` or `Infinity` there means (other
/// writers, Python's `json` among them, emit them for non-finite numbers; JSON has none).
fn json_error(bytes: &[u8], e: &serde_json::Error) -> String {
    let text = String::from_utf8_lossy(bytes);
    let Some(line) = text.lines().nth(e.line().saturating_sub(1)) else {
        return e.to_string();
    };
    let at = line
        .char_indices()
        .nth(e.column().saturating_sub(1))
        .map_or(line.len(), |(i, _)| i);
    let start = line.floor_char_boundary(at.saturating_sub(60));
    let end = line.ceil_char_boundary((at + 20).min(line.len()));
    let near = &line[start..end];
    let tail = &line[at.min(line.len())..];
    let non_finite = ["NaN", "Infinity", "-Infinity"]
        .iter()
        .any(|t| tail.starts_with(t));
    format!(
        "{e}, near `{near}`{}",
        if non_finite {
            ": a number there is NaN or infinite (not JSON, and not a usable pose or size)"
        } else {
            ""
        }
    )
}

/// Reads a scene from MCAP bytes; `path` only names the source in errors.
pub fn read_scene_bytes(bytes: &[u8], path: &str) -> Result<Scene, SceneFileError> {
    read_scene_from(mcap_messages(bytes), path)
}

/// Reads a scene from a file's messages, holding the last message of each topic only.
fn read_scene_from<R: std::io::Read>(
    messages: McapMessages<R>,
    path: &str,
) -> Result<Scene, SceneFileError> {
    let p = || path.to_string();
    let mcap_err = |source| SceneFileError::Mcap { path: p(), source };
    // Last message per topic wins (a scene has one of each; a bag may have many).
    let mut latest: BTreeMap<String, Vec<u8>> = BTreeMap::new();
    for msg in messages {
        let msg = msg.map_err(mcap_err)?;
        latest.insert(msg.channel.topic.clone(), msg.data.into_owned());
    }
    let present = || {
        if latest.is_empty() {
            "none".to_string()
        } else {
            latest.keys().cloned().collect::<Vec<_>>().join(", ")
        }
    };
    let need = |topic: &'static str, what: &'static str| -> Result<&Vec<u8>, SceneFileError> {
        latest
            .get(topic)
            .ok_or_else(|| SceneFileError::MissingChannel {
                path: p(),
                topic,
                what,
                present: present(),
            })
    };
    let bad = |topic: &str, detail: String| SceneFileError::BadMessage {
        path: p(),
        topic: topic.into(),
        detail,
    };
    let inconsistent = |detail: String| SceneFileError::Inconsistent { path: p(), detail };

    let desc_bytes = need(topics::SCENE, "the JSON scene description")?;
    let desc: SceneDescription = serde_json::from_slice(desc_bytes)
        .map_err(|e| bad(topics::SCENE, json_error(desc_bytes, &e)))?;
    if desc.format_version != SCENE_FORMAT_VERSION {
        return Err(bad(
            topics::SCENE,
            format!(
                "format_version {} is not supported (this build reads {SCENE_FORMAT_VERSION})",
                desc.format_version
            ),
        ));
    }
    let objects = desc
        .objects()
        .map_err(|e| bad(topics::SCENE, e.to_string()))?;

    let info: CameraInfo = ros::decode(need(topics::CAMERA_INFO, "camera intrinsics")?)
        .map_err(|e| bad(topics::CAMERA_INFO, e.to_string()))?;
    let intrinsics = info.intrinsics().ok_or_else(|| {
        bad(
            topics::CAMERA_INFO,
            "intrinsics have a zero size or focal length".into(),
        )
    })?;

    let tf: TfMessage = ros::decode(need(topics::TF_STATIC, "the camera pose")?)
        .map_err(|e| bad(topics::TF_STATIC, e.to_string()))?;
    let cam_tf = tf
        .transforms
        .iter()
        .find(|t| t.header.frame_id == WORLD_FRAME && t.child_frame_id == info.header.frame_id)
        .ok_or_else(|| {
            bad(
                topics::TF_STATIC,
                format!(
                    "no transform from '{WORLD_FRAME}' to the camera frame '{}'",
                    info.header.frame_id
                ),
            )
        })?;
    let (t, r) = (&cam_tf.transform.translation, &cam_tf.transform.rotation);
    let q = Quat::from_xyzw(r.x as f32, r.y as f32, r.z as f32, r.w as f32);
    let translation = Vec3::new(t.x as f32, t.y as f32, t.z as f32);
    if !q.is_finite() || q.length() < 1e-6 || !translation.is_finite() {
        return Err(bad(
            topics::TF_STATIC,
            "camera pose is not finite or has a zero quaternion".into(),
        ));
    }
    let camera = Camera {
        intrinsics,
        world_from_camera: Pose3::from_parts(translation, q.normalize()),
    };

    let images = match latest.get(topics::COLOR) {
        None => None,
        Some(color_bytes) => {
            let decode_img = |topic: &str,
                              data: &[u8],
                              encoding: &str,
                              bpp: usize|
             -> Result<Image, SceneFileError> {
                let img: Image = ros::decode(data).map_err(|e| bad(topic, e.to_string()))?;
                if img.encoding != encoding {
                    return Err(bad(
                        topic,
                        format!("encoding '{}' (expected '{encoding}')", img.encoding),
                    ));
                }
                if img.width != info.width || img.height != info.height {
                    return Err(inconsistent(format!(
                        "'{topic}' is {}x{} but the camera info says {}x{}",
                        img.width, img.height, info.width, info.height
                    )));
                }
                if img.is_bigendian != 0 && bpp > 1 {
                    return Err(bad(topic, "big-endian images are not supported".into()));
                }
                let row = img.width as usize * bpp;
                if (img.step as usize) < row
                    || img.data.len() < img.step as usize * img.height as usize
                {
                    return Err(bad(
                        topic,
                        format!(
                            "holds {} bytes, too few for {}x{} {encoding}",
                            img.data.len(),
                            img.width,
                            img.height
                        ),
                    ));
                }
                // Drop any row padding.
                let data = img
                    .data
                    .chunks(img.step as usize)
                    .take(img.height as usize)
                    .flat_map(|r| r[..row].to_vec())
                    .collect();
                Ok(Image {
                    data,
                    step: row as u32,
                    ..img
                })
            };
            let color = decode_img(topics::COLOR, color_bytes, "rgb8", 3)?;
            let depth = decode_img(
                topics::DEPTH,
                need(topics::DEPTH, "the depth image")?,
                "32FC1",
                4,
            )?;
            let mask = match latest.get(topics::INSTANCE_MASK) {
                Some(m) => Some(decode_img(topics::INSTANCE_MASK, m, "mono16", 2)?),
                None => None,
            };
            Some(Images {
                width: info.width,
                height: info.height,
                color_rgb: color.data,
                depth_m: depth
                    .data
                    .chunks_exact(4)
                    .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                    .collect(),
                instance_mask: mask.map(|m| {
                    m.data
                        .chunks_exact(2)
                        .map(|c| u16::from_le_bytes([c[0], c[1]]))
                        .collect()
                }),
            })
        }
    };
    if let Some(mask) = images.as_ref().and_then(|i| i.instance_mask.as_ref()) {
        if let Some(&id) = mask
            .iter()
            .find(|&&id| id != 0 && !objects.iter().any(|o| o.id == id))
        {
            return Err(inconsistent(format!(
                "the instance mask holds id {id}, which no object in the description has"
            )));
        }
    }

    Ok(Scene {
        name: desc.name,
        seed: desc.seed,
        table: desc.table,
        camera,
        objects,
        instructions: desc.instructions,
        images,
    })
}
