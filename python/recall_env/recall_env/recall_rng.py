"""Recall's reset rule for Pendulum, in Python: the start state Recall's own `Pendulum`
(crates/recall-env/src/tasks/pendulum.rs) draws for a seed.

Recall seeds `ChaCha8Rng::seed_from_u64(seed)` (rand_core 0.9: the 32-byte key is eight
PCG32 outputs of the seed; counter and stream 0) and draws `θ` from `[-π, π)` and `θ̇`
from `[-1, 1)`, each from one `u64`: its top 52 bits as the mantissa of a number in
`[1, 2)`, minus 1, times the range's width, plus its low end (rand 0.9's uniform `f64`).
"""

from __future__ import annotations

import math
import struct

_M32, _M64 = 0xFFFFFFFF, 0xFFFFFFFFFFFFFFFF


def _pcg32_key(state: int) -> list[int]:
    words = []
    for _ in range(8):
        state = (state * 6364136223846793005 + 11634580027462260723) & _M64
        xorshifted = (((state >> 18) ^ state) >> 27) & _M32
        rot = state >> 59
        words.append(((xorshifted >> rot) | (xorshifted << ((32 - rot) & 31))) & _M32)
    return words


def _rotl(x: int, n: int) -> int:
    return ((x << n) | (x >> (32 - n))) & _M32


def _quarter(s: list[int], a: int, b: int, c: int, d: int) -> None:
    s[a] = (s[a] + s[b]) & _M32
    s[d] = _rotl(s[d] ^ s[a], 16)
    s[c] = (s[c] + s[d]) & _M32
    s[b] = _rotl(s[b] ^ s[c], 12)
    s[a] = (s[a] + s[b]) & _M32
    s[d] = _rotl(s[d] ^ s[a], 8)
    s[c] = (s[c] + s[d]) & _M32
    s[b] = _rotl(s[b] ^ s[c], 7)


def chacha_block(key: list[int], tail: list[int], double_rounds: int) -> list[int]:
    """The 16 output words of one ChaCha block: 8 key words, then `tail`, the four words
    of counter and nonce (rand_chacha: a 64-bit block counter and a 64-bit stream)."""
    initial = [0x61707865, 0x3320646E, 0x79622D32, 0x6B206574, *key, *tail]
    s = list(initial)
    for _ in range(double_rounds):
        _quarter(s, 0, 4, 8, 12)
        _quarter(s, 1, 5, 9, 13)
        _quarter(s, 2, 6, 10, 14)
        _quarter(s, 3, 7, 11, 15)
        _quarter(s, 0, 5, 10, 15)
        _quarter(s, 1, 6, 11, 12)
        _quarter(s, 2, 7, 8, 13)
        _quarter(s, 3, 4, 9, 14)
    return [(x + y) & _M32 for x, y in zip(s, initial)]


def _uniform(bits: int, low: float, high: float) -> float:
    value1_2 = struct.unpack("<d", struct.pack("<Q", (bits >> 12) | 0x3FF0000000000000))[0]
    return (value1_2 - 1.0) * (high - low) + low


def pendulum_start(seed: int) -> tuple[float, float]:
    """`(θ, θ̇)` that Recall's Pendulum starts from after `reset(seed)`."""
    words = chacha_block(_pcg32_key(seed & _M64), [0, 0, 0, 0], double_rounds=4)  # ChaCha8, block 0
    theta_bits = words[0] | (words[1] << 32)
    speed_bits = words[2] | (words[3] << 32)
    return _uniform(theta_bits, -math.pi, math.pi), _uniform(speed_bits, -1.0, 1.0)
