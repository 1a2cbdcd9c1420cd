"""The env server's messages of Recall's wire protocol (docs/protocol.md), by hand.

Every message is the envelope `b"RC"`, the version as u16 LE and a kind byte, then the
payload in bincode 2's fixed-int little-endian layout: integers fixed width, strings and
vectors prefixed by a u64 count, enums by a u32 variant index, `Option` by a u8 tag.
Decoding refuses what `recall_proto::decode` refuses: another magic, version or kind, a
payload that ends early or has bytes left, a bad bool or tag, invalid UTF-8, a non-finite
float, bounds that disagree with `act_dim`.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

MAGIC = b"RC"
PROTOCOL_VERSION = 4
MAX_MESSAGE_BYTES = 64 << 20

CLAIM_REQUEST, CLAIM_REPLY, ENV_COMMAND, ENV_REPLY, CONTROL = 1, 2, 3, 4, 9


class DecodeError(ValueError):
    """A message the protocol refuses; the server counts it in `rejected` and drops it."""


@dataclass
class ClaimRequest:
    actor: str


@dataclass
class TaskSpecMsg:
    name: str
    obs_dim: int
    act_dim: int
    action_low: Sequence[float]
    action_high: Sequence[float]
    max_episode_steps: int


@dataclass
class ClaimReply:
    env_id: str
    spec: TaskSpecMsg


@dataclass
class Reset:
    seed: int


@dataclass
class Act:
    action: np.ndarray


@dataclass
class Release:
    pass


@dataclass
class EnvCommand:
    actor: str
    episode: int
    step: int
    command: Reset | Act | Release


@dataclass
class Observed:
    obs: np.ndarray
    reward: float
    terminated: bool = False
    truncated: bool = False
    distance: float | None = None


@dataclass
class Failed:
    reason: str


@dataclass
class EnvReply:
    episode: int
    step: int
    outcome: Observed | Failed


@dataclass
class Stop:
    reason: str


@dataclass
class Snapshot:
    pass


# --- writing -------------------------------------------------------------------------


def _header(kind: int) -> bytes:
    return MAGIC + struct.pack("<HB", PROTOCOL_VERSION, kind)


def _string(text: str) -> bytes:
    raw = text.encode("utf-8")
    return struct.pack("<Q", len(raw)) + raw


def _f32s(values) -> bytes:
    array = np.asarray(values, dtype="<f4").reshape(-1)
    return struct.pack("<Q", array.size) + array.tobytes()


def encode_claim_request(message: ClaimRequest) -> bytes:
    return _header(CLAIM_REQUEST) + _string(message.actor)


def encode_claim_reply(message: ClaimReply) -> bytes:
    spec = message.spec
    return (
        _header(CLAIM_REPLY)
        + _string(message.env_id)
        + _string(spec.name)
        + struct.pack("<II", spec.obs_dim, spec.act_dim)
        + _f32s(spec.action_low)
        + _f32s(spec.action_high)
        + struct.pack("<I", spec.max_episode_steps)
    )


def encode_env_command(message: EnvCommand) -> bytes:
    out = _header(ENV_COMMAND) + _string(message.actor) + struct.pack("<QI", message.episode, message.step)
    command = message.command
    if isinstance(command, Reset):
        return out + struct.pack("<IQ", 0, command.seed)
    if isinstance(command, Act):
        return out + struct.pack("<I", 1) + _f32s(command.action)
    return out + struct.pack("<I", 2)


def encode_env_reply(message: EnvReply) -> bytes:
    out = _header(ENV_REPLY) + struct.pack("<QI", message.episode, message.step)
    outcome = message.outcome
    if isinstance(outcome, Failed):
        return out + struct.pack("<I", 1) + _string(outcome.reason)
    out += struct.pack("<I", 0) + _f32s(outcome.obs)
    out += struct.pack("<d??", outcome.reward, bool(outcome.terminated), bool(outcome.truncated))
    if outcome.distance is None:
        return out + b"\x00"
    return out + b"\x01" + struct.pack("<f", outcome.distance)


def encode_control(message: Stop | Snapshot) -> bytes:
    if isinstance(message, Stop):
        return _header(CONTROL) + struct.pack("<I", 0) + _string(message.reason)
    return _header(CONTROL) + struct.pack("<I", 1)


# --- reading -------------------------------------------------------------------------


class _Reader:
    """Reads a payload front to back; running out of bytes is `Malformed`."""

    def __init__(self, data: bytes, kind: str):
        self.data, self.pos, self.kind = data, 0, kind

    def take(self, n: int) -> bytes:
        if n > len(self.data) - self.pos:
            raise DecodeError(f"malformed {self.kind} payload: it ends early")
        chunk = self.data[self.pos : self.pos + n]
        self.pos += n
        return chunk

    def unpack(self, fmt: str):
        return struct.unpack(fmt, self.take(struct.calcsize(fmt)))

    def u32(self) -> int:
        return self.unpack("<I")[0]

    def u64(self) -> int:
        return self.unpack("<Q")[0]

    def boolean(self) -> bool:
        byte = self.take(1)[0]
        if byte > 1:
            raise DecodeError(f"malformed {self.kind} payload: bool byte {byte}")
        return byte == 1

    def string(self) -> str:
        raw = self.take(self.u64())
        try:
            return raw.decode("utf-8")
        except UnicodeDecodeError as error:
            raise DecodeError(f"malformed {self.kind} payload: invalid UTF-8") from error

    def f32s(self) -> np.ndarray:
        count = self.u64()
        if count > (len(self.data) - self.pos) // 4:
            raise DecodeError(f"malformed {self.kind} payload: it ends early")
        return np.frombuffer(self.take(4 * count), dtype="<f4").astype(np.float32)

    def variant(self, count: int) -> int:
        index = self.u32()
        if index >= count:
            raise DecodeError(f"malformed {self.kind} payload: unknown variant {index}")
        return index

    def end(self) -> None:
        if self.pos != len(self.data):
            raise DecodeError(f"{len(self.data) - self.pos} bytes after the end of a {self.kind} message")


def _open(data: bytes, kind: int, name: str) -> _Reader:
    data = bytes(data)
    if len(data) > MAX_MESSAGE_BYTES:
        raise DecodeError(f"message of {len(data)} bytes is larger than the limit")
    if len(data) < 5:
        raise DecodeError(f"message of {len(data)} bytes is shorter than the 5-byte envelope")
    if data[:2] != MAGIC:
        raise DecodeError(f"not a Recall message (magic bytes {data[:2]!r})")
    version = struct.unpack_from("<H", data, 2)[0]
    if version != PROTOCOL_VERSION:
        raise DecodeError(f"protocol version {version}, this client speaks {PROTOCOL_VERSION}")
    if data[4] != kind:
        raise DecodeError(f"message kind {data[4]}, expected {name}")
    return _Reader(data[5:], name)


def _finite(name: str, field: str, *values) -> None:
    for value in values:
        if not np.all(np.isfinite(value)):
            raise DecodeError(f"{name} field `{field}` holds a non-finite number")


def decode_claim_request(data: bytes) -> ClaimRequest:
    reader = _open(data, CLAIM_REQUEST, "ClaimRequest")
    message = ClaimRequest(reader.string())
    reader.end()
    return message


def decode_claim_reply(data: bytes) -> ClaimReply:
    reader = _open(data, CLAIM_REPLY, "ClaimReply")
    env_id, name = reader.string(), reader.string()
    obs_dim, act_dim = reader.u32(), reader.u32()
    low, high = reader.f32s(), reader.f32s()
    spec = TaskSpecMsg(name, obs_dim, act_dim, low, high, reader.u32())
    reader.end()
    if len(low) != act_dim or len(high) != act_dim:
        raise DecodeError(
            f"ClaimReply is inconsistent: bounds of {len(low)}, {len(high)} entries for act_dim {act_dim}"
        )
    _finite("ClaimReply", "action bounds", low, high)
    if np.any(low > high):
        raise DecodeError("ClaimReply is inconsistent: an action's low bound is above its high bound")
    return ClaimReply(env_id, spec)


def decode_env_command(data: bytes) -> EnvCommand:
    reader = _open(data, ENV_COMMAND, "EnvCommand")
    actor, episode, step = reader.string(), reader.u64(), reader.u32()
    variant = reader.variant(3)
    if variant == 0:
        command: Reset | Act | Release = Reset(reader.u64())
    elif variant == 1:
        command = Act(reader.f32s())
    else:
        command = Release()
    reader.end()
    if isinstance(command, Act):
        _finite("EnvCommand", "action", command.action)
    return EnvCommand(actor, episode, step, command)


def decode_env_reply(data: bytes) -> EnvReply:
    reader = _open(data, ENV_REPLY, "EnvReply")
    episode, step = reader.u64(), reader.u32()
    if reader.variant(2) == 1:
        outcome: Observed | Failed = Failed(reader.string())
        reader.end()
        return EnvReply(episode, step, outcome)
    obs = reader.f32s()
    reward = reader.unpack("<d")[0]
    terminated, truncated = reader.boolean(), reader.boolean()
    tag = reader.take(1)[0]
    if tag > 1:
        raise DecodeError(f"malformed EnvReply payload: Option tag {tag}")
    distance = reader.unpack("<f")[0] if tag == 1 else None
    reader.end()
    _finite("EnvReply", "obs", obs)
    _finite("EnvReply", "reward", reward)
    if distance is not None:
        _finite("EnvReply", "distance", distance)
    return EnvReply(episode, step, Observed(obs, reward, terminated, truncated, distance))


def decode_control(data: bytes) -> Stop | Snapshot:
    reader = _open(data, CONTROL, "Control")
    message: Stop | Snapshot = Stop(reader.string()) if reader.variant(2) == 0 else Snapshot()
    reader.end()
    return message
