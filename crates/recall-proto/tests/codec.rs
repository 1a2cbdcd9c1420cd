//! The codec as a client sees it: every message round trips, every malformed input is
//! refused with the documented error and never a panic, and the bytes on the wire are
//! exactly those `docs/protocol.md` describes.

use std::fmt::Debug;
use std::sync::LazyLock;
use std::time::{Duration, Instant};

use proptest::prelude::*;
use recall_proto::*;
use safetensors::{Dtype, tensor::TensorView};

// ---------------------------------------------------------------------------------------
// Sample messages
// ---------------------------------------------------------------------------------------

fn spec() -> TaskSpecMsg {
    TaskSpecMsg {
        name: "Pendulum-v1".into(),
        obs_dim: 3,
        act_dim: 1,
        action_low: vec![-2.0],
        action_high: vec![2.0],
        max_episode_steps: 200,
    }
}

fn claim_reply() -> ClaimReply {
    ClaimReply { env_id: "env-0.1".into(), spec: spec() }
}

fn env_command(command: StepCommand) -> EnvCommand {
    EnvCommand { actor: "actor-3".into(), episode: 12, step: 7, command }
}

fn env_commands() -> Vec<EnvCommand> {
    [StepCommand::Reset { seed: u64::MAX }, StepCommand::Act(vec![0.25, -1.5, 0.0]), StepCommand::Release]
        .into_iter()
        .map(env_command)
        .collect()
}

fn observed(obs: Vec<f32>, reward: f64) -> EnvReply {
    EnvReply {
        episode: 12,
        step: 7,
        outcome: StepOutcome::Observed { obs, reward, terminated: true, truncated: false, distance: Some(2.5) },
    }
}

fn env_replies() -> Vec<EnvReply> {
    vec![
        observed(vec![0.1, -0.2, 3.5], -0.75),
        EnvReply { episode: 12, step: 8, outcome: StepOutcome::Failed { reason: "simulator NaN".into() } },
    ]
}

/// A chunk of `n` transitions with 2-entry observations and 1-entry actions.
fn chunk(n: usize, episode_end: Option<EpisodeSummary>, cut_short: bool) -> TransitionChunk {
    let values = |len: usize, scale: f32| (0..len).map(|i| i as f32 * scale).collect::<Vec<_>>();
    TransitionChunk {
        actor: "actor-3".into(),
        life: 0x0123_4567_89ab_cdef,
        seq: 17,
        oldest_kept: 12,
        episode: 4,
        params_version: 9,
        obs_dim: 2,
        act_dim: 1,
        obs: values(2 * n, 0.5),
        act: values(n, 0.25),
        reward: values(n, 1.5),
        next_obs: values(2 * n, 0.75),
        terminated: (0..n).map(|i| i + 1 == n).collect(),
        truncated: vec![false; n],
        episode_end,
        cut_short,
    }
}

fn chunks() -> Vec<TransitionChunk> {
    vec![
        chunk(3, None, false),
        chunk(2, Some(EpisodeSummary { ret: -12.5, len: 200 }), false),
        chunk(0, None, true),
        chunk(1, Some(EpisodeSummary { ret: 3.0, len: 1 }), true),
    ]
}

/// A batch of `b` rows with histories of length `l` (window `max(l, 1)`).
fn batch(b: u32, l: u32, o: u32, a: u32) -> BatchMsg {
    let (bu, w, ou, au) = (b as usize, l.max(1) as usize, o as usize, a as usize);
    let values = |len: usize| (0..len).map(|i| i as f32 / 8.0).collect::<Vec<_>>();
    BatchMsg {
        inserted: 5000,
        batch_size: b,
        history_length: l,
        obs_dim: o,
        act_dim: a,
        obs: values(bu * ou),
        act: values(bu * au),
        rew: values(bu),
        next_obs: values(bu * ou),
        terminated: (0..bu).map(|i| (i % 2) as f32).collect(),
        hist_obs: values(bu * w * ou),
        hist_act: values(bu * w * au),
        hist_len: (0..b).map(|i| i.min(l)).collect(),
        next_hist_obs: values(bu * w * ou),
        next_hist_act: values(bu * w * au),
        next_hist_len: (0..b).map(|i| (i + 1).min(l)).collect(),
    }
}

fn sample_replies() -> Vec<SampleReply> {
    vec![
        SampleReply::Batch(batch(3, 2, 2, 1)),
        SampleReply::Batch(batch(2, 0, 3, 1)),
        SampleReply::NotYet { inserted: 99 },
        SampleReply::Finished { inserted: 1_000_000 },
    ]
}

/// Safetensors bytes of F32 tensors, as the learner publishes them.
fn safetensors_of(tensors: &[(&str, Vec<usize>, &[f32])]) -> Vec<u8> {
    let data: Vec<Vec<u8>> = tensors.iter().map(|(_, _, v)| v.iter().flat_map(|x| x.to_le_bytes()).collect()).collect();
    let views = tensors
        .iter()
        .zip(&data)
        .map(|((name, shape, _), bytes)| (*name, TensorView::new(Dtype::F32, shape.clone(), bytes).unwrap()));
    safetensors::serialize(views, None).unwrap()
}

fn param_snapshot_with(values: &[f32]) -> ParamSnapshot {
    let safetensors =
        safetensors_of(&[("current.0.weight", vec![2, 3], values), ("current.0.bias", vec![2], &[0.5, -0.5])]);
    ParamSnapshot { version: 3, updates: 1500, safetensors }
}

fn param_snapshot() -> ParamSnapshot {
    param_snapshot_with(&[1.0, -2.0, 0.0, 1e-30, 3.25, -7.5])
}

fn control() -> Control {
    Control::Stop { reason: "operator asked".into() }
}

fn insert_ack() -> InsertAck {
    InsertAck { life: 0x0123_4567_89ab_cdef, below: 13, budget_stored: true, hold: false }
}

/// One encoding of every message type and every enum variant.
static SAMPLES: LazyLock<Vec<(Kind, Vec<u8>)>> = LazyLock::new(|| {
    let mut all = vec![
        (Kind::ClaimRequest, encode(&ClaimRequest { actor: "actor-3".into() })),
        (Kind::ClaimReply, encode(&claim_reply())),
        (Kind::SampleRequest, encode(&SampleRequest { batch_size: 100, history_length: 5, drawn: 2950 })),
        (Kind::ParamSnapshot, encode(&param_snapshot())),
        (Kind::Control, encode(&control())),
        (Kind::Control, encode(&Control::Snapshot)),
        (Kind::InsertAck, encode(&insert_ack())),
    ];
    all.extend(env_commands().iter().map(|m| (Kind::EnvCommand, encode(m))));
    all.extend(env_replies().iter().map(|m| (Kind::EnvReply, encode(m))));
    all.extend(chunks().iter().map(|m| (Kind::TransitionChunk, encode(m))));
    all.extend(sample_replies().iter().map(|m| (Kind::SampleReply, encode(m))));
    all
});

