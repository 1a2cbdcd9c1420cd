"""The simulator-env role in Python, as `recall env serve` plays it
(crates/recall-node/src/env_server.rs): hosts instances `<id>_<i>`, answers claims on
`env/claim` while one is free, steps each for the actor holding it on
`env/<id>/action` → `env/<id>/step`, declares `alive/env/<id>`, and frees an instance on
`Release` from its holder, when the holder's `alive/actor/<id>` token goes, or when its
claim has seen no command for 30 s. Malformed messages are counted (`rejected` in the
`env` metric, once a second on `metrics/env/<id>`) and dropped; a `Control::Stop` ends it.
"""

from __future__ import annotations

import json
import logging
import queue
import signal
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import zenoh

from . import codec
from .tasks import Instance

CLAIM_LEASE_SECS = 30.0
log = logging.getLogger("recall_env")

# Faults the server can be told to inject, for tests of the actor's refusals.
FAULTS = ("nan-obs", "bad-claim")


@dataclass
class Claim:
    actor: str
    last_seen: float


@dataclass
class Hosted:
    id: str
    instance: Instance
    claim: Claim | None = None


class Rejections:
    """Counts refused messages; the first ten and then every thousandth are logged."""

    def __init__(self):
        self.count = 0

    def decode(self, decoder, data: bytes, topic: str):
        try:
            return decoder(data)
        except codec.DecodeError as error:
            self.count += 1
            if self.count <= 10 or self.count % 1000 == 0:
                log.warning("refused a message on %s: %s (rejected=%d)", topic, error, self.count)
            return None


class EnvServer:
    """Serves `instances` copies made by `make_instance` on `session` for run `run`."""

    def __init__(
        self,
        session: zenoh.Session,
        run: str,
        server_id: str,
        make_instance: Callable[[], Instance],
        instances: int,
        fault: str | None = None,
        fault_every: int = 10,
    ):
        for chunk in (run, server_id):
            if not chunk or not all(c.isascii() and (c.isalnum() or c in "-_.") for c in chunk):
                raise ValueError(f"`{chunk}` cannot be used in a key: use letters, digits, `-`, `_` and `.` only")
        if fault is not None and fault not in FAULTS:
            raise ValueError(f"unknown fault `{fault}`; known: {', '.join(FAULTS)}")
        self.session, self.run, self.id = session, run, server_id
        self.root = f"recall/{run}"
        self.pool = [Hosted(f"{server_id}_{i}", make_instance()) for i in range(instances)]
        self.spec = self.pool[0].instance.spec
        self.fault, self.fault_every = fault, max(1, fault_every)
        self.events: queue.Queue[tuple] = queue.Queue()
        self.rejections = Rejections()
        self.steps = 0
        self.stopped = threading.Event()

    # --- Zenoh -------------------------------------------------------------------------

    def _declare(self) -> list:
        put = self.events.put
        keep = []
        for i, hosted in enumerate(self.pool):
            keep.append(
                self.session.declare_subscriber(
                    f"{self.root}/env/{hosted.id}/action",
                    lambda sample, i=i: put(("command", i, sample.payload.to_bytes())),
                )
            )

        def actor_gone(sample):
            if sample.kind == zenoh.SampleKind.DELETE:
                put(("gone", str(sample.key_expr).rsplit("/", 1)[-1]))

        keep.append(self.session.liveliness().declare_subscriber(f"{self.root}/alive/actor/*", actor_gone))
        keep.append(
            self.session.declare_subscriber(f"{self.root}/control", lambda s: put(("control", s.payload.to_bytes())))
        )
        keep.append(self.session.declare_queryable(f"{self.root}/env/claim", lambda query: put(("claim", query))))
        keep.append(self.session.liveliness().declare_token(f"{self.root}/alive/env/{self.id}"))
        return keep

    def _put(self, key: str, payload: bytes) -> None:
        self.session.put(key, payload, congestion_control=zenoh.CongestionControl.BLOCK, priority=zenoh.Priority.DATA)

    def serve(self) -> None:
        """Runs until a `Control::Stop` or `stop()`."""
        declared = self._declare()
        log.info("env server up: server_id=%s instances=%d task=%s", self.id, len(self.pool), self.spec.name)
        last_report = 0.0
        try:
            while not self.stopped.is_set():
                try:
                    self._handle(self.events.get(timeout=0.1))
                except queue.Empty:
                    pass
                if time.monotonic() - last_report >= 1.0:
                    last_report = time.monotonic()
                    self._expire_leases()
                    self._report()
        finally:
            for entity in reversed(declared):
                entity.undeclare()
            log.info("env server stopped: server_id=%s", self.id)

    def stop(self) -> None:
        self.stopped.set()

    # --- events ------------------------------------------------------------------------

    def _handle(self, event: tuple) -> None:
        kind = event[0]
        if kind == "claim":
            with event[1] as query:
                self._answer_claim(query)
        elif kind == "command":
            command = self.rejections.decode(codec.decode_env_command, event[2], "env/action")
            if command is not None:
                self.steps += isinstance(command.command, codec.Act)
                self._execute(self.pool[event[1]], command)
        elif kind == "gone":
            for hosted in self.pool:
                if hosted.claim and hosted.claim.actor == event[1]:
                    log.info("actor gone: instance freed: actor=%s env=%s", event[1], hosted.id)
                    hosted.claim = None
        elif kind == "control":
            try:
                message = codec.decode_control(event[1])
            except codec.DecodeError as error:
                log.warning("ignored a malformed control message: %s", error)
                return
            if isinstance(message, codec.Stop):
                log.info("stop requested: %s", message.reason)
                self.stop()

    def _answer_claim(self, query: zenoh.Query) -> None:
        payload = query.payload.to_bytes() if query.payload is not None else b""
        request = self.rejections.decode(codec.decode_claim_request, payload, "env/claim")
        if request is None:
            return
        free = next((h for h in self.pool if h.claim is None), None)
        if free is None:
            log.debug("no free instance for %s", request.actor)
            return
        free.claim = Claim(request.actor, time.monotonic())
        spec = self.spec
        if self.fault == "bad-claim":
            spec = codec.TaskSpecMsg(
                spec.name, spec.obs_dim, spec.act_dim, spec.action_high, spec.action_low, spec.max_episode_steps
            )
        try:
            query.reply(f"{self.root}/env/claim", codec.encode_claim_reply(codec.ClaimReply(free.id, spec)))
        except zenoh.ZError as error:
            log.warning("could not answer a claim: %s", error)
            free.claim = None
            return
        log.info("instance claimed: actor=%s env=%s", request.actor, free.id)

    def _execute(self, hosted: Hosted, command: codec.EnvCommand) -> None:
        claim = hosted.claim
        if claim is None or claim.actor != command.actor:
            outcome = codec.Failed(f"instance {hosted.id} is not claimed by {command.actor}")
        elif isinstance(command.command, codec.Release):
            hosted.claim = None
            return
        elif isinstance(command.command, codec.Reset):
            claim.last_seen = time.monotonic()
            outcome = hosted.instance.reset(command.command.seed)
        else:
            claim.last_seen = time.monotonic()
            outcome = hosted.instance.step(np.asarray(command.command.action, dtype=np.float32))
        reply = codec.encode_env_reply(codec.EnvReply(command.episode, command.step, outcome))
        spoil = (
            self.fault == "nan-obs" and isinstance(outcome, codec.Observed) and isinstance(command.command, codec.Act)
        )
        if spoil and self.steps % self.fault_every == 0:
            # The first observation entry follows the header, episode, step, variant and count.
            reply = reply[:29] + np.float32(np.nan).tobytes() + reply[33:]
        try:
            self._put(f"{self.root}/env/{hosted.id}/step", reply)
        except zenoh.ZError as error:
            log.warning("could not send a step: env=%s: %s", hosted.id, error)

    def _expire_leases(self) -> None:
        now = time.monotonic()
        for hosted in self.pool:
            if hosted.claim and now - hosted.claim.last_seen > CLAIM_LEASE_SECS:
                log.info("claim lease expired: instance freed: env=%s", hosted.id)
                hosted.claim = None

    def _report(self) -> None:
        metric = {
            "run": self.run,
            "role": "env",
            "id": self.id,
            "time": time.time(),
            "kind": "env",
            "instances": len(self.pool),
            "claimed": sum(h.claim is not None for h in self.pool),
            "steps": self.steps,
            "rejected": self.rejections.count,
        }
        try:
            self.session.put(f"{self.root}/metrics/env/{self.id}", json.dumps(metric))
        except zenoh.ZError as error:
            log.warning("could not publish a metric: %s", error)


