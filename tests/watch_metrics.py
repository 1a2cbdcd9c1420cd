"""Watches a Recall run's metrics from Python with nothing but eclipse-zenoh and json.

    python watch_metrics.py tcp/127.0.0.1:7447 <run> <seconds> [<credentials file>]

Prints one JSON object: how many metrics of each kind arrived, the kinds each role sent,
and the mean test return of the last `test` metric. Stops early when the run's recorder
reports that the run is over (`finished` with `over`).
"""

import json
import sys
import time

import zenoh


def main() -> None:
    endpoint, run, seconds = sys.argv[1], sys.argv[2], float(sys.argv[3])
    config = zenoh.Config()
    config.insert_json5("mode", '"client"')
    config.insert_json5("connect/endpoints", json.dumps([endpoint]))
    if len(sys.argv) > 4:
        # A secured router's viewer (docs/security.md): USER:PASSWORD on one line.
        with open(sys.argv[4]) as credentials:
            user, password = credentials.read().strip().split(":", 1)
        config.insert_json5("transport/auth/usrpwd/user", json.dumps(user))
        config.insert_json5("transport/auth/usrpwd/password", json.dumps(password))
    kinds: dict[str, int] = {}
    roles: dict[str, set[str]] = {}
    last_test = None
    with zenoh.open(config) as session:
        subscriber = session.declare_subscriber(f"recall/{run}/metrics/**")
        print("subscribed", file=sys.stderr, flush=True)
        deadline = time.time() + seconds
        while time.time() < deadline:
            sample = subscriber.try_recv()
            if sample is None:
                time.sleep(0.01)
                continue
            metric = json.loads(sample.payload.to_bytes())
            kinds[metric["kind"]] = kinds.get(metric["kind"], 0) + 1
            if metric["kind"] == "test":
                last_test = sum(metric["returns"]) / len(metric["returns"])
            roles.setdefault(metric["role"], set()).add(metric["kind"])
            if metric["kind"] == "finished" and metric.get("over", True):
                break
    print(json.dumps({
        "kinds": kinds,
        "roles": {role: sorted(seen) for role, seen in roles.items()},
        "last_test_return": last_test,
    }))


if __name__ == "__main__":
    main()
