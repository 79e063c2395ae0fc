//! ROS 2 bags (`.mcap` from `ros2 bag record`) as captured frames: `sensor_msgs/msg/Image` or
//! `CompressedImage` colour, registered depth (`16UC1` millimetres or `32FC1` metres, raw or
//! PNG-compressed), `sensor_msgs/msg/CameraInfo` with its distortion. Topics are detected from
//! the usual driver names (RealSense `.../color/image_raw`, `.../aligned_depth_to_color/image_raw`,
//! `.../color/camera_info`; Azure Kinect `/rgb/image_raw`, `/depth_to_rgb/image_raw`,
//! `/rgb/camera_info`) or given explicitly; when that is not enough, the error lists the topics.
//! The frame nearest to `--at` seconds after the bag's start is imported with
//! [`crate::capture`] (TF is not needed: the table plane defines the world frame).

use crate::capture::{self, CameraModel, CaptureError, CaptureReport, Distortion};
use crate::scene::ros::{self, CameraInfo, Header, Image};
use crate::scene::Scene;
use serde::Deserialize;
use std::collections::BTreeMap;

/// `sensor_msgs/msg/CompressedImage`.
#[derive(Debug, Clone, Deserialize)]
pub struct CompressedImage {
    pub header: Header,
    #[serde(deserialize_with = "crate::scene::ros::cdr_string")]
    pub format: String,
    #[serde(with = "crate::scene::ros::serde_bytes_vec")]
    pub data: Vec<u8>,
}