def zenoh_config(args) -> zenoh.Config:
    """The Zenoh config of the connection flags, as `recall`'s roles make it
    (crates/recall-node/src/connection.rs)."""
    config = zenoh.Config.from_file(args.zenoh_config) if args.zenoh_config else zenoh.Config()
    mode = args.mode or ("client" if args.connect else "peer")
    config.insert_json5("mode", json.dumps(mode))
    config.insert_json5("connect/endpoints", json.dumps(args.connect))
    if args.listen or mode != "router":
        config.insert_json5("listen/endpoints", json.dumps(args.listen))
    config.insert_json5("scouting/multicast/enabled", json.dumps(bool(args.multicast_scouting)))
    if args.credentials:
        user, password = read_credentials(args.credentials)
        config.insert_json5("transport/auth/usrpwd/user", json.dumps(user))
        config.insert_json5("transport/auth/usrpwd/password", json.dumps(password))
    if args.tls_ca:
        config.insert_json5("transport/link/tls/root_ca_certificate", json.dumps(args.tls_ca))
    if args.tls_cert and args.tls_key:
        for side in ("listen", "connect"):
            config.insert_json5(f"transport/link/tls/{side}_certificate", json.dumps(args.tls_cert))
            config.insert_json5(f"transport/link/tls/{side}_private_key", json.dumps(args.tls_key))
        if mode != "router":
            config.insert_json5("transport/link/tls/enable_mtls", "true")
    for item in args.cfg:
        key, colon, value = item.partition(":")
        if not colon:
            raise ValueError(f"--cfg `{item}` must look like KEY:JSON5, e.g. scouting/multicast/enabled:false")
        config.insert_json5(key, value)
    return config


def read_credentials(path: str) -> tuple[str, str]:
    """The `USER:PASSWORD` line of a credentials file (docs/security.md)."""
    try:
        with open(path, encoding="utf-8") as file:
            text = file.read().strip()
    except OSError as error:
        raise ValueError(f"--credentials {path}: cannot read it: {error}") from error
    user, colon, password = text.partition(":")
    if not (colon and user and password) or "\n" in text:
        raise ValueError(f"--credentials {path}: the file must hold one line USER:PASSWORD")
    return user, password


def serve_forever(args, make_instance: Callable[[], Instance]) -> None:
    """Opens the session the flags describe and serves until stopped (or SIGINT, SIGTERM)."""
    with zenoh.open(zenoh_config(args)) as session:
        server = EnvServer(session, args.run, args.id, make_instance, args.instances, args.fault, args.fault_every)
        for number in (signal.SIGINT, signal.SIGTERM):
            signal.signal(number, lambda *_: server.stop())
        server.serve()
