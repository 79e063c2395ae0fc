//! Entry points of the fuzz targets (`fuzz/fuzz_targets/*.rs`, run with `cargo +nightly fuzz`)
//! and of the test that replays their committed corpora on stable (`tests/fuzz_corpora.rs`), so
//! CI keeps every finding fixed. Each takes arbitrary bytes and must return: any error is a
//! correct answer; a panic, a hang or an unbounded allocation is a finding.
//!
//! The `*_structured` modes keep the MCAP container valid (the scene file's own channels and
//! schemas) and mutate what is inside, where random bytes would rarely get past the container.

use crate::scene::{read_scene_bytes, write_scene_bytes, Scene};
use std::path::Path;
use std::sync::OnceLock;

/// A fuzz target's entry point.
pub type Target = fn(&[u8]);

/// Every target by name (the fuzz crate's targets and the corpus folders are named so).
pub const TARGETS: &[(&str, Target)] = &[
    ("scene_file", scene_file),
    ("bag", bag),
    ("rgbd", rgbd),
    ("instruction", instruction),
    ("shard", shard),
    ("model_metadata", model_metadata),
];

/// Decisions read off the fuzzer's bytes (what `arbitrary::Unstructured` does, without the
/// dependency): every read succeeds, with zeros once the bytes run out.
struct Choices<'a>(&'a [u8]);

impl<'a> Choices<'a> {
    fn byte(&mut self) -> u8 {
        match self.0.split_first() {
            Some((b, rest)) => {
                self.0 = rest;
                *b
            }
            None => 0,
        }
    }
    fn u16(&mut self) -> u16 {
        u16::from_le_bytes([self.byte(), self.byte()])
    }
    /// A slice of up to `max` bytes, its length read first.
    fn slice(&mut self, max: usize) -> &'a [u8] {
        let n = (self.u16() as usize).min(max).min(self.0.len());
        let (s, rest) = self.0.split_at(n);
        self.0 = rest;
        s
    }
    fn rest(&mut self) -> &'a [u8] {
        std::mem::take(&mut self.0)
    }
}

/// A small valid scene (two objects, 16x16 images): the seed the structured modes mutate.
fn seed_scene() -> &'static Scene {
    static SCENE: OnceLock<Scene> = OnceLock::new();
    SCENE.get_or_init(|| {
        crate::sim::generate(
            &crate::sim::SceneConfig::default()
                .seed(1)
                .object_count(2)
                .image_size(16, 16),
        )
        .expect("the built-in seed scene generates")
    })
}

/// One message of the seed scene file: topic, schema (name, encoding, text), message encoding,
/// payload.
type SeedMessage = (String, (String, String, Vec<u8>), String, Vec<u8>);

fn seed_messages() -> &'static [SeedMessage] {
    static MESSAGES: OnceLock<Vec<SeedMessage>> = OnceLock::new();
    MESSAGES.get_or_init(|| {
        let bytes = write_scene_bytes(seed_scene()).expect("the seed scene writes");
        crate::scene::mcap_messages(&bytes)
            .filter_map(Result::ok)
            .map(|m| {
                let schema = m
                    .channel
                    .schema
                    .as_ref()
                    .map(|s| (s.name.clone(), s.encoding.clone(), s.data.to_vec()))
                    .unwrap_or_default();
                (
                    m.channel.topic.clone(),
                    schema,
                    m.channel.message_encoding.clone(),
                    m.data.to_vec(),
                )
            })
            .collect()
    })
}

