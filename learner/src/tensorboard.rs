//! TensorBoard event files of a run (`RUN_DIR/tb/`): the scalars of `metrics.jsonl` under
//! Stable-Baselines3's tag names, step = environment steps.
//!
//! An event file is a sequence of TFRecords — `u64` length (little-endian), masked CRC32C of
//! those 8 bytes, the data, masked CRC32C of the data — each holding one `Event` protobuf:
//! `wall_time` (double, field 1), `step` (int64, field 2), and either `file_version` (string,
//! field 3, the first record: `brain.Event:2`) or `summary` (field 5) with repeated
//! `Summary.Value { tag (string, 1), simple_value (float, 2) }`. The messages are declared
//! with `prost`'s derive macros (no `protoc`, no generated code).
//!
//! Writing never fails the run: an I/O error is logged (the first one), counted, and the
//! writer stops writing ([`TbWriter::errors`]).

use std::fs::{File, OpenOptions};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

use prost::Message;

/// `file_version` of the first record, as TensorFlow writes it.
pub const FILE_VERSION: &str = "brain.Event:2";

/// The `tensorflow.Event` message (the fields a scalar log uses).
#[derive(Clone, PartialEq, prost::Message)]
pub struct Event {
    /// Seconds since the Unix epoch.
    #[prost(double, tag = "1")]
    pub wall_time: f64,
    /// Global step: environment steps.
    #[prost(int64, tag = "2")]
    pub step: i64,
    /// What the event holds.
    #[prost(oneof = "What", tags = "3, 5")]
    pub what: Option<What>,
}

/// The `what` oneof of [`Event`].
#[derive(Clone, PartialEq, prost::Oneof)]
pub enum What {
    /// The file's format version (first record).
    #[prost(string, tag = "3")]
    FileVersion(String),
    /// Scalar values.
    #[prost(message, tag = "5")]
    Summary(Summary),
}

/// The `tensorflow.Summary` message.
#[derive(Clone, PartialEq, prost::Message)]
pub struct Summary {
    /// One entry per scalar.
    #[prost(message, repeated, tag = "1")]
    pub value: Vec<SummaryValue>,
}

/// `tensorflow.Summary.Value` with a `simple_value` (a member of TensorFlow's `value` oneof;
/// an optional field with the same number is the same on the wire).
#[derive(Clone, PartialEq, prost::Message)]
pub struct SummaryValue {
    /// Tag, e.g. `train/value_loss`.
    #[prost(string, tag = "1")]
    pub tag: String,
    /// The scalar.
    #[prost(float, optional, tag = "2")]
    pub simple_value: Option<f32>,
}

/// TFRecord's CRC mask: rotate right by 15 and add a constant.
pub fn masked_crc32c(data: &[u8]) -> u32 {
    let crc = crc32c::crc32c(data);
    crc.rotate_right(15).wrapping_add(0xa282_ead8)
}

/// Frame `data` as one TFRecord onto `out`.
pub fn frame_record(data: &[u8], out: &mut Vec<u8>) {
    let len = (data.len() as u64).to_le_bytes();
    out.extend_from_slice(&len);
    out.extend_from_slice(&masked_crc32c(&len).to_le_bytes());
    out.extend_from_slice(data);
    out.extend_from_slice(&masked_crc32c(data).to_le_bytes());
}

/// Why an event file could not be read back.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum RecordError {
    /// The file ends inside a record.
    #[error("record at byte {0} is truncated")]
    Truncated(usize),
    /// The CRC of a record's length does not match.
    #[error("record at byte {0}: length CRC mismatch")]
    LengthCrc(usize),
    /// The CRC of a record's data does not match.
    #[error("record at byte {0}: data CRC mismatch")]
    DataCrc(usize),
    /// A record's data is not an `Event`.
    #[error("record at byte {0}: not an Event protobuf: {1}")]
    Decode(usize, String),
}

