"""Throughput of a deployment: env steps/s and learner updates/s of TD3 on Hopper with 1, 2
and 4 actors, under Docker Compose and as local processes on loopback, side by side in one
run, and the time from start to the learner's first update (docs/benchmarks.md).

    bash deploy/build-image.sh && python3 deploy/bench.py [--seconds 30] [--actors 1,2,4]

Needs only the standard library, the release binary and the image recall:local. The compose
cases run secured, as the compose file does; the local processes on an open router. Each case
runs a fresh run that never reaches its budget, measured over `--seconds` after a warm-up
of 20 s; everything it starts is stopped and removed at the end of the case.
"""

import argparse
import json
import os
import pathlib
import shutil
import socket
import subprocess
import tempfile
import threading
import time

REPO = pathlib.Path(__file__).resolve().parent.parent
RECALL = str(REPO / "target/release/recall")
CONFIG = """exp_name = "bench-deploy"
task = "Hopper"
[algo]
name = "td3"
[train]
schedule = "async"
total_steps = 10000000
start_steps = 1000
update_after = 1000
steps_per_epoch = 1000000
test_episodes = 1
"""
WARM_UP = 20.0


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def compose_program() -> list[str]:
    plugin = subprocess.run(["docker", "compose", "version"], capture_output=True).returncode == 0
    return ["docker", "compose"] if plugin else ["docker-compose"]


class Watch:
    """`recall watch --json` on the run, its metrics kept with their arrival time."""

    def __init__(self, endpoint: str, login: list[str]):
        self.metrics: list[tuple[float, dict]] = []
        self.process = subprocess.Popen(
            [RECALL, "watch", "--run", "r1", "--json", "--connect", endpoint, *login],
            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self):
        for line in self.process.stdout:
            try:
                self.metrics.append((time.time(), json.loads(line)))
            except json.JSONDecodeError:
                pass

    def stop(self):
        self.process.kill()
        self.process.wait()

    def newest(self, kind: str, before: float) -> dict | None:
        found = [m for t, m in self.metrics if m["kind"] == kind and t <= before]
        return found[-1] if found else None

    def first_update(self) -> float | None:
        return next((t for t, m in self.metrics if m["kind"] == "learner" and m["updates"] > 0), None)


def rates(watch: Watch, start: float, seconds: float) -> tuple[float, float]:
    begin, end = start + WARM_UP, start + WARM_UP + seconds
    first, last = watch.newest("replay", begin), watch.newest("replay", end)
    steps = (last["inserted"] - first["inserted"]) / (last["time"] - first["time"])
    first, last = watch.newest("learner", begin), watch.newest("learner", end)
    updates = (last["updates"] - first["updates"]) / (last["time"] - first["time"])
    return steps, updates


def measure(start_roles, stop_roles, endpoint: str, seconds: float, login: list[str]) -> tuple[float, float, float]:
    start = time.time()
    start_roles()
    watch = Watch(endpoint, login)
    try:
        time.sleep(WARM_UP + seconds + 2)
        steps, updates = rates(watch, start, seconds)
        first = watch.first_update()
        return steps, updates, (first - start) if first else float("nan")
    finally:
        watch.stop()
        stop_roles()


def compose_case(actors: int, seconds: float, workdir: pathlib.Path) -> tuple[float, float, float]:
    port = free_port()
    secrets = workdir / "secrets"
    subprocess.run(["bash", str(REPO / "deploy/make-secrets.sh"), "--out", str(secrets)], check=True,
                   capture_output=True)
    env = dict(os.environ, RECALL_CONFIG=str(workdir / "run.toml"), RECALL_RUNS=str(workdir / "runs"),
               RECALL_RUN="r1", RECALL_PORT=str(port), RECALL_SECRETS=str(secrets))
    base = compose_program() + ["-f", str(REPO / "deploy/docker-compose.yml"), "-p", f"recall-bench-{actors}"]

    def up():
        subprocess.run(base + ["up", "-d", "--scale", "env=1", "--scale", f"actor={actors}"],
                       env=env, check=True, capture_output=True)

    def down():
        subprocess.run(base + ["down", "--volumes", "--remove-orphans", "--timeout", "5"], env=env,
                       capture_output=True)

    return measure(up, down, f"tcp/127.0.0.1:{port}", seconds, ["--credentials", str(secrets / "viewer.cred")])


def local_case(actors: int, seconds: float, workdir: pathlib.Path) -> tuple[float, float, float]:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    processes: list[subprocess.Popen] = []
    role = ["--run", "r1", "--connect", endpoint]
    config = str(workdir / "run.toml")

    def spawn(*args):
        processes.append(subprocess.Popen([RECALL, *args], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                          cwd=workdir))

    def up():
        spawn("router", "--listen", endpoint)
        time.sleep(0.3)
        spawn("env", "serve", config, *role, "--instances", "4")
        spawn("replay", config, *role)
        spawn("learner", config, *role, "--runs-dir", str(workdir / "runs"))
        spawn("evaluator", config, *role)
        for _ in range(actors):
            spawn("actor", config, *role)

    def down():
        for process in processes:
            process.kill()
            process.wait()

    return measure(up, down, endpoint, seconds, [])


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--seconds", type=float, default=30.0)
    parser.add_argument("--actors", default="1,2,4")
    args = parser.parse_args()
    print("| actors | where | env steps/s | updates/s | start to first update (s) |")
    print("| --- | --- | --- | --- | --- |")
    for actors in [int(a) for a in args.actors.split(",")]:
        for where, case in [("compose", compose_case), ("local processes", local_case)]:
            workdir = pathlib.Path(tempfile.mkdtemp())
            (workdir / "run.toml").write_text(CONFIG)
            try:
                steps, updates, first = case(actors, args.seconds, workdir)
            finally:
                # The learner's container writes as root; the test user can remove it.
                shutil.rmtree(workdir, ignore_errors=True)
            print(f"| {actors} | {where} | {steps:.0f} | {updates:.1f} | {first:.1f} |", flush=True)


if __name__ == "__main__":
    main()