const KINDS: [Kind; 10] = [
    Kind::ClaimRequest,
    Kind::ClaimReply,
    Kind::EnvCommand,
    Kind::EnvReply,
    Kind::TransitionChunk,
    Kind::SampleRequest,
    Kind::SampleReply,
    Kind::ParamSnapshot,
    Kind::Control,
    Kind::InsertAck,
];

/// Decodes `bytes` as `M`; a success must be a valid message that re-encodes to exactly
/// `bytes` (the encoding is canonical).
fn check_decode<M: Message + PartialEq + Debug>(bytes: &[u8]) -> Result<(), DecodeError> {
    let message = decode::<M>(bytes)?;
    assert_eq!(message.problem(), None, "{message:?}");
    assert_eq!(encode(&message), bytes, "{message:?} re-encodes to other bytes");
    Ok(())
}

/// [`check_decode`] with the message type chosen by `kind`.
fn check_decode_as(kind: Kind, bytes: &[u8]) -> Result<(), DecodeError> {
    match kind {
        Kind::ClaimRequest => check_decode::<ClaimRequest>(bytes),
        Kind::ClaimReply => check_decode::<ClaimReply>(bytes),
        Kind::EnvCommand => check_decode::<EnvCommand>(bytes),
        Kind::EnvReply => check_decode::<EnvReply>(bytes),
        Kind::TransitionChunk => check_decode::<TransitionChunk>(bytes),
        Kind::SampleRequest => check_decode::<SampleRequest>(bytes),
        Kind::SampleReply => check_decode::<SampleReply>(bytes),
        Kind::ParamSnapshot => check_decode::<ParamSnapshot>(bytes),
        Kind::Control => check_decode::<Control>(bytes),
        Kind::InsertAck => check_decode::<InsertAck>(bytes),
    }
}

fn assert_round_trip<M: Message + PartialEq + Debug>(message: &M) {
    let bytes = encode(message);
    assert_eq!(bytes[..5], [b'R', b'C', PROTOCOL_VERSION as u8, (PROTOCOL_VERSION >> 8) as u8, M::KIND as u8]);
    assert_eq!(decode::<M>(&bytes).as_ref(), Ok(message));
}

fn header(kind: Kind) -> Vec<u8> {
    let mut bytes = MAGIC.to_vec();
    bytes.extend(PROTOCOL_VERSION.to_le_bytes());
    bytes.push(kind as u8);
    bytes
}

fn malformed_reason(result: Result<impl Debug, DecodeError>, expected_kind: Kind) -> String {
    match result {
        Err(DecodeError::Malformed { kind, reason }) if kind == expected_kind => reason,
        other => panic!("expected Malformed {expected_kind:?}, got {other:?}"),
    }
}

// ---------------------------------------------------------------------------------------
// Round trips
// ---------------------------------------------------------------------------------------

#[test]
fn every_message_and_variant_round_trips() {
    assert_round_trip(&ClaimRequest { actor: "actor-3".into() });
    assert_round_trip(&ClaimRequest { actor: String::new() });
    assert_round_trip(&claim_reply());
    env_commands().iter().for_each(assert_round_trip);
    env_replies().iter().for_each(assert_round_trip);
    chunks().iter().for_each(assert_round_trip);
    assert_round_trip(&SampleRequest { batch_size: 100, history_length: 5, drawn: 2950 });
    sample_replies().iter().for_each(assert_round_trip);
    assert_round_trip(&param_snapshot());
    assert_round_trip(&control());
}

#[test]
fn param_snapshot_carries_readable_safetensors() {
    let snapshot = decode::<ParamSnapshot>(&encode(&param_snapshot())).unwrap();
    let tensors = safetensors::SafeTensors::deserialize(&snapshot.safetensors).unwrap();
    let weight = tensors.tensor("current.0.weight").unwrap();
    assert_eq!(weight.shape(), [2, 3]);
    assert_eq!(weight.data()[4..8], (-2.0f32).to_le_bytes());
}

#[test]
fn every_sample_decodes_as_its_own_kind_only() {
    for (kind, bytes) in SAMPLES.iter() {
        for other in KINDS {
            let result = check_decode_as(other, bytes);
            if other == *kind {
                assert_eq!(result, Ok(()), "{kind:?}");
            } else {
                assert_eq!(result, Err(DecodeError::WrongKind { found: *kind as u8, expected: other }));
            }
        }
    }
}

// ---------------------------------------------------------------------------------------
// Rejections
// ---------------------------------------------------------------------------------------

#[test]
fn oversized_message_is_refused_before_reading() {
    let bytes = vec![0u8; MAX_MESSAGE_BYTES + 1];
    assert_eq!(decode::<ParamSnapshot>(&bytes), Err(DecodeError::TooLarge { len: MAX_MESSAGE_BYTES + 1 }));
}

#[test]
fn shorter_than_the_envelope_is_truncated() {
    assert_eq!(decode::<Control>(&[]), Err(DecodeError::Truncated { len: 0 }));
    assert_eq!(decode::<Control>(b"RC\x01"), Err(DecodeError::Truncated { len: 3 }));
    assert_eq!(decode::<Control>(&header(Kind::Control)[..4]), Err(DecodeError::Truncated { len: 4 }));
}

#[test]
fn every_cut_payload_is_malformed() {
    for (kind, bytes) in SAMPLES.iter() {
        // The last byte cut, and every shorter payload too.
        for end in (5..bytes.len()).rev() {
            let reason = malformed_reason(check_decode_as(*kind, &bytes[..end]), *kind);
            assert!(reason.contains("UnexpectedEnd"), "{kind:?} cut at {end}: {reason}");
        }
    }
}

#[test]
fn bad_magic_is_refused() {
    let mut bytes = encode(&control());
    bytes[0] = b'X';
    assert_eq!(decode::<Control>(&bytes), Err(DecodeError::BadMagic { found: *b"XC" }));
    assert_eq!(decode::<Control>(b"{\"kind\":\"stop\"}"), Err(DecodeError::BadMagic { found: *b"{\"" }));
}