/// Split `bytes` into TFRecords, checking both CRCs of every record; returns the data parts.
pub fn read_records(bytes: &[u8]) -> Result<Vec<&[u8]>, RecordError> {
    let mut out = Vec::new();
    let mut at = 0;
    while at < bytes.len() {
        let rest = &bytes[at..];
        if rest.len() < 12 {
            return Err(RecordError::Truncated(at));
        }
        let len_bytes = &rest[..8];
        let len_crc = u32::from_le_bytes(rest[8..12].try_into().expect("rest[8..12] is 4 bytes"));
        if masked_crc32c(len_bytes) != len_crc {
            return Err(RecordError::LengthCrc(at));
        }
        let len = u64::from_le_bytes(len_bytes.try_into().expect("rest[..8] is 8 bytes"));
        let len = usize::try_from(len).map_err(|_| RecordError::Truncated(at))?;
        let end = len
            .checked_add(16)
            .filter(|&e| e <= rest.len())
            .ok_or(RecordError::Truncated(at))?;
        let data = &rest[12..12 + len];
        let data_crc = u32::from_le_bytes(
            rest[12 + len..end]
                .try_into()
                .expect("end = 12 + len + 4: 4 bytes"),
        );
        if masked_crc32c(data) != data_crc {
            return Err(RecordError::DataCrc(at));
        }
        out.push(data);
        at += end;
    }
    Ok(out)
}

/// Read an event file: every record's CRCs checked, every record decoded.
pub fn read_events(bytes: &[u8]) -> Result<Vec<Event>, RecordError> {
    let mut at = 0;
    let mut events = Vec::new();
    for data in read_records(bytes)? {
        events.push(Event::decode(data).map_err(|e| RecordError::Decode(at, e.to_string()))?);
        at += data.len() + 16;
    }
    Ok(events)
}

/// The tag of a `metrics.jsonl` key: Stable-Baselines3's name where SB3 logs the same
/// quantity, `quadgain/<key>` otherwise; `None` for keys that are not scalars of a run
/// (`env_steps` is the step itself, `policy_version` repeats `update`).
pub fn tag_of(key: &str) -> Option<String> {
    let sb3 = match key {
        "env_steps" | "policy_version" => return None,
        "mean_episode_reward" => "rollout/ep_rew_mean",
        "mean_episode_length" => "rollout/ep_len_mean",
        "entropy_loss" => "train/entropy_loss",
        "explained_variance" => "train/explained_variance",
        "value_loss" => "train/value_loss",
        "policy_loss" => "train/policy_gradient_loss",
        "approx_kl" => "train/approx_kl",
        "clip_fraction" => "train/clip_fraction",
        "learning_rate" => "train/learning_rate",
        "std" => "train/std",
        "grad_norm" => "train/grad_norm",
        "env_steps_per_s" => "time/fps",
        "wall_s" => "time/time_elapsed",
        "update" => "time/iterations",
        other => return Some(format!("quadgain/{other}")),
    };
    Some(sb3.to_owned())
}

fn now_s() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_secs_f64())
        .unwrap_or(0.0)
}

/// Appends events to one event file under a run's `tb/` directory.
#[derive(Debug)]
pub struct TbWriter {
    path: PathBuf,
    file: Option<BufWriter<File>>,
    errors: u64,
    buf: Vec<u8>,
}

impl TbWriter {
    /// Start a new event file `tb/events.out.tfevents.<unix s>.quadgain.<pid>` in `run_dir`
    /// (a resumed run adds a file; TensorBoard reads every file of the directory) and write its
    /// `file_version` record. A failure is logged and counted; the writer then writes nothing.
    pub fn create(run_dir: &Path) -> Self {
        let dir = quadgain_protocol::run_dir::RunDir::new(run_dir).tensorboard();
        let path = dir.join(format!(
            "events.out.tfevents.{}.quadgain.{}",
            now_s() as u64,
            std::process::id()
        ));
        let mut w = Self {
            path,
            file: None,
            errors: 0,
            buf: Vec::new(),
        };
        let opened = std::fs::create_dir_all(&dir)
            .and_then(|()| OpenOptions::new().create(true).append(true).open(&w.path));
        match opened {
            Ok(f) => w.file = Some(BufWriter::new(f)),
            Err(e) => w.fail(&e),
        }
        w.write_event(&Event {
            wall_time: now_s(),
            step: 0,
            what: Some(What::FileVersion(FILE_VERSION.to_owned())),
        });
        w
    }

