//! A model served live from its own process (`--model tcp://HOST:PORT`), e.g. a PyTorch
//! checkpoint by `training/sport_train/serve.py`, with no export. Protocol version 1
//! (docs/model-server.md): plain TCP, each message a little-endian u32 header length, a JSON
//! header, then the raw little-endian bytes of the arrays the header lists. Chosen over
//! websockets or gRPC because neither side needs a package for it (Python's `socket` + numpy,
//! Rust's `std::net`) and a step costs one small write and read on loopback.
//!
//! The client says `hello` and reads the server's kind and `sport.*` metadata (what an exported
//! graph carries); per scene it sends `encode` with the encoder graph's inputs, per diffusion
//! step `denoise` with the poses and t, and reads `eps`. Every answer is checked: its type,
//! every array's dtype and shape, and a deadline ([`ServedModel::timeout`]); a server that
//! sends garbage, stalls or goes away is a [`ModelError`] naming it.

use super::ModelError;
use std::collections::BTreeMap;
use std::io::{Read, Write};
use std::net::TcpStream;
use std::time::Duration;

pub const PROTOCOL: &str = "sport-viz-model";
pub const VERSION: u64 = 1;
/// The longest header or array a server may send (a scene's arrays are kilobytes).
const MAX_MESSAGE_BYTES: usize = 256 << 20;

/// Whether `--model` names a served model rather than a folder.
pub fn is_url(model: &str) -> bool {
    model.starts_with("tcp://")
}

/// What a server answers: each denoising step (`diffusion`) or whole scored samples
/// (`sampler`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ServedKind {
    Diffusion,
    Sampler,
}

/// An array of a message: name, shape and little-endian contents.
#[derive(Debug, Clone, PartialEq)]
pub enum Array {
    F32(Vec<f32>),
    I64(Vec<i64>),
}

/// A connection to a model server.
pub struct ServedModel {
    url: String,
    stream: TcpStream,
    /// The server's `sport.*` metadata.
    pub metadata: BTreeMap<String, String>,
    /// The server's name for its model (shown in the recording).
    pub name: String,
    pub kind: ServedKind,
    next_scene: u64,
    /// The network's own time over every `denoise` answer, as the server reports it
    /// (`compute_secs`), and the calls: what the transport adds is the rest of the wall time.
    pub compute_secs: f64,
    pub denoise_calls: u64,
}

impl ServedModel {
    /// How long one answer may take (the first denoiser call of a cold PyTorch model is the
    /// slowest); `SPORT_VIZ_SERVER_TIMEOUT_SECS` overrides it.
    pub fn timeout() -> Duration {
        let secs = std::env::var("SPORT_VIZ_SERVER_TIMEOUT_SECS")
            .ok()
            .and_then(|s| s.parse::<f64>().ok())
            .filter(|s| s.is_finite() && *s > 0.0)
            .unwrap_or(30.0);
        Duration::from_secs_f64(secs)
    }

    /// Connects to `tcp://host:port` and greets the server.
    pub fn connect(url: &str) -> Result<ServedModel, ModelError> {
        let addr = url
            .strip_prefix("tcp://")
            .unwrap_or(url)
            .trim_end_matches('/');
        let unreachable = |detail: String| {
            ModelError::Served {
            url: url.into(),
            detail: format!("{detail}; start the server first (python -m sport_train.serve --checkpoint MODEL.pt --port PORT, in training/)"),
        }
        };
        use std::net::ToSocketAddrs;
        let addrs: Vec<_> = addr
            .to_socket_addrs()
            .map_err(|e| unreachable(format!("'{addr}' is not HOST:PORT ({e})")))?
            .collect();
        let stream = addrs
            .iter()
            .find_map(|a| TcpStream::connect_timeout(a, Duration::from_secs(3)).ok())
            .ok_or_else(|| unreachable("nothing is listening there".into()))?;
        let _ = stream.set_nodelay(true);
        stream
            .set_read_timeout(Some(Self::timeout()))
            .and_then(|_| stream.set_write_timeout(Some(Self::timeout())))
            .map_err(|e| unreachable(e.to_string()))?;
        let mut served = ServedModel {
            url: url.into(),
            stream,
            metadata: BTreeMap::new(),
            name: String::new(),
            kind: ServedKind::Diffusion,
            next_scene: 1,
            compute_secs: 0.0,
            denoise_calls: 0,
        };
        let (header, _) = served.call(
            serde_json::json!({"type": "hello", "protocol": PROTOCOL, "version": VERSION}),
            &[],
            "hello",
        )?;
        if header["version"].as_u64() != Some(VERSION) {
            return Err(served.bad(format!(
                "it speaks protocol version {}, this sport-viz speaks {VERSION}",
                header["version"]
            )));
        }
        served.kind = match header["kind"].as_str() {
            Some("diffusion") => ServedKind::Diffusion,
            Some("sampler") => ServedKind::Sampler,
            other => {
                return Err(served.bad(format!(
                "it serves a '{}' model; this sport-viz runs kinds \"diffusion\" and \"sampler\"",
                other.unwrap_or("?")
            )))
            }
        };
        served.metadata = header["metadata"]
            .as_object()
            .map(|m| {
                m.iter()
                    .filter_map(|(k, v)| v.as_str().map(|s| (k.clone(), s.to_string())))
                    .collect()
            })
            .unwrap_or_default();
        served.name = header["name"].as_str().unwrap_or("").to_string();
        Ok(served)
    }