#[test]
fn other_protocol_versions_are_refused() {
    for version in [0u16, PROTOCOL_VERSION - 1, PROTOCOL_VERSION + 1, 0x0100, u16::MAX] {
        let mut bytes = encode(&control());
        bytes[2..4].copy_from_slice(&version.to_le_bytes());
        assert_eq!(decode::<Control>(&bytes), Err(DecodeError::WrongVersion { found: version }));
    }
}

#[test]
fn wrong_and_unknown_kinds_are_refused() {
    let reply = encode(&env_replies()[0]);
    assert_eq!(
        decode::<EnvCommand>(&reply),
        Err(DecodeError::WrongKind { found: Kind::EnvReply as u8, expected: Kind::EnvCommand })
    );
    let message = decode::<EnvCommand>(&reply).unwrap_err().to_string();
    assert_eq!(message, "message kind 4 (EnvReply), expected EnvCommand");
    for unknown in [0u8, 11, 255] {
        let mut bytes = encode(&control());
        bytes[4] = unknown;
        assert_eq!(decode::<Control>(&bytes), Err(DecodeError::WrongKind { found: unknown, expected: Kind::Control }));
    }
    let mut bytes = encode(&control());
    bytes[4] = 11;
    let message = decode::<Control>(&bytes).unwrap_err().to_string();
    assert_eq!(message, "message kind 11 (no kind of this protocol), expected Control");
}

#[test]
fn trailing_bytes_are_refused() {
    for (kind, bytes) in SAMPLES.iter() {
        for extra in [&[0u8][..], &[1, 2, 3]] {
            let longer = [bytes.as_slice(), extra].concat();
            assert_eq!(
                check_decode_as(*kind, &longer),
                Err(DecodeError::TrailingBytes { kind: *kind, trailing: extra.len() })
            );
        }
    }
}

fn assert_non_finite<M: Message + Debug>(message: &M, field: &'static str) {
    assert_eq!(decode::<M>(&encode(message)).err(), Some(DecodeError::NonFinite { kind: M::KIND, field }));
}

#[test]
fn non_finite_floats_are_refused_in_every_message_that_carries_them() {
    for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
        let mut reply = claim_reply();
        reply.spec.action_low = vec![bad];
        assert_non_finite(&reply, "spec.action_low");
        let mut reply = claim_reply();
        reply.spec.action_high = vec![bad];
        assert_non_finite(&reply, "spec.action_high");

        assert_non_finite(&env_command(StepCommand::Act(vec![0.0, bad])), "command.action");
        assert_non_finite(&observed(vec![1.0, bad], 0.0), "outcome.obs");

        for (field, pick) in [
            ("obs", (|c: &mut TransitionChunk| &mut c.obs) as fn(&mut TransitionChunk) -> &mut Vec<f32>),
            ("act", |c| &mut c.act),
            ("reward", |c| &mut c.reward),
            ("next_obs", |c| &mut c.next_obs),
        ] {
            let mut c = chunk(3, None, false);
            *pick(&mut c).last_mut().unwrap() = bad;
            assert_non_finite(&c, field);
        }

        for (field, pick) in [
            ("batch.obs", (|b: &mut BatchMsg| &mut b.obs) as fn(&mut BatchMsg) -> &mut Vec<f32>),
            ("batch.act", |b| &mut b.act),
            ("batch.rew", |b| &mut b.rew),
            ("batch.next_obs", |b| &mut b.next_obs),
            ("batch.terminated", |b| &mut b.terminated),
            ("batch.hist_obs", |b| &mut b.hist_obs),
            ("batch.hist_act", |b| &mut b.hist_act),
            ("batch.next_hist_obs", |b| &mut b.next_hist_obs),
            ("batch.next_hist_act", |b| &mut b.next_hist_act),
        ] {
            let mut b = batch(3, 2, 2, 1);
            pick(&mut b)[1] = bad;
            assert_non_finite(&SampleReply::Batch(b), field);
        }

        assert_non_finite(&param_snapshot_with(&[1.0, 2.0, bad, 4.0, 5.0, 6.0]), "safetensors");
        let mut far = observed(vec![1.0], 0.5);
        if let StepOutcome::Observed { distance, .. } = &mut far.outcome {
            *distance = Some(bad);
        }
        assert_non_finite(&far, "outcome.distance");
    }
    for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        assert_non_finite(&observed(vec![1.0], bad), "outcome.reward");
        assert_non_finite(&chunk(2, Some(EpisodeSummary { ret: bad, len: 2 }), false), "episode_end.ret");
    }
}

#[test]
fn failed_outcomes_and_resets_carry_no_floats_to_check() {
    assert_round_trip(&env_command(StepCommand::Reset { seed: 0 }));
    assert_round_trip(&EnvReply { episode: 0, step: 0, outcome: StepOutcome::Failed { reason: "NaN".into() } });
}

fn assert_inconsistent<M: Message + Debug>(message: &M) -> String {
    match decode::<M>(&encode(message)) {
        Err(DecodeError::Inconsistent { kind, reason }) if kind == M::KIND => reason,
        other => panic!("expected Inconsistent {:?}, got {other:?}", M::KIND),
    }
}

#[test]
fn chunks_whose_arrays_disagree_are_inconsistent() {
    let edits: [fn(&mut TransitionChunk); 7] = [
        |c| c.obs.push(0.0),
        |c| {
            c.next_obs.pop();
        },
        |c| c.act.push(0.0),
        |c| c.reward.push(0.0),
        |c| c.terminated.push(false),
        |c| {
            c.truncated.pop();
        },
        |c| c.obs_dim = 3,
    ];
    for edit in edits {
        let mut c = chunk(3, None, false);
        edit(&mut c);
        assert_inconsistent(&c);
    }
    let mut c = chunk(3, None, false);
    c.obs.push(0.0);
    assert_eq!(
        assert_inconsistent(&c),
        "3 rewards but 7 obs, 3 act and 6 next_obs entries for obs_dim 2 and act_dim 1"
    );
}

#[test]
fn inconsistency_is_reported_before_non_finite_values() {
    let mut c = chunk(3, None, false);
    c.obs[0] = f32::NAN;
    c.act.pop();
    assert_inconsistent(&c);
}