    /// Path of the event file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// I/O errors met (0 while all is well; after the first, nothing more is written).
    pub fn errors(&self) -> u64 {
        self.errors
    }

    fn fail(&mut self, e: &std::io::Error) {
        self.errors += 1;
        if self.errors == 1 {
            tracing::warn!(
                path = %self.path.display(),
                "cannot write TensorBoard events ({e}); training goes on without them"
            );
        }
        self.file = None;
    }

    fn write_event(&mut self, event: &Event) {
        let Some(file) = self.file.as_mut() else {
            if self.errors > 0 {
                self.errors += 1;
            }
            return;
        };
        self.buf.clear();
        frame_record(&event.encode_to_vec(), &mut self.buf);
        // Flushed per event: a live TensorBoard sees every update as it lands.
        if let Err(e) = file.write_all(&self.buf).and_then(|()| file.flush()) {
            self.fail(&e);
        }
    }

    /// Write scalars `(tag, value)` at `step` as one event (non-finite values are skipped).
    pub fn scalars(&mut self, step: u64, values: impl IntoIterator<Item = (String, f64)>) {
        let value = values
            .into_iter()
            .filter(|(_, v)| v.is_finite())
            .map(|(tag, v)| SummaryValue {
                tag,
                simple_value: Some(v as f32),
            })
            .collect();
        self.write_event(&Event {
            wall_time: now_s(),
            step: i64::try_from(step).unwrap_or(i64::MAX),
            what: Some(What::Summary(Summary { value })),
        });
    }

    /// Write every numeric field of one `metrics.jsonl` object (see [`tag_of`]) at its
    /// `env_steps`; `null` fields (a window not closed yet) are left out.
    pub fn metrics(&mut self, line: &serde_json::Value) {
        let Some(obj) = line.as_object() else { return };
        let step = obj.get("env_steps").and_then(|v| v.as_u64()).unwrap_or(0);
        let values: Vec<(String, f64)> = obj
            .iter()
            .filter_map(|(k, v)| Some((tag_of(k)?, v.as_f64()?)))
            .collect();
        self.scalars(step, values);
    }

