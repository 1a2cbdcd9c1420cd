//! Decoding a parameter snapshot of the paper's LSTM-TD3 actor (HalfCheetah sizes, about
//! 761 KB of safetensors), what every actor does on every broadcast: its bytes read in one
//! copy (`serde_bytes`, as `ParamSnapshot` does) against byte by byte (a plain `Vec<u8>`,
//! the same wire bytes), and the whole `decode` with its finiteness check.
//!
//! `cargo bench -p recall-proto --bench decode`

use criterion::{Criterion, criterion_group, criterion_main};
use recall_proto::{ParamSnapshot, decode, encode};
use serde::Deserialize;

/// 190 291 floats: the actor's parameter count at HalfCheetah's sizes.
const FLOATS: usize = 190_291;

/// A snapshot as it was before `serde_bytes`: the same fields and wire bytes.
#[derive(Deserialize)]
#[allow(dead_code, reason = "only decoded, to time it")]
struct BytewiseSnapshot {
    version: u64,
    updates: u64,
    safetensors: Vec<u8>,
}

fn snapshot() -> Vec<u8> {
    let data: Vec<u8> = (0..FLOATS).flat_map(|i| (i as f32 * 1e-3).to_le_bytes()).collect();
    let view = safetensors::tensor::TensorView::new(safetensors::Dtype::F32, vec![FLOATS], &data).unwrap();
    let safetensors = safetensors::serialize([("actor.weight", view)], None).unwrap();
    encode(&ParamSnapshot { version: 7, updates: 1000, safetensors })
}

fn decoding(c: &mut Criterion) {
    let bytes = snapshot();
    let payload = &bytes[5..];
    let config = bincode::config::standard().with_little_endian().with_fixed_int_encoding();
    let mut group = c.benchmark_group(format!("decode a {} KB parameter snapshot", bytes.len() / 1000));
    group.bench_function("payload, bytes in one copy (ParamSnapshot)", |b| {
        b.iter(|| bincode::serde::decode_from_slice::<ParamSnapshot, _>(payload, config).unwrap())
    });
    group.bench_function("payload, byte by byte (a plain Vec<u8>)", |b| {
        b.iter(|| bincode::serde::decode_from_slice::<BytewiseSnapshot, _>(payload, config).unwrap())
    });
    group.bench_function("decode, with the finiteness check", |b| b.iter(|| decode::<ParamSnapshot>(&bytes).unwrap()));
    group.finish();
}

criterion_group!(benches, decoding);
criterion_main!(benches);