    pub fn url(&self) -> &str {
        &self.url
    }

    fn bad(&self, detail: String) -> ModelError {
        ModelError::Served {
            url: self.url.clone(),
            detail,
        }
    }

    /// Sends the encoder inputs of one scene; returns the scene's id on the server and its
    /// context length.
    pub fn encode(
        &mut self,
        arrays: &[(&str, Vec<usize>, Array)],
    ) -> Result<(u64, usize), ModelError> {
        let id = self.next_scene;
        self.next_scene += 1;
        let (header, _) = self.call(
            serde_json::json!({"type": "encode", "scene": id}),
            arrays,
            "encoded",
        )?;
        let n = header["context_len"]
            .as_u64()
            .ok_or_else(|| self.bad("its 'encoded' answer lacks context_len".into()))?;
        Ok((id, n as usize))
    }

    /// One denoiser call for scene `id`: `poses` is [b, o, 9]; returns eps, checked [b, o, 9].
    pub fn denoise(
        &mut self,
        id: u64,
        object_type: &[i64],
        poses: &[f32],
        t: &[i64],
        (b, o): (usize, usize),
    ) -> Result<Vec<f32>, ModelError> {
        let (header, mut arrays) = self.call(
            serde_json::json!({"type": "denoise", "scene": id}),
            &[
                ("object_type", vec![b, o], Array::I64(object_type.to_vec())),
                ("poses", vec![b, o, 9], Array::F32(poses.to_vec())),
                ("t", vec![b], Array::I64(t.to_vec())),
            ],
            "eps",
        )?;
        self.denoise_calls += 1;
        self.compute_secs += header["compute_secs"].as_f64().unwrap_or(0.0);
        match arrays.remove("eps") {
            Some((shape, Array::F32(eps))) if shape == [b, o, 9] => Ok(eps),
            Some((shape, _)) => Err(self.bad(format!(
                "its 'eps' is {shape:?} (or not float32), expected [{b}, {o}, 9] float32"
            ))),
            None => Err(self.bad("its answer to 'denoise' has no 'eps' array".into())),
        }
    }

    /// A sampler server's `samples` whole samples for scene `id`: `poses` [1, o, 9] holds every
    /// slot's fixed pose, `noised` the slots it samples. Returns the samples [samples, k, 9]
    /// (k = noised slots) and their scores, both checked.
    pub fn sample(
        &mut self,
        id: u64,
        (object_type, poses, noised): (&[i64], &[f32], &[i64]),
        o: usize,
        samples: usize,
        seed: u64,
    ) -> Result<(Vec<f32>, Vec<f32>), ModelError> {
        let k = noised.len();
        let (_, mut arrays) = self.call(
            serde_json::json!({"type": "sample", "scene": id, "samples": samples, "seed": seed}),
            &[
                ("object_type", vec![1, o], Array::I64(object_type.to_vec())),
                ("poses", vec![1, o, 9], Array::F32(poses.to_vec())),
                ("noised", vec![k], Array::I64(noised.to_vec())),
            ],
            "samples",
        )?;
        let out = match arrays.remove("poses") {
            Some((shape, Array::F32(p))) if shape == [samples, k, 9] => p,
            Some((shape, _)) => {
                return Err(self.bad(format!(
                "its 'poses' is {shape:?} (or not float32), expected [{samples}, {k}, 9] float32"
            )))
            }
            None => return Err(self.bad("its answer to 'sample' has no 'poses' array".into())),
        };
        let scores = match arrays.remove("scores") {
            Some((shape, Array::F32(s))) if shape == [samples] => s,
            Some((shape, _)) => {
                return Err(self.bad(format!(
                    "its 'scores' is {shape:?} (or not float32), expected [{samples}] float32"
                )))
            }
            None => vec![f32::NAN; samples],
        };
        Ok((out, scores))
    }

