"""The hand-written codec against docs/protocol.md: every worked example's bytes, the
sizes the page gives, and the decoder's refusals."""

import re
import struct
import unittest
from pathlib import Path

import numpy as np

from recall_env import codec

PROTOCOL = Path(__file__).resolve().parents[3] / "docs" / "protocol.md"


def worked_examples() -> dict:
    """`{title: (stated size, bytes)}` of the page's worked examples."""
    text = PROTOCOL.read_text(encoding="utf-8")
    section = text.split("\n## Worked examples\n", 1)[1].split("\n## ", 1)[0]
    examples = {}
    for title, size, block in re.findall(
        r"^`([^\n]+)`, (\d+) bytes:\n\n```text\n(.*?)```", section, re.MULTILINE | re.DOTALL
    ):
        data = bytearray()
        for line in block.splitlines():
            for token in line.split():
                if not re.fullmatch(r"[0-9a-f]{2}", token):
                    break
                data.append(int(token, 16))
        examples[title] = (int(size), bytes(data))
    return examples


def env_command_example():
    return codec.EnvCommand("a1", 7, 3, codec.Act(np.array([1.0, -0.5], dtype=np.float32)))


def claim_reply_example():
    return codec.ClaimReply("e0_1", codec.TaskSpecMsg("Pendulum", 3, 1, [-2.0], [2.0], 200))


def env_reply_example():
    return codec.EnvReply(7, 3, codec.Observed(np.array([1.0, 0.0, -0.5], dtype=np.float32), -0.25, False, True, None))


class WorkedExamples(unittest.TestCase):
    def setUp(self):
        self.examples = worked_examples()

    def example(self, prefix: str) -> bytes:
        ((size, data),) = [v for k, v in self.examples.items() if k.startswith(prefix)]
        self.assertEqual(len(data), size, f"{prefix}: the page's byte count")
        return data

    def test_the_page_has_the_examples_this_test_knows(self):
        kinds = sorted(title.split(" ", 1)[0] for title in self.examples)
        self.assertEqual(kinds, ["ClaimReply", "EnvCommand", "EnvReply", "SampleRequest"])

    def test_env_command(self):
        data = self.example("EnvCommand")
        self.assertEqual(codec.encode_env_command(env_command_example()), data)
        decoded = codec.decode_env_command(data)
        self.assertEqual((decoded.actor, decoded.episode, decoded.step), ("a1", 7, 3))
        self.assertEqual(decoded.command.action.tolist(), [1.0, -0.5])

    def test_claim_reply(self):
        data = self.example("ClaimReply")
        self.assertEqual(codec.encode_claim_reply(claim_reply_example()), data)
        decoded = codec.decode_claim_reply(data)
        self.assertEqual(decoded.env_id, "e0_1")
        spec = decoded.spec
        self.assertEqual((spec.name, spec.obs_dim, spec.act_dim, spec.max_episode_steps), ("Pendulum", 3, 1, 200))
        self.assertEqual((list(spec.action_low), list(spec.action_high)), ([-2.0], [2.0]))

    def test_env_reply(self):
        data = self.example("EnvReply")
        self.assertEqual(codec.encode_env_reply(env_reply_example()), data)
        decoded = codec.decode_env_reply(data)
        outcome = decoded.outcome
        self.assertEqual((decoded.episode, decoded.step), (7, 3))
        self.assertEqual(outcome.obs.tolist(), [1.0, 0.0, -0.5])
        self.assertEqual(
            (outcome.reward, outcome.terminated, outcome.truncated, outcome.distance), (-0.25, False, True, None)
        )

    def test_the_python_snippet_on_the_page_is_the_first_example(self):
        payload = (
            struct.pack("<Q", 2)
            + b"a1"
            + struct.pack("<QI", 7, 3)
            + struct.pack("<I", 1)
            + struct.pack("<Q", 2)
            + struct.pack("<2f", 1.0, -0.5)
        )
        self.assertEqual(b"RC" + struct.pack("<HB", 4, 3) + payload, self.example("EnvCommand"))