/// A valid MCAP container with the seed scene's channels, each message kept, replaced,
/// truncated, bit-flipped, dropped or repeated as the bytes decide.
fn structured_mcap(c: &mut Choices) -> Vec<u8> {
    let mut out = std::io::Cursor::new(Vec::new());
    let Ok(mut w) = mcap::WriteOptions::new()
        .compression(None)
        .profile("ros2")
        .create(&mut out)
    else {
        return Vec::new();
    };
    let meta = std::collections::BTreeMap::new();
    for (sequence, (topic, (name, encoding, text), message_encoding, payload)) in
        seed_messages().iter().enumerate()
    {
        let Ok(schema) = w.add_schema(name, encoding, text) else {
            continue;
        };
        let Ok(channel) = w.add_channel(schema, topic, message_encoding, &meta) else {
            continue;
        };
        let mut data = payload.clone();
        let (op, repeats) = (c.byte(), 1 + (c.byte() % 2) as usize);
        match op % 6 {
            0 => {}
            1 => data = c.slice(4096).to_vec(),
            2 => data.truncate(c.u16() as usize % (data.len() + 1)),
            3 => {
                for _ in 0..(1 + c.byte() % 8) {
                    let i = c.u16() as usize;
                    if let Some(b) = data.get_mut(i % payload.len().max(1)) {
                        *b ^= c.byte() | 1;
                    }
                }
            }
            4 => continue,
            _ => {
                // Overwrite from a position (lengths and counts inside the CDR message).
                let at = c.u16() as usize % (data.len() + 1);
                let patch = c.slice(64);
                for (i, b) in patch.iter().enumerate() {
                    match data.get_mut(at + i) {
                        Some(d) => *d = *b,
                        None => data.push(*b),
                    }
                }
            }
        }
        for r in 0..repeats {
            let header = mcap::records::MessageHeader {
                channel_id: channel,
                sequence: (sequence * 2 + r) as u32,
                log_time: r as u64 * 1_000_000,
                publish_time: 0,
            };
            let _ = w.write_to_known_channel(&header, &data);
        }
    }
    let _ = w.finish();
    drop(w);
    out.into_inner()
}

/// The scene file reader (MCAP + CDR + the JSON scene schema): raw bytes when the first byte
/// is odd, a valid container with mutated messages when it is even. A scene that reads must
/// write back.
pub fn scene_file(data: &[u8]) {
    let mut c = Choices(data);
    let bytes = if c.byte() % 2 == 1 {
        c.rest().to_vec()
    } else {
        structured_mcap(&mut c)
    };
    if let Ok(scene) = read_scene_bytes(&bytes, "fuzz.mcap") {
        let _ = write_scene_bytes(&scene);
    }
}

/// The ROS 2 bag reader: topic detection, `--at` and `--frames`, then the captured-frame import.
pub fn bag(data: &[u8]) {
    let mut c = Choices(data);
    let mode = c.byte();
    let at_secs = (mode & 2 != 0).then(|| c.byte() as f64 / 16.0);
    let frames = 1 + (c.byte() % 4) as usize;
    let choice = if mode & 4 != 0 {
        crate::capture::bag::TopicChoice {
            color: Some(String::from_utf8_lossy(c.slice(40)).into_owned()),
            depth: None,
            info: None,
        }
    } else {
        crate::capture::bag::TopicChoice::default()
    };
    let bytes = if mode % 2 == 1 {
        c.rest().to_vec()
    } else {
        structured_mcap(&mut c)
    };
    let _ = crate::capture::bag::scene_from_bag(&bytes, "fuzz.mcap", &choice, at_secs, frames);
}

/// The RGB-D readers (PNG/JPEG colour, PNG/npy depth, JSON/YAML intrinsics, masks and labels),
/// and a small decoded depth image through the whole import.
pub fn rgbd(data: &[u8]) {
    let mut c = Choices(data);
    let which = c.byte();
    let path = Path::new("fuzz");
    match which % 5 {
        0 => {
            let _ = crate::capture::decode_color(path, c.rest());
        }
        1 => {
            let _ = crate::capture::decode_depth(path, c.rest(), 0.001);
        }
        2 => {
            let _ = crate::capture::parse_intrinsics(path, &String::from_utf8_lossy(c.rest()));
        }
        3 => {
            let labels = String::from_utf8_lossy(c.slice(512)).into_owned();
            let with_labels = which & 8 != 0;
            let _ = crate::capture::decode_masks(
                path,
                c.rest(),
                with_labels.then_some((path, labels.as_str())),
            );
        }
        _ => {
            let Ok((w, h, depth)) = crate::capture::decode_depth(path, c.rest(), 0.001) else {
                return;
            };
            // Small frames only: the import's cost grows with the pixels, not the bytes.
            if w as usize * h as usize > 128 * 96 || w < 2 || h < 2 {
                return;
            }
            let k = crate::scene::Intrinsics::from_fov(w, h, 1.0);
            let rgb = vec![128u8; depth.len() * 3];
            let _ = crate::capture::scene_from_frame("fuzz", k, rgb, depth, 0);
        }
    }
}