    /// Sends one message and reads the answer, which must be of type `want`.
    fn call(
        &mut self,
        header: serde_json::Value,
        arrays: &[(&str, Vec<usize>, Array)],
        want: &str,
    ) -> Result<(serde_json::Value, BTreeMap<String, (Vec<usize>, Array)>), ModelError> {
        let sent = header["type"].as_str().unwrap_or("?").to_string();
        let bytes = encode_message(header, arrays);
        self.stream
            .write_all(&bytes)
            .map_err(|e| self.io_error(&sent, e))?;
        let (answer, arrays) = self.read_message(&sent)?;
        match answer["type"].as_str() {
            Some(t) if t == want => Ok((answer, arrays)),
            Some("error") => Err(self.bad(format!(
                "it answered '{sent}' with an error: {}",
                answer["message"].as_str().unwrap_or("(no message)")
            ))),
            other => Err(self.bad(format!(
                "it answered '{sent}' with '{}', expected '{want}'",
                other.unwrap_or("(no type)")
            ))),
        }
    }

    fn io_error(&self, during: &str, e: std::io::Error) -> ModelError {
        let detail = match e.kind() {
            std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut => format!(
                "no answer to '{during}' within {:.0} s (set SPORT_VIZ_SERVER_TIMEOUT_SECS for a slower model)",
                Self::timeout().as_secs_f64()
            ),
            std::io::ErrorKind::UnexpectedEof
            | std::io::ErrorKind::ConnectionReset
            | std::io::ErrorKind::BrokenPipe => {
                format!("it closed the connection during '{during}' (did the server crash? see its log)")
            }
            _ => format!("'{during}': {e}"),
        };
        self.bad(detail)
    }

    fn read_message(
        &mut self,
        during: &str,
    ) -> Result<(serde_json::Value, BTreeMap<String, (Vec<usize>, Array)>), ModelError> {
        let mut len = [0u8; 4];
        self.stream
            .read_exact(&mut len)
            .map_err(|e| self.io_error(during, e))?;
        let n = u32::from_le_bytes(len) as usize;
        if n > MAX_MESSAGE_BYTES {
            return Err(self.bad(format!("its header claims {n} bytes")));
        }
        let mut buf = vec![0u8; n];
        self.stream
            .read_exact(&mut buf)
            .map_err(|e| self.io_error(during, e))?;
        let header: serde_json::Value = serde_json::from_slice(&buf)
            .map_err(|e| self.bad(format!("its header is not JSON: {e}")))?;
        let mut arrays = BTreeMap::new();
        for a in header["arrays"].as_array().cloned().unwrap_or_default() {
            let name = a["name"].as_str().unwrap_or("").to_string();
            let shape: Vec<usize> = a["shape"]
                .as_array()
                .map(|d| {
                    d.iter()
                        .filter_map(|x| x.as_u64())
                        .map(|x| x as usize)
                        .collect()
                })
                .unwrap_or_default();
            let count = shape
                .iter()
                .try_fold(1usize, |acc, d| acc.checked_mul(*d))
                .filter(|c| c.saturating_mul(8) <= MAX_MESSAGE_BYTES)
                .ok_or_else(|| self.bad(format!("its array '{name}' claims shape {shape:?}")))?;
            let width = match a["dtype"].as_str() {
                Some("float32") => 4,
                Some("int64") => 8,
                other => {
                    return Err(self.bad(format!(
                        "its array '{name}' has dtype {other:?}, expected float32 or int64"
                    )))
                }
            };
            let mut raw = vec![0u8; count * width];
            self.stream
                .read_exact(&mut raw)
                .map_err(|e| self.io_error(during, e))?;
            let array = if width == 4 {
                Array::F32(
                    raw.chunks_exact(4)
                        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                        .collect(),
                )
            } else {
                Array::I64(
                    raw.chunks_exact(8)
                        .map(|c| i64::from_le_bytes(c.try_into().unwrap_or([0; 8])))
                        .collect(),
                )
            };
            arrays.insert(name, (shape, array));
        }
        Ok((header, arrays))
    }
}

/// One message's bytes: header length, header (with the array list added), array bytes.
pub fn encode_message(
    mut header: serde_json::Value,
    arrays: &[(&str, Vec<usize>, Array)],
) -> Vec<u8> {
    let list: Vec<serde_json::Value> = arrays
        .iter()
        .map(|(name, shape, a)| {
            serde_json::json!({
                "name": name,
                "dtype": match a { Array::F32(_) => "float32", Array::I64(_) => "int64" },
                "shape": shape,
            })
        })
        .collect();
    header["arrays"] = serde_json::Value::Array(list);
    let h = header.to_string().into_bytes();
    let mut out = Vec::with_capacity(4 + h.len());
    out.extend_from_slice(&(h.len() as u32).to_le_bytes());
    out.extend_from_slice(&h);
    for (_, _, a) in arrays {
        match a {
            Array::F32(v) => v
                .iter()
                .for_each(|x| out.extend_from_slice(&x.to_le_bytes())),
            Array::I64(v) => v
                .iter()
                .for_each(|x| out.extend_from_slice(&x.to_le_bytes())),
        }
    }
    out
}