class Sizes(unittest.TestCase):
    """The totals of the message tables: ClaimRequest 13 + a, ClaimReply 49 + e + m + 8A,
    EnvCommand 37 + a / 37 + a + 4k / 29 + a, EnvReply 40 + 4k (44 + 4k), Failed 29 + r."""

    def test_sizes(self):
        self.assertEqual(len(codec.encode_claim_request(codec.ClaimRequest("actor-3"))), 13 + 7)
        spec = codec.TaskSpecMsg("Ant", 27, 8, [-1.0] * 8, [1.0] * 8, 1000)
        self.assertEqual(len(codec.encode_claim_reply(codec.ClaimReply("env0_12", spec))), 49 + 7 + 3 + 64)
        for command, size in [
            (codec.Reset(9), 37),
            (codec.Act(np.zeros(6, np.float32)), 37 + 24),
            (codec.Release(), 29),
        ]:
            self.assertEqual(len(codec.encode_env_command(codec.EnvCommand("a0", 1, 0, command))), size + 2)
        obs = np.zeros(17, np.float32)
        self.assertEqual(len(codec.encode_env_reply(codec.EnvReply(1, 2, codec.Observed(obs, 1.0)))), 40 + 68)
        self.assertEqual(
            len(codec.encode_env_reply(codec.EnvReply(1, 2, codec.Observed(obs, 1.0, distance=0.5)))), 44 + 68
        )
        self.assertEqual(len(codec.encode_env_reply(codec.EnvReply(1, 2, codec.Failed("nan")))), 29 + 3)


class Refusals(unittest.TestCase):
    """What the decoder refuses, as docs/protocol.md's 'What the decoder refuses' lists it."""

    def refused(self, decoder, data: bytes, words: str):
        with self.assertRaises(codec.DecodeError) as caught:
            decoder(data)
        self.assertIn(words, str(caught.exception))

    def test_envelope(self):
        good = codec.encode_env_command(env_command_example())
        self.refused(codec.decode_env_command, good[:4], "shorter than the 5-byte envelope")
        self.refused(codec.decode_env_command, b"XX" + good[2:], "not a Recall message")
        self.refused(codec.decode_env_command, good[:2] + struct.pack("<H", 5) + good[4:], "protocol version 5")
        self.refused(codec.decode_env_command, codec.encode_env_reply(env_reply_example()), "message kind 4")

    def test_payload(self):
        good = codec.encode_env_command(env_command_example())
        self.refused(codec.decode_env_command, good[:-1], "ends early")
        self.refused(codec.decode_env_command, good + b"\x00", "1 bytes after the end")
        unknown = bytearray(good)
        unknown[25 + 2 : 29 + 2] = struct.pack("<I", 3)
        self.refused(codec.decode_env_command, bytes(unknown), "unknown variant 3")
        nan = codec.encode_env_command(codec.EnvCommand("a1", 7, 3, codec.Act(np.array([np.nan], np.float32))))
        self.refused(codec.decode_env_command, nan, "non-finite")
        huge = good[:5] + struct.pack("<Q", 1 << 40) + good[13:]
        self.refused(codec.decode_env_command, huge, "ends early")

    def test_replies(self):
        reply = bytearray(codec.encode_env_reply(env_reply_example()))
        reply[-2] = 2
        self.refused(codec.decode_env_reply, bytes(reply), "bool byte 2")
        reply = bytearray(codec.encode_env_reply(env_reply_example()))
        reply[-1] = 2
        self.refused(codec.decode_env_reply, bytes(reply), "Option tag 2")
        inf = codec.EnvReply(1, 1, codec.Observed(np.zeros(3, np.float32), float("inf")))
        self.refused(codec.decode_env_reply, codec.encode_env_reply(inf), "`reward`")
        flipped = codec.ClaimReply("e", codec.TaskSpecMsg("P", 3, 1, [2.0], [-2.0], 200))
        self.refused(codec.decode_claim_reply, codec.encode_claim_reply(flipped), "low bound is above")
        short = codec.ClaimReply("e", codec.TaskSpecMsg("P", 3, 2, [2.0], [-2.0], 200))
        self.refused(codec.decode_claim_reply, codec.encode_claim_reply(short), "act_dim 2")
        bad_utf8 = codec.encode_claim_request(codec.ClaimRequest("ab"))[:-2] + b"\xff\xfe"
        self.refused(codec.decode_claim_request, bad_utf8, "invalid UTF-8")

    def test_round_trips(self):
        for message in [codec.Stop("budget reached"), codec.Snapshot()]:
            self.assertEqual(codec.decode_control(codec.encode_control(message)), message)
        failed = codec.EnvReply(4, 9, codec.Failed("simulator NaN"))
        self.assertEqual(codec.decode_env_reply(codec.encode_env_reply(failed)), failed)
        reset = codec.EnvCommand("a0.3", 2, 0, codec.Reset(2**64 - 1))
        self.assertEqual(codec.decode_env_command(codec.encode_env_command(reset)), reset)


if __name__ == "__main__":
    unittest.main()