/// The instruction parser and grounding, against a small fixed scene.
pub fn instruction(data: &[u8]) {
    let text = String::from_utf8_lossy(data);
    let _ = crate::language::parse(&text);
    let _ = crate::language::readings(&text);
    let scene = seed_scene();
    if let Ok(g) = crate::language::ground(scene, &text) {
        let _ = crate::language::canonical_command(scene, &g);
    }
    let _ = crate::language::ground_phrase(scene, &text);
}

/// The dataset shard reader (safetensors container, then its instance metadata).
pub fn shard(data: &[u8]) {
    let _ = crate::datagen::decode_shard(data, Path::new("fuzz.safetensors"));
}

/// A model folder's metadata (what `sport.*` keys the graph carries): a JSON object of strings,
/// else `key=value` lines.
pub fn model_metadata(data: &[u8]) {
    let map: std::collections::BTreeMap<String, String> = serde_json::from_slice(data)
        .unwrap_or_else(|_| {
            String::from_utf8_lossy(data)
                .lines()
                .filter_map(|l| l.split_once('='))
                .map(|(k, v)| (k.to_string(), v.to_string()))
                .collect()
        });
    let _ = crate::model::sport::ModelMeta::from_metadata(
        &|key| map.get(key).cloned(),
        Path::new("fuzz-model"),
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Replays the committed corpora (`fuzz/corpus/<target>`, minimised by `cargo fuzz cmin`)
    /// and every finding (`fuzz/regressions/<target>`, each fixed and named after its bug) on
    /// stable, in seconds: CI keeps every finding fixed. An input slower than 2 s is a finding.
    #[test]
    fn the_fuzz_corpora_and_findings_replay_without_a_panic_or_a_slow_input() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz");
        let mut replayed = 0;
        for (name, target) in TARGETS {
            let mut inputs = Vec::new();
            for folder in ["corpus", "regressions"] {
                if let Ok(entries) = std::fs::read_dir(root.join(folder).join(name)) {
                    inputs.extend(entries.filter_map(Result::ok).map(|e| e.path()));
                }
            }
            inputs.sort();
            assert!(!inputs.is_empty(), "no corpus for the fuzz target {name}");
            for input in inputs {
                let data = std::fs::read(&input).unwrap();
                let started = std::time::Instant::now();
                target(&data);
                let secs = started.elapsed().as_secs_f64();
                assert!(secs < 2.0, "{} took {secs:.1} s", input.display());
                replayed += 1;
            }
        }
        eprintln!("{replayed} fuzz inputs replayed");
    }

    fn regression(target: &str, name: &str) -> Vec<u8> {
        let p = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("fuzz/regressions")
            .join(target)
            .join(name);
        std::fs::read(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
    }

    /// Found by `scene_file`: a record inside a compressed chunk claimed 4e17 bytes, and the
    /// `mcap` crate's chunk reader reserved them (an abort, not an error).
    #[test]
    fn mcap_record_claiming_exabytes_is_an_error_not_an_allocation() {
        let data = regression("scene_file", "mcap-record-claiming-exabytes");
        scene_file(&data);
        let err = read_scene_bytes(&data[1..], "x.mcap")
            .unwrap_err()
            .to_string();
        assert!(err.contains("x.mcap"), "{err}");
    }

    /// Found by `bag`: a CDR string claiming 4 GiB in a CameraInfo header; `cdr` allocated and
    /// zeroed it before checking it against the 60-byte message (2 s per message).
    #[test]
    fn cdr_length_claiming_gigabytes_is_an_error_not_an_allocation() {
        let data = regression("bag", "cdr-string-claiming-gigabytes");
        let started = std::time::Instant::now();
        bag(&data);
        assert!(started.elapsed().as_secs_f64() < 0.5);
        // The same by hand: a Header whose frame_id claims u32::MAX bytes.
        let mut msg = vec![0, 1, 0, 0]; // CDR little-endian encapsulation
        msg.extend([0u8; 8]); // stamp
        msg.extend(u32::MAX.to_le_bytes());
        msg.extend(b"cam");
        let err = crate::scene::ros::decode::<crate::scene::ros::Header>(&msg);
        assert!(err.is_err());
    }

    /// Found by `bag`: a channel record whose topic string claimed 2.6 GB; `mcap::parse_record`
    /// reserved it before reading.
    #[test]
    fn mcap_string_claiming_gigabytes_is_an_error_not_an_allocation() {
        let data = regression("bag", "mcap-string-claiming-gigabytes");
        bag(&data);
        // By hand: a channel record whose topic claims 3 GB, in a valid container.
        let mut out = std::io::Cursor::new(Vec::new());
        {
            let mut w = mcap::WriteOptions::new()
                .compression(None)
                .create(&mut out)
                .unwrap();
            w.finish().unwrap();
        }
        let mut bytes = out.into_inner();
        let mut record = vec![mcap::records::op::CHANNEL];
        let body: Vec<u8> = [1u8, 0, 0, 0]
            .into_iter()
            .chain(3_000_000_000u32.to_le_bytes())
            .chain(*b"/topic")
            .collect();
        record.extend((body.len() as u64).to_le_bytes());
        record.extend(body);
        // After the 8 magic bytes and the header record.
        let header_len = 9 + u64::from_le_bytes(bytes[9..17].try_into().unwrap()) as usize;
        bytes.splice(8 + header_len..8 + header_len, record);
        let err = read_scene_bytes(&bytes, "x.mcap").unwrap_err().to_string();
        assert!(err.contains("length exceeds limit"), "{err}");
    }

    /// Found by `bag`: garbage intrinsics spread the table plane's inliers over kilometres, and
    /// the workspace grid (4096 x 4096 cells of 2 cm) took over 2 s to flood-fill.
    #[test]
    fn workspace_grid_of_16_million_cells_is_capped() {
        let data = regression("bag", "workspace-grid-of-16-million-cells");
        let started = std::time::Instant::now();
        bag(&data);
        assert!(started.elapsed().as_secs_f64() < 1.0);
        let far: Vec<[f32; 2]> = (0..2000)
            .map(|i| [(i % 40) as f32 * 2.0, (i / 40) as f32 * 2.0])
            .collect();
        if let Some(w) = crate::capture::segmentation::Workspace::from_inliers(&far) {
            assert!(w.cols <= crate::capture::segmentation::MAX_WORKSPACE_CELLS);
        }
    }

    /// Found by `bag`: a raw Image message whose header claimed 51 GB of pixels; the colour
    /// buffer was reserved before the data length was checked.
    #[test]
    fn image_header_claiming_gigabytes_of_pixels_is_an_error_not_an_allocation() {
        bag(&regression("bag", "image-header-claiming-gigabytes"));
    }

    /// Found by `rgbd`: a PNG header claiming 23,400 x 134,219,784 pixels made the decoder's
    /// buffer (476 GB) before any pixel was read.
    #[test]
    fn png_header_claiming_terabytes_is_an_error_not_an_allocation() {
        rgbd(&regression("rgbd", "png-header-claiming-terabytes"));
        // The same with a valid header (the fuzzer's build skips PNG checksums).
        let mut png_bytes = Vec::new();
        {
            let mut enc = png::Encoder::new(&mut png_bytes, 200_000, 100_000);
            enc.set_color(png::ColorType::Rgb);
            if let Ok(mut w) = enc.write_header() {
                let _ = w.write_chunk(png::chunk::IDAT, &[0x78, 0x9c, 0x03, 0x00]);
            }
        }
        let err = crate::capture::decode_color(Path::new("c.png"), &png_bytes)
            .unwrap_err()
            .to_string();
        assert!(err.contains("at most 8192x8192"), "{err}");
    }

    #[test]
    fn every_target_takes_empty_and_seed_inputs() {
        for (name, target) in TARGETS {
            for input in [&b""[..], b"\x00", b"\x01", &[0xff; 64]] {
                target(input);
            }
            eprintln!("{name}: ok");
        }
        // The unmutated structured container is the seed scene itself.
        let mut keep = Choices(&[]);
        let bytes = structured_mcap(&mut keep);
        assert!(read_scene_bytes(&bytes, "seed").is_ok());
    }
}
