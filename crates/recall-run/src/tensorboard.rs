//! TensorBoard event files: `events.out.tfevents.<seconds>.<host>.<pid>.recall` in the run
//! directory, a TFRecord stream of `Event` protocol buffers, each holding one scalar.
//!
//! The messages are the few fields of TensorFlow's `event.proto` and `summary.proto` that
//! scalars use, with their field numbers; a record is its length, the length's masked
//! CRC-32C, the bytes and their masked CRC-32C, all little-endian.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

use prost::Message;

#[derive(Clone, PartialEq, Message)]
struct Event {
    #[prost(double, tag = "1")]
    wall_time: f64,
    #[prost(int64, tag = "2")]
    step: i64,
    #[prost(string, optional, tag = "3")]
    file_version: Option<String>,
    #[prost(message, optional, tag = "5")]
    summary: Option<Summary>,
}

#[derive(Clone, PartialEq, Message)]
struct Summary {
    #[prost(message, repeated, tag = "1")]
    value: Vec<Value>,
}

#[derive(Clone, PartialEq, Message)]
struct Value {
    #[prost(string, tag = "1")]
    tag: String,
    #[prost(float, optional, tag = "2")]
    simple_value: Option<f32>,
}

/// Appends scalars to a new event file.
pub struct EventWriter {
    path: PathBuf,
    file: BufWriter<File>,
}

impl EventWriter {
    /// Starts a new event file in `dir`, named as TensorBoard looks for them.
    pub fn create(dir: &Path) -> std::io::Result<Self> {
        let now = wall_time();
        let host = std::fs::read_to_string("/etc/hostname").unwrap_or_default();
        let host = host.trim();
        let host = if host.is_empty() { "localhost" } else { host };
        let name = format!("events.out.tfevents.{}.{host}.{}.recall", now as u64, std::process::id());
        let path = dir.join(name);
        let mut writer = Self { file: BufWriter::new(File::create(&path)?), path };
        let header = Event { wall_time: now, file_version: Some("brain.Event:2".into()), ..Event::default() };
        writer.record(&header.encode_to_vec())?;
        writer.flush()?;
        Ok(writer)
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Writes `value` as the scalar `tag` at `step`.
    pub fn scalar(&mut self, tag: &str, step: u64, value: f32) -> std::io::Result<()> {
        let value = Value { tag: tag.into(), simple_value: Some(value) };
        let event = Event {
            wall_time: wall_time(),
            step: step as i64,
            summary: Some(Summary { value: vec![value] }),
            ..Event::default()
        };
        self.record(&event.encode_to_vec())
    }

    pub fn flush(&mut self) -> std::io::Result<()> {
        self.file.flush()
    }

    fn record(&mut self, data: &[u8]) -> std::io::Result<()> {
        let length = (data.len() as u64).to_le_bytes();
        self.file.write_all(&length)?;
        self.file.write_all(&masked_crc(&length).to_le_bytes())?;
        self.file.write_all(data)?;
        self.file.write_all(&masked_crc(data).to_le_bytes())
    }
}

/// TFRecord's checksum: CRC-32C, rotated and offset so that a CRC of CRCs stays strong.
fn masked_crc(bytes: &[u8]) -> u32 {
    let crc = crc32c::crc32c(bytes);
    crc.rotate_right(15).wrapping_add(0xa282_ead8)
}

fn wall_time() -> f64 {
    SystemTime::now().duration_since(UNIX_EPOCH).map_or(0.0, |d| d.as_secs_f64())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Reads the records back, checking every length and checksum.
    fn records(bytes: &[u8]) -> Vec<Vec<u8>> {
        let mut out = Vec::new();
        let mut at = 0;
        while at < bytes.len() {
            let length_bytes = &bytes[at..at + 8];
            let length = u64::from_le_bytes(length_bytes.try_into().unwrap()) as usize;
            assert_eq!(u32::from_le_bytes(bytes[at + 8..at + 12].try_into().unwrap()), masked_crc(length_bytes));
            let data = &bytes[at + 12..at + 12 + length];
            let crc = u32::from_le_bytes(bytes[at + 12 + length..at + 16 + length].try_into().unwrap());
            assert_eq!(crc, masked_crc(data));
            out.push(data.to_vec());
            at += 16 + length;
        }
        out
    }

    #[test]
    fn scalars_come_back_with_their_tags_and_steps() {
        let dir = tempfile::tempdir().unwrap();
        let mut writer = EventWriter::create(dir.path()).unwrap();
        writer.scalar("LossQ", 7, 0.25).unwrap();
        writer.scalar("AverageTestEpRet", 4000, -150.5).unwrap();
        writer.flush().unwrap();
        let events: Vec<Event> =
            records(&std::fs::read(writer.path()).unwrap()).iter().map(|r| Event::decode(&r[..]).unwrap()).collect();
        assert_eq!(events[0].file_version.as_deref(), Some("brain.Event:2"));
        let scalars: Vec<(String, i64, f32)> = events[1..]
            .iter()
            .map(|e| {
                let value = &e.summary.as_ref().unwrap().value[0];
                (value.tag.clone(), e.step, value.simple_value.unwrap())
            })
            .collect();
        assert_eq!(scalars, [("LossQ".into(), 7, 0.25), ("AverageTestEpRet".into(), 4000, -150.5)]);
    }

    #[test]
    fn the_checksum_is_crc32c_masked_as_tfrecord_masks_it() {
        // 0xe3069283 is CRC-32C's check value (of "123456789"); rotated right by 15 bits
        // and offset by 0xa282ead8 it is 0xc78ab0e5.
        assert_eq!(crc32c::crc32c(b"123456789"), 0xe306_9283);
        assert_eq!(masked_crc(b"123456789"), 0xc78a_b0e5);
    }
}