#[derive(Debug, thiserror::Error)]
pub enum BagError {
    #[error("{path}: not a readable MCAP file: {detail}")]
    Mcap { path: String, detail: String },
    #[error("{path}: cannot tell which topic holds the {what}; pass {flag} TOPIC. Topics in the bag:\n{listing}")]
    Ambiguous {
        path: String,
        what: &'static str,
        flag: &'static str,
        listing: String,
    },
    #[error("{path}: topic {topic}: {source}")]
    BadMessage {
        path: String,
        topic: String,
        source: MessageError,
    },
    #[error(transparent)]
    Capture(#[from] CaptureError),
}

/// What is wrong with one message of the chosen topics.
#[derive(Debug, thiserror::Error)]
pub enum MessageError {
    #[error("{0}")]
    Cdr(#[from] cdr::Error),
    #[error("camera_info has a zero size or focal length")]
    NoIntrinsics,
    #[error(transparent)]
    Distortion(#[from] capture::DistortionError),
    #[error(transparent)]
    Compressed(#[from] CaptureError),
    #[error("{len} bytes for a {width}x{height} {encoding} image")]
    Short {
        len: usize,
        width: usize,
        height: usize,
        encoding: String,
    },
    #[error("colour encoding '{0}' is not supported (rgb8, bgr8, rgba8, bgra8, mono8)")]
    ColorEncoding(String),
    #[error("depth encoding '{0}' is not supported (16UC1 millimetres, 32FC1 metres)")]
    DepthEncoding(String),
    #[error("depth frames of different sizes ({}x{} and {}x{}) cannot be fused; use --frames 1", first.0, first.1, other.0, other.1)]
    UnequalFrames {
        first: (u32, u32),
        other: (u32, u32),
    },
}

/// A topic of the bag: name, message type, count.
#[derive(Debug, Clone, PartialEq)]
pub struct TopicInfo {
    pub topic: String,
    pub schema: String,
    pub messages: usize,
}

/// Topic choices (None: detect).
#[derive(Debug, Clone, Default)]
pub struct TopicChoice {
    pub color: Option<String>,
    pub depth: Option<String>,
    pub info: Option<String>,
}

struct Msg {
    schema: String,
    data: Vec<u8>,
}

/// Where a bag's messages are: pass one of the import, which keeps each topic's schema and log
/// times but no payload (a few bytes per message), so a bag of many GiB is indexed in a bounded
/// footprint and only the few messages the import needs are read in pass two.
#[derive(Debug, Clone, Default)]
pub struct BagIndex {
    /// Per topic (sorted by name): its schema name and every message's log time, in file order.
    topics: BTreeMap<String, (String, Vec<u64>)>,
}

impl BagIndex {
    /// Indexes MCAP messages streamed from `source` (a file of `file_len` bytes).
    pub fn read<R: std::io::Read>(
        source: R,
        file_len: u64,
        path: &str,
    ) -> Result<BagIndex, BagError> {
        let mut index = BagIndex::default();
        // Log times only: no message's payload is copied in this pass.
        for m in crate::scene::mcap_messages_from(source, file_len).without_payloads() {
            let m = m.map_err(|e| mcap_error(path, e))?;
            let entry = index
                .topics
                .entry(m.channel.topic.clone())
                .or_insert_with(|| {
                    let schema = m.channel.schema.as_ref().map(|s| s.name.clone());
                    (schema.unwrap_or_default(), Vec::new())
                });
            entry.1.push(m.log_time);
        }
        Ok(index)
    }

    /// Indexes a file (see [`Self::read`]).
    pub fn of_file(path: &std::path::Path) -> Result<BagIndex, BagError> {
        let (file, len) = open(path)?;
        BagIndex::read(file, len, &path.display().to_string())
    }

    /// Whether the file is a bag rather than a sport-viz scene file: no `/sport/scene` topic,
    /// and some `sensor_msgs/msg/*` message.
    pub fn is_bag(&self) -> bool {
        !self.topics.contains_key(crate::scene::topics::SCENE)
            && self
                .topics
                .values()
                .any(|(schema, _)| schema.starts_with("sensor_msgs/msg/"))
    }

    /// Every topic with its message type and count.
    pub fn topics(&self) -> Vec<TopicInfo> {
        self.topics
            .iter()
            .map(|(t, (schema, times))| TopicInfo {
                topic: t.clone(),
                schema: schema.clone(),
                messages: times.len(),
            })
            .collect()
    }
}

fn mcap_error(path: &str, e: mcap::McapError) -> BagError {
    BagError::Mcap {
        path: path.into(),
        detail: e.to_string(),
    }
}

fn open(path: &std::path::Path) -> Result<(std::io::BufReader<std::fs::File>, u64), BagError> {
    let io = |e: std::io::Error| BagError::Mcap {
        path: path.display().to_string(),
        detail: e.to_string(),
    };
    let file = std::fs::File::open(path).map_err(io)?;
    let len = file.metadata().map_err(io)?.len();
    Ok((std::io::BufReader::new(file), len))
}

fn listing(topics: &[TopicInfo]) -> String {
    topics
        .iter()
        .map(|t| format!("  {} ({}, {} messages)", t.topic, t.schema, t.messages))
        .collect::<Vec<_>>()
        .join("\n")
}

fn pick(
    path: &str,
    topics: &[TopicInfo],
    given: &Option<String>,
    schemas: &[&str],
    suffixes: &[&str],
    what: &'static str,
    flag: &'static str,
) -> Result<String, BagError> {
    let ambiguous = || BagError::Ambiguous {
        path: path.into(),
        what,
        flag,
        listing: listing(topics),
    };
    if let Some(t) = given {
        return topics
            .iter()
            .find(|x| &x.topic == t)
            .map(|x| x.topic.clone())
            .ok_or_else(ambiguous);
    }
    // A colour stream is never a depth one (".../aligned_depth_to_color/image_raw").
    let typed: Vec<&TopicInfo> = topics
        .iter()
        .filter(|t| schemas.contains(&t.schema.as_str()))
        .filter(|t| flag != "--color-topic" || !t.topic.contains("depth"))
        .collect();
    for suffix in suffixes {
        // Whole path components only.
        let hits: Vec<&&TopicInfo> = typed
            .iter()
            .filter(|t| t.topic == *suffix || t.topic.ends_with(&format!("/{suffix}")))
            .collect();
        if hits.len() == 1 {
            return Ok(hits[0].topic.clone());
        }
        if hits.len() > 1 {
            return Err(ambiguous());
        }
    }
    Err(ambiguous())
}

const IMAGE: &str = "sensor_msgs/msg/Image";
const COMPRESSED: &str = "sensor_msgs/msg/CompressedImage";
const INFO: &str = "sensor_msgs/msg/CameraInfo";

/// Reads the frame nearest to `at_secs` after the start (default: the first colour frame)
/// from a bag in memory (see [`scene_from_bag_file`]).
pub fn scene_from_bag(
    bytes: &[u8],
    path: &str,
    choice: &TopicChoice,
    at_secs: Option<f64>,
    depth_frames: usize,
) -> Result<(Scene, CaptureReport, [String; 3]), BagError> {
    let len = bytes.len() as u64;
    let index = BagIndex::read(bytes, len, path)?;
    scene_from_indexed_bag(
        &index,
        || Ok((bytes, len)),
        path,
        choice,
        at_secs,
        depth_frames,
    )
}

/// [`scene_from_bag`] streamed from a file indexed by [`BagIndex::of_file`]: the file is read
/// twice (index, then the chosen messages) and never held whole.
pub fn scene_from_bag_file(
    index: &BagIndex,
    file: &std::path::Path,
    choice: &TopicChoice,
    at_secs: Option<f64>,
    depth_frames: usize,
) -> Result<(Scene, CaptureReport, [String; 3]), BagError> {
    let path = file.display().to_string();
    scene_from_indexed_bag(index, || open(file), &path, choice, at_secs, depth_frames)
}

fn scene_from_indexed_bag<R: std::io::Read>(
    index: &BagIndex,
    reopen: impl FnOnce() -> Result<(R, u64), BagError>,
    path: &str,
    choice: &TopicChoice,
    at_secs: Option<f64>,
    depth_frames: usize,
) -> Result<(Scene, CaptureReport, [String; 3]), BagError> {
    let topics = index.topics();
    let color = pick(
        path,
        &topics,
        &choice.color,
        &[IMAGE, COMPRESSED],
        &[
            "color/image_raw",
            "rgb/image_raw",
            "color/image_raw/compressed",
            "rgb/image_raw/compressed",
            "color/image_rect_color",
            "image_raw",
        ],
        "colour image",
        "--color-topic",
    )?;
    let depth = pick(
        path,
        &topics,
        &choice.depth,
        &[IMAGE, COMPRESSED],
        &[
            "aligned_depth_to_color/image_raw",
            "depth_to_rgb/image_raw",
            "aligned_depth_to_color/image_raw/compressedDepth",
            "depth_to_rgb/image_raw/compressedDepth",
            "depth/image_raw",
        ],
        "registered depth image",
        "--depth-topic",
    )?;
    let info = pick(
        path,
        &topics,
        &choice.info,
        &[INFO],
        &["color/camera_info", "rgb/camera_info", "camera_info"],
        "colour camera_info",
        "--info-topic",
    )?;
    let times = |t: &str| -> &[u64] { index.topics.get(t).map_or(&[], |(_, v)| v.as_slice()) };
    let start = index
        .topics
        .values()
        .flat_map(|(_, v)| v.iter().copied())
        .min()
        .unwrap_or(0);
    let target = match at_secs {
        Some(s) => start + (s.max(0.0) * 1e9) as u64,
        None => times(&color).first().copied().unwrap_or(0),
    };
    // The messages the import reads, by topic and index in the topic: the nearest colour and
    // camera_info, and the `depth_frames` nearest depth messages (nearest first; ties: the
    // earlier message).
    let nearest = |t: &str, n: usize| -> Vec<usize> {
        let mut order: Vec<usize> = (0..times(t).len()).collect();
        order.sort_by_key(|&i| times(t)[i].abs_diff(target));
        order.truncate(n);
        order
    };
    let wanted: BTreeMap<&str, Vec<usize>> = [
        (info.as_str(), nearest(&info, 1)),
        (color.as_str(), nearest(&color, 1)),
        (depth.as_str(), nearest(&depth, depth_frames.max(1))),
    ]
    .into_iter()
    .collect();
    let mut read: BTreeMap<(String, usize), Msg> = BTreeMap::new();
    let mut seen: BTreeMap<String, usize> = BTreeMap::new();
    let (source, len) = reopen()?;
    for m in crate::scene::mcap_messages_from(source, len) {
        let m = m.map_err(|e| mcap_error(path, e))?;
        let k = seen.entry(m.channel.topic.clone()).or_default();
        let i = *k;
        *k += 1;
        if wanted
            .get(m.channel.topic.as_str())
            .is_some_and(|w| w.contains(&i))
        {
            read.insert(
                (m.channel.topic.clone(), i),
                Msg {
                    schema: index
                        .topics
                        .get(&m.channel.topic)
                        .map(|t| t.0.clone())
                        .unwrap_or_default(),
                    data: m.data.into_owned(),
                },
            );
        }
    }
    let changed = || BagError::Mcap {
        path: path.into(),
        detail: "the file changed while it was read (its messages differ from the first pass)"
            .into(),
    };
    let take = |t: &str, i: Option<&usize>| {
        i.and_then(|&i| read.get(&(t.to_string(), i)))
            .ok_or_else(changed)
    };
    let bad = |topic: &str, source: MessageError| BagError::BadMessage {
        path: path.into(),
        topic: topic.into(),
        source,
    };

    let info_msg: CameraInfo = ros::decode(&take(&info, wanted[info.as_str()].first())?.data)
        .map_err(|e| bad(&info, e.into()))?;
    let cam = camera_model(&info_msg).map_err(|d| bad(&info, d))?;
    let (cw, ch, rgb) =
        decode_color(take(&color, wanted[color.as_str()].first())?).map_err(|d| bad(&color, d))?;
    // The depth messages nearest the target time, fused by a per-pixel median.
    let mut decoded = Vec::new();
    for &i in &wanted[depth.as_str()] {
        decoded.push(decode_depth(take(&depth, Some(&i))?).map_err(|d| bad(&depth, d))?);
    }
    let (dw, dh) = (decoded[0].0, decoded[0].1);
    if let Some((w, h, _)) = decoded.iter().find(|(w, h, _)| (*w, *h) != (dw, dh)) {
        return Err(bad(
            &depth,
            MessageError::UnequalFrames {
                first: (dw, dh),
                other: (*w, *h),
            },
        ));
    }
    let frames: Vec<Vec<f32>> = decoded.into_iter().map(|(_, _, d)| d).collect();
    let depth_m = capture::fuse_depth(&frames);
    capture::check_frame(&cam, (cw, ch), (dw, dh), &depth_m)?;
    let k = cam.intrinsics;
    let rgb = capture::undistort(&cam, &rgb, 3, 0u8);
    let depth_m = capture::undistort(&cam, &depth_m, 1, f32::NAN);
    let name = std::path::Path::new(path)
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "bag".into());
    let (scene, report) = capture::scene_from_frame(&name, k, rgb, depth_m, 0)?;
    Ok((scene, report, [color, depth, info]))
}

fn camera_model(info: &CameraInfo) -> Result<CameraModel, MessageError> {
    Ok(CameraModel {
        intrinsics: info.intrinsics().ok_or(MessageError::NoIntrinsics)?,
        distortion: Distortion::from_coefficients(&info.distortion_model, &info.d)?,
    })
}

/// Image bytes of a raw or compressed message (PNG/JPEG inside CompressedImage).
fn image_payload(m: &Msg) -> Result<Result<Image, Vec<u8>>, MessageError> {
    if m.schema == COMPRESSED {
        let c: CompressedImage = ros::decode(&m.data)?;
        // compressedDepth prefixes the PNG with a 12-byte config header.
        let png_at = c.data.windows(8).position(|w| w == b"\x89PNG\r\n\x1a\n");
        let payload = match png_at {
            Some(i) => c.data[i..].to_vec(),
            None => c.data,
        };
        return Ok(Err(payload));
    }
    Ok(Ok(ros::decode::<Image>(&m.data)?))
}

/// A raw image's pixels in row-major order, `bytes_per_pixel` bytes each, honouring the row
/// stride (rows may be padded); an error when the buffer is shorter than the header says.
fn pixels(
    img: &Image,
    bytes_per_pixel: usize,
) -> Result<impl Iterator<Item = &[u8]>, MessageError> {
    let (w, h) = (img.width as usize, img.height as usize);
    let row = w.checked_mul(bytes_per_pixel);
    let step = row.map(|r| (img.step as usize).max(r));
    // Checked: a header's width, height and step are anyone's numbers.
    if step
        .and_then(|s| s.checked_mul(h))
        .is_none_or(|need| img.data.len() < need)
    {
        return Err(MessageError::Short {
            len: img.data.len(),
            width: w,
            height: h,
            encoding: img.encoding.clone(),
        });
    }
    let step = step.unwrap_or(0);
    Ok((0..h).flat_map(move |row| {
        let line = &img.data[row * step..row * step + w * bytes_per_pixel];
        line.chunks_exact(bytes_per_pixel)
    }))
}

fn decode_color(m: &Msg) -> Result<(u32, u32, Vec<u8>), MessageError> {
    match image_payload(m)? {
        Err(compressed) => Ok(capture::decode_color(
            std::path::Path::new("compressed image"),
            &compressed,
        )?),
        Ok(img) => {
            let ch = match img.encoding.as_str() {
                "rgb8" | "bgr8" => 3,
                "rgba8" | "bgra8" => 4,
                "mono8" => 1,
                e => return Err(MessageError::ColorEncoding(e.to_string())),
            };
            let bgr = img.encoding.starts_with("bgr");
            // After `pixels` checked that the buffer holds that many (the header is anyone's).
            let pixels = pixels(&img, ch)?;
            let mut out = Vec::with_capacity(img.width as usize * img.height as usize * 3);
            for px in pixels {
                let (r, g, b) = match ch {
                    1 => (px[0], px[0], px[0]),
                    _ if bgr => (px[2], px[1], px[0]),
                    _ => (px[0], px[1], px[2]),
                };
                out.extend_from_slice(&[r, g, b]);
            }
            Ok((img.width, img.height, out))
        }
    }
}

fn decode_depth(m: &Msg) -> Result<(u32, u32, Vec<f32>), MessageError> {
    match image_payload(m)? {
        Err(compressed) => Ok(capture::decode_depth(
            std::path::Path::new("compressed depth"),
            &compressed,
            0.001,
        )?),
        Ok(img) => {
            let (bytes_per, metres): (usize, fn(&[u8], bool) -> f32) = match img.encoding.as_str() {
                "16UC1" | "mono16" => (2, |b, be| {
                    let v = if be {
                        u16::from_be_bytes([b[0], b[1]])
                    } else {
                        u16::from_le_bytes([b[0], b[1]])
                    };
                    v as f32 * 0.001
                }),
                "32FC1" => (4, |b, be| {
                    let a = [b[0], b[1], b[2], b[3]];
                    if be {
                        f32::from_be_bytes(a)
                    } else {
                        f32::from_le_bytes(a)
                    }
                }),
                e => return Err(MessageError::DepthEncoding(e.to_string())),
            };
            let be = img.is_bigendian != 0;
            let pixels = pixels(&img, bytes_per)?;
            let mut out = Vec::with_capacity(img.width as usize * img.height as usize);
            for px in pixels {
                let v = metres(px, be);
                out.push(if v.is_finite() && v > 0.0 {
                    v
                } else {
                    f32::NAN
                });
            }
            Ok((img.width, img.height, out))
        }
    }
}