#[test]
fn batches_whose_arrays_disagree_are_inconsistent() {
    let edits: [fn(&mut BatchMsg); 6] = [
        |b| {
            b.rew.pop();
        },
        |b| b.hist_obs.push(0.0),
        |b| {
            b.next_hist_act.pop();
        },
        |b| b.hist_len.push(0),
        |b| b.history_length = 3,
        |b| b.batch_size = 4,
    ];
    for edit in edits {
        let mut b = batch(3, 2, 2, 1);
        edit(&mut b);
        assert_eq!(assert_inconsistent(&SampleReply::Batch(b)), "batch arrays do not match its sizes");
    }
}

#[test]
fn claim_replies_whose_action_bounds_disagree_are_inconsistent() {
    let mut reply = claim_reply();
    reply.spec.action_low = vec![-2.0, -2.0];
    assert_eq!(assert_inconsistent(&reply), "2 action_low and 1 action_high entries for act_dim 1");
    let mut reply = claim_reply();
    reply.spec.act_dim = 2;
    assert_eq!(assert_inconsistent(&reply), "1 action_low and 1 action_high entries for act_dim 2");
    let mut reply = claim_reply();
    reply.spec.action_low = vec![2.5];
    assert_eq!(assert_inconsistent(&reply), "action bound 0: low 2.5 above high 2");
    let mut reply = claim_reply();
    reply.spec.action_low = vec![2.0];
    assert_round_trip(&reply);
}

#[test]
fn unreadable_or_non_f32_safetensors_are_inconsistent() {
    let snapshot = |safetensors: Vec<u8>| ParamSnapshot { version: 1, updates: 0, safetensors };
    for garbage in [vec![], vec![1, 2, 3], b"\x05\0\0\0\0\0\0\0{}".to_vec(), vec![0xff; 64]] {
        let reason = assert_inconsistent(&snapshot(garbage));
        assert!(reason.starts_with("unreadable safetensors"), "{reason}");
    }
    let f64_tensor =
        safetensors::serialize([("w", TensorView::new(Dtype::F64, vec![1], &1.0f64.to_le_bytes()).unwrap())], None)
            .unwrap();
    assert_eq!(assert_inconsistent(&snapshot(f64_tensor)), "tensor `w` is F64, not F32");
}