    /// Log the error count at the end of a run (nothing when there was none).
    pub fn finish(&self) {
        if self.errors > 0 {
            tracing::warn!(
                errors = self.errors,
                path = %self.path.display(),
                "TensorBoard events were not (all) written"
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn temp_dir(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("qg-tb-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn crc32c_is_castagnoli_and_masked_as_tfrecord_does() {
        // The CRC-32C check value (RFC 3720 test vector for "123456789").
        assert_eq!(crc32c::crc32c(b"123456789"), 0xe306_9283);
        // Masked by hand: rotr(0xe3069283, 15) = 0x2507c60d, + 0xa282ead8 = 0xc78ab0e5.
        assert_eq!(masked_crc32c(b"123456789"), 0xc78a_b0e5);
    }

    #[test]
    fn an_event_is_encoded_with_tensorflows_field_numbers() {
        let e = Event {
            wall_time: 1.5,
            step: 300,
            what: Some(What::Summary(Summary {
                value: vec![SummaryValue {
                    tag: "a".into(),
                    simple_value: Some(2.0),
                }],
            })),
        };
        // field 1 double (0x09) 1.5; field 2 varint (0x10) 300 = ac 02; field 5 bytes (0x2a)
        // of Summary{ field 1 bytes (0x0a) of Value{ tag 0x0a "a", simple_value 0x15 2.0f } }.
        let mut want = vec![0x09];
        want.extend_from_slice(&1.5f64.to_le_bytes());
        want.extend_from_slice(&[0x10, 0xac, 0x02, 0x2a, 0x0a, 0x0a, 0x08, 0x0a, 0x01, b'a']);
        want.push(0x15);
        want.extend_from_slice(&2.0f32.to_le_bytes());
        assert_eq!(e.encode_to_vec(), want);
    }

    #[test]
    fn written_records_read_back_with_every_crc_checked() {
        let d = temp_dir("roundtrip");
        let mut w = TbWriter::create(&d);
        w.scalars(2048, [("train/value_loss".to_string(), 0.25)]);
        w.metrics(&serde_json::json!({
            "update": 2, "env_steps": 4096, "entropy_loss": -8.5, "value_loss": 0.125,
            "mean_episode_reward": 3.0, "window_successes": null, "policy_version": 2,
            "actors_alive": 3, "explained_variance": f64::NAN,
        }));
        w.finish();
        assert_eq!(w.errors(), 0);
        let bytes = std::fs::read(w.path()).unwrap();
        let events = read_events(&bytes).unwrap();
        assert_eq!(events.len(), 3);
        assert_eq!(events[0].what, Some(What::FileVersion(FILE_VERSION.into())));
        assert!(events[0].wall_time > 1.6e9);
        let Some(What::Summary(s)) = &events[1].what else {
            panic!("second event is a summary")
        };
        assert_eq!(events[1].step, 2048);
        assert_eq!(s.value[0].tag, "train/value_loss");
        assert_eq!(s.value[0].simple_value, Some(0.25));
        let Some(What::Summary(s)) = &events[2].what else {
            panic!("third event is a summary")
        };
        assert_eq!(events[2].step, 4096);
        let mut got: Vec<(&str, f32)> = s
            .value
            .iter()
            .map(|v| (v.tag.as_str(), v.simple_value.unwrap()))
            .collect();
        got.sort_by(|a, b| a.0.cmp(b.0));
        // null, NaN, env_steps and policy_version are not written.
        assert_eq!(
            got,
            [
                ("quadgain/actors_alive", 3.0),
                ("rollout/ep_rew_mean", 3.0),
                ("time/iterations", 2.0),
                ("train/entropy_loss", -8.5),
                ("train/value_loss", 0.125),
            ]
        );
        std::fs::remove_dir_all(&d).ok();
    }

    #[test]
    fn a_flipped_byte_fails_the_crc_check() {
        let mut bytes = Vec::new();
        frame_record(b"first record", &mut bytes);
        let second = bytes.len();
        frame_record(b"second", &mut bytes);
        assert_eq!(read_records(&bytes).unwrap().len(), 2);
        // A data byte of the second record.
        let mut bad = bytes.clone();
        bad[second + 13] ^= 0x01;
        assert_eq!(read_records(&bad), Err(RecordError::DataCrc(second)));
        // A length byte of the first record.
        let mut bad = bytes.clone();
        bad[0] ^= 0x80;
        assert_eq!(read_records(&bad), Err(RecordError::LengthCrc(0)));
        // A cut file.
        assert_eq!(
            read_records(&bytes[..bytes.len() - 1]),
            Err(RecordError::Truncated(second))
        );
    }

    #[test]
    fn an_unwritable_directory_is_counted_not_fatal() {
        let d = temp_dir("unwritable");
        // `tb` exists as a file, so the directory cannot be made.
        std::fs::write(d.join("tb"), b"not a directory").unwrap();
        let mut w = TbWriter::create(&d);
        w.scalars(1, [("x".to_string(), 1.0)]);
        assert_eq!(w.errors(), 3, "the open, the version record and one event");
        std::fs::remove_dir_all(&d).ok();
    }
}