/// safetensors 0.8 sums the declared data size and the header size without an overflow
/// check; eight U8 tensors of 2^61 - 1 bytes each end at 2^64 - 8, which overflows there.
#[test]
fn safetensors_with_offsets_near_usize_max_are_refused_not_a_panic() {
    let size: u64 = (1 << 61) - 1;
    let entries: Vec<String> = (0..8u64)
        .map(|i| {
            format!(r#""t{i}":{{"dtype":"U8","shape":[{size}],"data_offsets":[{},{}]}}"#, i * size, (i + 1) * size)
        })
        .collect();
    let json = format!("{{{}}}", entries.join(","));
    let mut safetensors = (json.len() as u64).to_le_bytes().to_vec();
    safetensors.extend_from_slice(json.as_bytes());
    let reason = assert_inconsistent(&ParamSnapshot { version: 1, updates: 0, safetensors });
    assert!(reason.starts_with("unreadable safetensors"), "{reason}");
}

/// A length prefix claiming 2^60 (or 2^64 - 1) elements must fail at the end of the
/// buffer, not try to allocate.
#[test]
fn huge_length_prefixes_fail_fast() {
    let started = Instant::now();
    for claimed in [1u64 << 60, u64::MAX] {
        // EnvCommand { actor: "a", episode: 0, step: 0, command: Act(<claimed> floats) }
        let bytes = Wire::new(Kind::EnvCommand).str("a").u64(0).u32(0).u32(1).u64(claimed).f32(1.0).0;
        assert!(malformed_reason(decode::<EnvCommand>(&bytes), Kind::EnvCommand).contains("UnexpectedEnd"));

        // ClaimRequest { actor: <claimed> bytes }: strings are checked against the limit first.
        let bytes = Wire::new(Kind::ClaimRequest).u64(claimed).raw(b"a").0;
        assert!(malformed_reason(decode::<ClaimRequest>(&bytes), Kind::ClaimRequest).contains("LimitExceeded"));

        // ParamSnapshot { safetensors: <claimed> bytes }: read as one slice, checked against
        // the limit first, like strings.
        let bytes = Wire::new(Kind::ParamSnapshot).u64(1).u64(2).u64(claimed).raw(&[0; 16]).0;
        assert!(malformed_reason(decode::<ParamSnapshot>(&bytes), Kind::ParamSnapshot).contains("LimitExceeded"));

        // TransitionChunk whose `terminated` claims <claimed> bools.
        let bytes = Wire::new(Kind::TransitionChunk)
            .str("a")
            .u64(0)
            .u64(0)
            .u64(0)
            .u64(0)
            .u64(0)
            .u32(0)
            .u32(0)
            .f32s(&[])
            .f32s(&[])
            .f32s(&[])
            .f32s(&[])
            .u64(claimed)
            .raw(&[0; 8])
            .0;
        assert!(malformed_reason(decode::<TransitionChunk>(&bytes), Kind::TransitionChunk).contains("UnexpectedEnd"));
    }
    assert!(started.elapsed() < Duration::from_secs(2), "took {:?}", started.elapsed());
}

#[test]
fn bad_tags_booleans_and_text_are_malformed() {
    // Option tag 2 for `episode_end`.
    let mut bytes = encode(&chunk(0, None, false));
    let tag = bytes.len() - 2;
    bytes[tag] = 2;
    assert!(malformed_reason(decode::<TransitionChunk>(&bytes), Kind::TransitionChunk).contains("UnexpectedVariant"));

    // bool 2 for `cut_short`.
    let mut bytes = encode(&chunk(0, None, false));
    *bytes.last_mut().unwrap() = 2;
    assert!(malformed_reason(decode::<TransitionChunk>(&bytes), Kind::TransitionChunk).contains("InvalidBooleanValue"));

    // StepCommand variant 3 does not exist.
    let bytes = Wire::new(Kind::EnvCommand).str("a").u64(0).u32(0).u32(3).0;
    assert!(malformed_reason(decode::<EnvCommand>(&bytes), Kind::EnvCommand).contains("variant index 0 <= i < 3"));

    // A string that is not UTF-8.
    let bytes = Wire::new(Kind::ClaimRequest).u64(2).raw(&[0xc3, 0x28]).0;
    assert!(malformed_reason(decode::<ClaimRequest>(&bytes), Kind::ClaimRequest).contains("Utf8"));
}

// ---------------------------------------------------------------------------------------
// The documented layout (docs/protocol.md), written out by hand
// ---------------------------------------------------------------------------------------

/// Builds a message byte by byte, following docs/protocol.md.
struct Wire(Vec<u8>);

impl Wire {
    fn new(kind: Kind) -> Self {
        Wire(header(kind))
    }
    fn raw(mut self, bytes: &[u8]) -> Self {
        self.0.extend_from_slice(bytes);
        self
    }
    fn u8(self, v: u8) -> Self {
        self.raw(&[v])
    }
    fn bool(self, v: bool) -> Self {
        self.u8(v as u8)
    }
    fn u32(self, v: u32) -> Self {
        self.raw(&v.to_le_bytes())
    }
    fn u64(self, v: u64) -> Self {
        self.raw(&v.to_le_bytes())
    }
    fn f32(self, v: f32) -> Self {
        self.raw(&v.to_le_bytes())
    }
    fn f64(self, v: f64) -> Self {
        self.raw(&v.to_le_bytes())
    }
    /// An enum's variant index.
    fn variant(self, index: u32) -> Self {
        self.u32(index)
    }
    fn str(self, s: &str) -> Self {
        self.u64(s.len() as u64).raw(s.as_bytes())
    }
    fn bytes(self, b: &[u8]) -> Self {
        self.u64(b.len() as u64).raw(b)
    }
    fn f32s(self, v: &[f32]) -> Self {
        v.iter().fold(self.u64(v.len() as u64), |w, &x| w.f32(x))
    }
    fn u32s(self, v: &[u32]) -> Self {
        v.iter().fold(self.u64(v.len() as u64), |w, &x| w.u32(x))
    }
    fn bools(self, v: &[bool]) -> Self {
        v.iter().fold(self.u64(v.len() as u64), |w, &x| w.bool(x))
    }
}

fn hex(text: &str) -> Vec<u8> {
    text.split_whitespace().map(|pair| u8::from_str_radix(pair, 16).unwrap()).collect()
}

/// The worked examples of docs/protocol.md, byte for byte (python/recall_env checks them too).
#[test]
fn documented_hex_examples_match_the_encoder() {
    let command = EnvCommand { actor: "a1".into(), episode: 7, step: 3, command: StepCommand::Act(vec![1.0, -0.5]) };
    let expected = hex("52 43 04 00 03
        02 00 00 00 00 00 00 00  61 31
        07 00 00 00 00 00 00 00
        03 00 00 00
        01 00 00 00
        02 00 00 00 00 00 00 00  00 00 80 3f  00 00 00 bf");
    assert_eq!(encode(&command), expected);
    assert_eq!(decode::<EnvCommand>(&expected), Ok(command));

    let request = SampleRequest { batch_size: 100, history_length: 5, drawn: 2950 };
    let expected = hex("52 43 04 00 06  64 00 00 00  05 00 00 00  86 0b 00 00 00 00 00 00");
    assert_eq!(encode(&request), expected);
    assert_eq!(decode::<SampleRequest>(&expected), Ok(request));

    let reply = ClaimReply {
        env_id: "e0_1".into(),
        spec: TaskSpecMsg {
            name: "Pendulum".into(),
            obs_dim: 3,
            act_dim: 1,
            action_low: vec![-2.0],
            action_high: vec![2.0],
            max_episode_steps: 200,
        },
    };
    let expected = hex("52 43 04 00 02
        04 00 00 00 00 00 00 00  65 30 5f 31
        08 00 00 00 00 00 00 00  50 65 6e 64 75 6c 75 6d
        03 00 00 00  01 00 00 00
        01 00 00 00 00 00 00 00  00 00 00 c0
        01 00 00 00 00 00 00 00  00 00 00 40
        c8 00 00 00");
    assert_eq!(encode(&reply), expected);
    assert_eq!(decode::<ClaimReply>(&expected), Ok(reply));

    let outcome = StepOutcome::Observed {
        obs: vec![1.0, 0.0, -0.5],
        reward: -0.25,
        terminated: false,
        truncated: true,
        distance: None,
    };
    let step = EnvReply { episode: 7, step: 3, outcome };
    let expected = hex("52 43 04 00 04
        07 00 00 00 00 00 00 00  03 00 00 00  00 00 00 00
        03 00 00 00 00 00 00 00  00 00 80 3f  00 00 00 00  00 00 00 bf
        00 00 00 00 00 00 d0 bf  00 01 00");
    assert_eq!(encode(&step), expected);
    assert_eq!(decode::<EnvReply>(&expected), Ok(step));
}

#[test]
fn documented_layout_matches_encoder() {
    let layouts: Vec<(Vec<u8>, Vec<u8>)> = vec![
        (encode(&ClaimRequest { actor: "a7".into() }), Wire::new(Kind::ClaimRequest).str("a7").0),
        (
            encode(&claim_reply()),
            Wire::new(Kind::ClaimReply)
                .str("env-0.1")
                .str("Pendulum-v1")
                .u32(3)
                .u32(1)
                .f32s(&[-2.0])
                .f32s(&[2.0])
                .u32(200)
                .0,
        ),
        (
            encode(&env_command(StepCommand::Reset { seed: 42 })),
            Wire::new(Kind::EnvCommand).str("actor-3").u64(12).u32(7).variant(0).u64(42).0,
        ),
        (
            encode(&env_command(StepCommand::Act(vec![0.5]))),
            Wire::new(Kind::EnvCommand).str("actor-3").u64(12).u32(7).variant(1).f32s(&[0.5]).0,
        ),
        (
            encode(&env_command(StepCommand::Release)),
            Wire::new(Kind::EnvCommand).str("actor-3").u64(12).u32(7).variant(2).0,
        ),
        (
            encode(&observed(vec![0.5, 1.0], -1.25)),
            Wire::new(Kind::EnvReply)
                .u64(12)
                .u32(7)
                .variant(0)
                .f32s(&[0.5, 1.0])
                .f64(-1.25)
                .bool(true)
                .bool(false)
                .u8(1)
                .f32(2.5)
                .0,
        ),
        (
            encode(&EnvReply { episode: 1, step: 2, outcome: StepOutcome::Failed { reason: "x".into() } }),
            Wire::new(Kind::EnvReply).u64(1).u32(2).variant(1).str("x").0,
        ),
        (
            encode(&chunk(1, Some(EpisodeSummary { ret: -12.5, len: 200 }), true)),
            Wire::new(Kind::TransitionChunk)
                .str("actor-3")
                .u64(0x0123_4567_89ab_cdef)
                .u64(17)
                .u64(12)
                .u64(4)
                .u64(9)
                .u32(2)
                .u32(1)
                .f32s(&[0.0, 0.5])
                .f32s(&[0.0])
                .f32s(&[0.0])
                .f32s(&[0.0, 0.75])
                .bools(&[true])
                .bools(&[false])
                .u8(1)
                .f64(-12.5)
                .u32(200)
                .bool(true)
                .0,
        ),
        (
            encode(&chunk(0, None, false)),
            Wire::new(Kind::TransitionChunk)
                .str("actor-3")
                .u64(0x0123_4567_89ab_cdef)
                .u64(17)
                .u64(12)
                .u64(4)
                .u64(9)
                .u32(2)
                .u32(1)
                .f32s(&[])
                .f32s(&[])
                .f32s(&[])
                .f32s(&[])
                .bools(&[])
                .bools(&[])
                .u8(0)
                .bool(false)
                .0,
        ),
        (
            encode(&SampleRequest { batch_size: 100, history_length: 5, drawn: 2950 }),
            Wire::new(Kind::SampleRequest).u32(100).u32(5).u64(2950).0,
        ),
        (
            encode(&SampleReply::Batch(batch(1, 1, 1, 1))),
            Wire::new(Kind::SampleReply)
                .variant(0)
                .u64(5000)
                .u32(1)
                .u32(1)
                .u32(1)
                .u32(1)
                .f32s(&[0.0])
                .f32s(&[0.0])
                .f32s(&[0.0])
                .f32s(&[0.0])
                .f32s(&[0.0])
                .f32s(&[0.0])
                .f32s(&[0.0])
                .u32s(&[0])
                .f32s(&[0.0])
                .f32s(&[0.0])
                .u32s(&[1])
                .0,
        ),
        (encode(&SampleReply::NotYet { inserted: 9 }), Wire::new(Kind::SampleReply).variant(1).u64(9).0),
        (encode(&SampleReply::Finished { inserted: 10 }), Wire::new(Kind::SampleReply).variant(2).u64(10).0),
        (
            encode(&ParamSnapshot { version: 3, updates: 1500, safetensors: vec![1, 2, 3] }),
            Wire::new(Kind::ParamSnapshot).u64(3).u64(1500).bytes(&[1, 2, 3]).0,
        ),
        (encode(&control()), Wire::new(Kind::Control).variant(0).str("operator asked").0),
        (encode(&Control::Snapshot), Wire::new(Kind::Control).variant(1).0),
        (encode(&insert_ack()), Wire::new(Kind::InsertAck).u64(0x0123_4567_89ab_cdef).u64(13).bool(true).bool(false).0),
    ];
    for (encoded, documented) in layouts {
        assert_eq!(encoded, documented);
    }
}

/// The totals stated with each message in docs/protocol.md.
#[test]
fn documented_sizes_match_the_encoder() {
    let len = |name: &str| name.len();
    let reply = claim_reply();
    assert_eq!(encode(&ClaimRequest { actor: "actor-3".into() }).len(), 13 + len("actor-3"));
    assert_eq!(encode(&reply).len(), 49 + len(&reply.env_id) + len(&reply.spec.name) + 8 * reply.spec.act_dim as usize);
    let a = len("actor-3");
    assert_eq!(encode(&env_command(StepCommand::Reset { seed: 1 })).len(), 37 + a);
    assert_eq!(encode(&env_command(StepCommand::Act(vec![0.0; 6]))).len(), 37 + a + 4 * 6);
    assert_eq!(encode(&env_command(StepCommand::Release)).len(), 29 + a);
    assert_eq!(encode(&observed(vec![0.0; 11], 1.0)).len(), 44 + 4 * 11);
    let mut standing = observed(vec![0.0; 11], 1.0);
    if let StepOutcome::Observed { distance, .. } = &mut standing.outcome {
        *distance = None;
    }
    assert_eq!(encode(&standing).len(), 40 + 4 * 11);
    let failed = EnvReply { episode: 0, step: 0, outcome: StepOutcome::Failed { reason: "lost".into() } };
    assert_eq!(encode(&failed).len(), 29 + 4);
    for c in chunks() {
        let (n, o, act) = (c.len(), c.obs_dim as usize, c.act_dim as usize);
        let summary = if c.episode_end.is_some() { 12 } else { 0 };
        assert_eq!(encode(&c).len(), 111 + a + 8 * n * o + 4 * n * act + 6 * n + summary);
    }
    assert_eq!(encode(&SampleRequest { batch_size: 1, history_length: 2, drawn: 0 }).len(), 21);
    for (b, l, o, act) in [(1, 1, 1, 1), (3, 2, 2, 1), (2, 0, 3, 1), (4, 5, 0, 2)] {
        let (w, bo, ba, bw) = (l.max(1), b * o, b * act, b * l.max(1));
        let expected = 121 + 8 * bo + 4 * ba + 16 * b + 8 * bw * o + 8 * bw * act;
        assert_eq!(encode(&SampleReply::Batch(batch(b, l, o, act))).len(), expected as usize, "{b} {w} {o} {act}");
    }
    assert_eq!(encode(&SampleReply::NotYet { inserted: 0 }).len(), 17);
    assert_eq!(encode(&SampleReply::Finished { inserted: 0 }).len(), 17);
    let snapshot = param_snapshot();
    assert_eq!(encode(&snapshot).len(), 29 + snapshot.safetensors.len());
    assert_eq!(encode(&control()).len(), 17 + len("operator asked"));
    assert_eq!(encode(&Control::Snapshot).len(), 9);
    assert_eq!(encode(&insert_ack()).len(), 23);
}

/// The size formula of docs/protocol.md for a transition chunk.
fn documented_chunk_len(c: &TransitionChunk) -> usize {
    let vec = |entries: usize, width: usize| 8 + entries * width;
    5 + vec(c.actor.len(), 1)
        + 8
        + 8
        + 8
        + 8
        + 8
        + 4
        + 4
        + vec(c.obs.len(), 4)
        + vec(c.act.len(), 4)
        + vec(c.reward.len(), 4)
        + vec(c.next_obs.len(), 4)
        + vec(c.terminated.len(), 1)
        + vec(c.truncated.len(), 1)
        + if c.episode_end.is_some() { 1 + 8 + 4 } else { 1 }
        + 1
}

// ---------------------------------------------------------------------------------------
// JSON metrics
// ---------------------------------------------------------------------------------------

fn metric(body: MetricBody) -> Metric {
    Metric { run: "exp-1".into(), role: "learner".into(), id: "l0".into(), time: 1_700_000_000.25, body }
}

fn update_report() -> UpdateMetrics {
    UpdateMetrics {
        loss_q: 0.5,
        loss_pi: Some(-3.25),
        q1: 10.0,
        q2: Some(9.5),
        act_memory: Some(0.125),
        q1_memory: None,
        q2_memory: None,
        act_memory_range: Some((-1.0, 1.0)),
        q1_memory_range: None,
        q2_memory_range: None,
        act_saturation: Some(0.75),
        entropy: None,
        alpha: Some(0.2),
        skipped_non_finite: false,
    }
}

/// Every metric kind, with the JSON `kind` it must carry.
fn metric_bodies() -> Vec<(&'static str, MetricBody)> {
    vec![
        ("episode", MetricBody::Episode { episode: 3, ret: -150.5, length: 200, actor_steps: 600, params_version: 2 }),
        (
            "actor",
            MetricBody::Actor {
                steps: 600,
                episodes: 3,
                params_version: 2,
                steps_per_sec: 412.5,
                env_timeouts: 0,
                rejected: 1,
                sent: 600,
                unacked: 50,
                resent: 0,
                dropped_unacked: 0,
                params_latency_ms: 3.5,
            },
        ),
        ("env", MetricBody::Env { instances: 4, claimed: 2, steps: 1200, rejected: 0 }),
        (
            "replay",
            MetricBody::Replay {
                size: 1000,
                inserted: 1000,
                sampled: 800,
                insert_rate: 400.0,
                sample_rate: 350.5,
                cut_short: 1,
                rejected: 2,
                stored_by_actor: [("actor0".to_string(), 600), ("actor1".to_string(), 400)].into(),
                duplicates: 3,
                gaps: 0,
                over_budget: 0,
                snapshots: 1,
                samples_per_insert: 0.5,
                held: 2,
                rate_held: 4,
                turned_away: 1,
            },
        ),
        (
            "epoch",
            MetricBody::Epoch {
                epoch: 1,
                env_steps: 5000,
                params_version: 7,
                min_updates: 4000,
                samples_per_insert: 1.0,
                train_returns: vec![-1200.0, -980.5],
                train_lengths: vec![200, 200],
                last: false,
            },
        ),
        (
            "learner",
            MetricBody::Learner {
                updates: 4000,
                updates_per_sec: 95.5,
                wait_share: 0.125,
                params_version: 7,
                skipped_non_finite: 0,
                rejected: 0,
            },
        ),
        (
            "updates",
            MetricBody::Updates { epoch: 1, updates: 2, reports: vec![update_report(), UpdateMetrics::default()] },
        ),
        (
            "test",
            MetricBody::Test {
                epoch: 1,
                env_steps: 5000,
                params_version: 7,
                updates: 4000,
                returns: vec![-300.25],
                lengths: vec![200],
                distances: vec![Some(3.5)],
                last: true,
            },
        ),
        (
            "finished",
            MetricBody::Finished { updates: 4000, env_steps: 5000, reason: "budget reached".into(), over: true },
        ),
    ]
}

#[test]
fn every_metric_kind_round_trips_through_json() {
    for (kind, body) in metric_bodies() {
        let metric = metric(body);
        let json = metric.to_json();
        assert_eq!(Metric::from_json(&json).unwrap(), metric, "{kind}");

        let value: serde_json::Value = serde_json::from_slice(&json).unwrap();
        assert_eq!(value["kind"], kind);
        assert_eq!(value["run"], "exp-1");
        assert_eq!(value["role"], "learner");
        assert_eq!(value["id"], "l0");
        assert_eq!(value["time"], 1_700_000_000.25);
        assert!(value.get("body").is_none(), "the body is flattened into the object");
    }
}

#[test]
fn metric_json_uses_the_documented_field_names() {
    let fields = |body: MetricBody| -> Vec<String> {
        let value: serde_json::Value = serde_json::from_slice(&metric(body).to_json()).unwrap();
        let mut keys: Vec<String> = value.as_object().unwrap().keys().cloned().collect();
        keys.retain(|k| !["run", "role", "id", "time", "kind"].contains(&k.as_str()));
        keys.sort();
        keys
    };
    let documented: [&[&str]; 9] = [
        &["actor_steps", "episode", "length", "params_version", "return"],
        &[
            "dropped_unacked",
            "env_timeouts",
            "episodes",
            "params_latency_ms",
            "params_version",
            "rejected",
            "resent",
            "sent",
            "steps",
            "steps_per_sec",
            "unacked",
        ],
        &["claimed", "instances", "rejected", "steps"],
        &[
            "cut_short",
            "duplicates",
            "gaps",
            "held",
            "insert_rate",
            "inserted",
            "over_budget",
            "rate_held",
            "rejected",
            "sample_rate",
            "sampled",
            "samples_per_insert",
            "size",
            "snapshots",
            "stored_by_actor",
            "turned_away",
        ],
        &[
            "env_steps",
            "epoch",
            "last",
            "min_updates",
            "params_version",
            "samples_per_insert",
            "train_lengths",
            "train_returns",
        ],
        &["params_version", "rejected", "skipped_non_finite", "updates", "updates_per_sec", "wait_share"],
        &["epoch", "reports", "updates"],
        &["distances", "env_steps", "epoch", "last", "lengths", "params_version", "returns", "updates"],
        &["env_steps", "over", "reason", "updates"],
    ];
    for ((kind, body), expected) in metric_bodies().into_iter().zip(documented) {
        assert_eq!(fields(body), expected, "{kind}");
    }

    let report = serde_json::to_value(update_report()).unwrap();
    assert_eq!(report["act_memory_range"], serde_json::json!([-1.0, 1.0]));
    assert_eq!(report["q1_memory"], serde_json::Value::Null);
    assert_eq!(report.as_object().unwrap().len(), 14);
    assert_eq!(report["act_saturation"], serde_json::json!(0.75));
}

#[test]
fn documented_metric_example_matches() {
    let metric = Metric {
        run: "exp-1".into(),
        role: "actor".into(),
        id: "a0".into(),
        time: 1_700_000_000.25,
        body: MetricBody::Episode { episode: 3, ret: -150.5, length: 200, actor_steps: 600, params_version: 2 },
    };
    let documented = r#"{"run":"exp-1","role":"actor","id":"a0","time":1700000000.25,"kind":"episode","episode":3,"return":-150.5,"length":200,"actor_steps":600,"params_version":2}"#;
    assert_eq!(String::from_utf8(metric.to_json()).unwrap(), documented);
}

/// What a client in another language would write: absent optional fields read as null,
/// unknown fields are ignored.
#[test]
fn hand_written_metric_json_is_read() {
    let json = br#"{"run":"r","role":"learner","id":"l0","time":1.5,"kind":"updates","epoch":2,"updates":1,
        "reports":[{"loss_q":0.5,"q1":1.0,"skipped_non_finite":false,"act_memory_range":[0.0,2.0]}],
        "extra":"ignored"}"#;
    let metric = Metric::from_json(json).unwrap();
    let MetricBody::Updates { epoch: 2, updates: 1, reports } = metric.body else { panic!("{metric:?}") };
    assert_eq!(reports[0].act_memory_range, Some((0.0, 2.0)));
    assert_eq!(reports[0].loss_pi, None);

    assert!(Metric::from_json(br#"{"run":"r","role":"x","id":"1","time":0,"kind":"nonsense"}"#).is_err());
    assert!(Metric::from_json(br#"{"run":"r","role":"x","id":"1","time":0}"#).is_err());
}

/// JSON has no NaN: serde_json writes non-finite numbers as `null`, which a required
/// number refuses and an optional one reads as absent.
#[test]
fn non_finite_metric_numbers_become_null() {
    let mut m = metric(MetricBody::Env { instances: 1, claimed: 0, steps: 0, rejected: 0 });
    m.time = f64::NAN;
    let value: serde_json::Value = serde_json::from_slice(&m.to_json()).unwrap();
    assert_eq!(value["time"], serde_json::Value::Null);
    assert!(Metric::from_json(&m.to_json()).is_err());

    let report = UpdateMetrics { loss_pi: Some(f32::INFINITY), ..UpdateMetrics::default() };
    let m = metric(MetricBody::Updates { epoch: 0, updates: 1, reports: vec![report] });
    let MetricBody::Updates { reports, .. } = Metric::from_json(&m.to_json()).unwrap().body else { unreachable!() };
    assert_eq!(reports[0].loss_pi, None);
}

// ---------------------------------------------------------------------------------------
// Properties
// ---------------------------------------------------------------------------------------

fn finite_f32() -> impl Strategy<Value = f32> {
    use prop::num::f32::*;
    POSITIVE | NEGATIVE | NORMAL | SUBNORMAL | ZERO
}

fn finite_f64() -> impl Strategy<Value = f64> {
    use prop::num::f64::*;
    POSITIVE | NEGATIVE | NORMAL | SUBNORMAL | ZERO
}

fn finite_chunk() -> impl Strategy<Value = TransitionChunk> {
    (0u32..4, 0u32..3, 0usize..8).prop_flat_map(|(obs_dim, act_dim, n)| {
        let (o, a) = (obs_dim as usize, act_dim as usize);
        (
            ".{0,12}",
            any::<u64>(),
            any::<u64>(),
            prop::collection::vec(finite_f32(), n * o),
            prop::collection::vec(finite_f32(), n * a),
            prop::collection::vec(finite_f32(), n),
            prop::collection::vec(finite_f32(), n * o),
            prop::collection::vec(any::<bool>(), n),
            prop::collection::vec(any::<bool>(), n),
            prop::option::of((finite_f64(), any::<u32>()).prop_map(|(ret, len)| EpisodeSummary { ret, len })),
            any::<bool>(),
        )
            .prop_map(
                move |(
                    actor,
                    episode,
                    params_version,
                    obs,
                    act,
                    reward,
                    next_obs,
                    terminated,
                    truncated,
                    episode_end,
                    cut_short,
                )| TransitionChunk {
                    actor,
                    life: 1,
                    seq: 2,
                    oldest_kept: 1,
                    episode,
                    params_version,
                    obs_dim,
                    act_dim,
                    obs,
                    act,
                    reward,
                    next_obs,
                    terminated,
                    truncated,
                    episode_end,
                    cut_short,
                },
            )
    })
}

#[derive(Debug, Clone)]
enum Mutation {
    Flip { at: prop::sample::Index, mask: u8 },
    Insert { at: prop::sample::Index, byte: u8 },
    Delete { at: prop::sample::Index },
}

impl Mutation {
    fn apply(&self, bytes: &mut Vec<u8>) {
        match self {
            Mutation::Flip { at, mask } => {
                let at = at.index(bytes.len());
                bytes[at] ^= mask;
            }
            Mutation::Insert { at, byte } => bytes.insert(at.index(bytes.len() + 1), *byte),
            Mutation::Delete { at } => {
                bytes.remove(at.index(bytes.len()));
            }
        }
    }
}

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        (any::<prop::sample::Index>(), 1u8..).prop_map(|(at, mask)| Mutation::Flip { at, mask }),
        (any::<prop::sample::Index>(), any::<u8>()).prop_map(|(at, byte)| Mutation::Insert { at, byte }),
        any::<prop::sample::Index>().prop_map(|at| Mutation::Delete { at }),
    ]
}

proptest! {
    #[test]
    fn random_bytes_never_panic(bytes in prop::collection::vec(any::<u8>(), 0..256)) {
        for kind in KINDS {
            let _ = check_decode_as(kind, &bytes);
        }
    }

    #[test]
    fn random_payloads_behind_a_valid_header_never_panic(
        kind in prop::sample::select(KINDS.to_vec()),
        payload in prop::collection::vec(any::<u8>(), 0..256),
    ) {
        let bytes = [header(kind), payload].concat();
        let _ = check_decode_as(kind, &bytes);
    }

    /// A mutated valid message either decodes to a valid message that re-encodes to the
    /// mutated bytes, or is refused; it never panics.
    #[test]
    fn mutated_messages_never_panic(
        sample in any::<prop::sample::Index>(),
        mutations in prop::collection::vec(mutation(), 1..4),
    ) {
        let (kind, original) = sample.get(&SAMPLES);
        let mut bytes = original.clone();
        for m in &mutations {
            if !bytes.is_empty() {
                m.apply(&mut bytes);
            }
        }
        let _ = check_decode_as(*kind, &bytes);
    }

    #[test]
    fn finite_chunks_round_trip(chunk in finite_chunk()) {
        let bytes = encode(&chunk);
        prop_assert_eq!(bytes.len(), documented_chunk_len(&chunk));
        prop_assert_eq!(decode::<TransitionChunk>(&bytes), Ok(chunk));
    }
}
