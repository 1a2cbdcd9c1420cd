#!/usr/bin/env python3
"""Recall's learner against its PyTorch twin, side by side on this machine.

For `--rounds` interleaved rounds, every case × layout × threads {1, 2} runs first as
`target/release/recall bench learner --case ... --layout ... --threads ...` and then as
`torch_learner.py` with the same arguments; each round ends with torch's f32 matmul ceiling
on 1 and 2 threads. Prints a Markdown table: updates/s of both (every round), the ratio of
the medians, the GFLOP/s each achieves by the analytic count below, and the machine's
ceiling; with the CPU model and flags, torch's version and the date.

    just bench-vs-torch [--seconds 10] [--rounds 2] [--cases 'LSTM-TD3(5)' TD3]

Run it with the venv's python (target/torch-venv, see the Justfile) on an otherwise idle
machine; each measurement is --seconds long, 2 × 18 × 2 of them at the defaults. On a
loaded machine torch's 2-thread figures collapse (its OpenMP threads spin at their barriers
while the other core is taken), far more than Recall's.
"""

import argparse
import datetime
import json
import os
import platform
import statistics
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.abspath(os.path.join(HERE, "..", "..", ".."))
sys.path.insert(0, HERE)

import torch_learner as twin  # noqa: E402  (the cases and layouts, defined once there)

# ---------------------------------------------------------------------------------------
# FLOPs of one update, counted from the layer sizes.
#
# Only matrix products count (2·m·k·n each); biases, activations, the LSTM's gate
# arithmetic, the losses and Adam are elementwise and left out. A linear layer in→out on n
# rows costs 2·n·in·out forward. Backward it costs, explicitly and only where the update
# asks for it:
#   - the weight gradient dW = gᵀx, 2·n·in·out, when the layer's weights are trained;
#   - the input gradient dx = g·W, 2·n·in·out, when something upstream needs it: not for a
#     layer reading data (the first layer of ME's pre-cell MLP reads the history, CFE's
#     first layer of the actor reads o, of a critic in its own update o ++ a with a from the
#     batch), but yes for the first layer of a frozen critic's CFE in the actor loss, whose
#     input o ++ mu(o, h) carries the actor's gradient.
# The LSTM (hidden H, 4 gates, input width P after the pre-cell MLP, T = max(l, 1) steps,
# batch B): the input projection of all T·B rows is one linear P→4H (its dx goes back into
# the pre-cell MLP); the recurrence runs h_{t-1} W_hhᵀ for t = 1..T-1 (h_{-1} = 0, so step 0
# has no product: Recall skips it, PyTorch/oneDNN computes it on zeros and is not credited
# for it), and backward per such step dh_{t-1} += d_t W_hh and dW_hh += d_tᵀ h_{t-1}.
#
# One update (td3.rs): the target actor on o' and the two target critics on (o', a~),
# forward only; each critic forward and backward (weight gradients everywhere); and every
# policy_delay = 2-th update the actor forward, critic 1 forward through its frozen view, and
# the backward of -mean Q_1 back to the actor's weights: through critic 1 only the input
# gradients on the path from the action (PI, then CFE), none through its memory branch (its
# input is data and its weights are frozen), then the actor's weight gradients and the input
# gradients inside it. The count per update is the critic part plus half the actor part.
# ---------------------------------------------------------------------------------------


def _linear(n, i, o):
    return 2 * n * i * o


def _mlp_layers(in_dim, hidden, out_dim=None):
    dims = [in_dim, *hidden] + ([out_dim] if out_dim is not None else [])
    return list(zip(dims[:-1], dims[1:]))


class _Net:
    """A network as the list of products it runs: (rows, in, out, input-is-data) per linear
    layer, and the LSTM's recurrence (steps with a product, batch, hidden) if recurrent."""

    def __init__(self, case, layout_name, critic):
        algo, l = twin.CASES[case]
        b = twin.BATCH
        obs, act = twin.OBS, twin.ACT
        in_dim = obs + act if critic else obs
        out_dim = 1 if critic else act
        self.linears = []  # (branch, rows, in, out, reads_data)
        self.recurrence = None
        if algo != "lstm-td3":
            for k, (i, o) in enumerate(_mlp_layers(in_dim, twin.MLP_HIDDEN, out_dim)):
                self.linears.append(("mlp", b, i, o, k == 0))
            return
        lay = twin.LAYOUTS[layout_name]
        t, h = max(l, 1), lay["memory_size"]
        step = obs + (act if (not critic or lay["critic_past_actions"]) else 0)
        pre = _mlp_layers(step, lay["memory_pre"])
        for k, (i, o) in enumerate(pre):
            self.linears.append(("memory", t * b, i, o, k == 0))
        p = lay["memory_pre"][-1] if lay["memory_pre"] else step
        self.linears.append(("memory", t * b, p, 4 * h, not pre))
        self.recurrence = (t - 1, b, h)
        current = _mlp_layers(in_dim, lay["current"])
        for k, (i, o) in enumerate(current):
            self.linears.append(("current", b, i, o, k == 0))
        width = h + (lay["current"][-1] if lay["current"] else in_dim)
        for i, o in _mlp_layers(width, lay["integrate"], out_dim):
            self.linears.append(("integrate", b, i, o, False))

    def forward(self):
        f = sum(_linear(n, i, o) for _, n, i, o, _ in self.linears)
        if self.recurrence:
            steps, b, h = self.recurrence
            f += steps * _linear(b, h, 4 * h)
        return f

    def backward_trained(self):
        """Weight gradients everywhere, input gradients wherever the input is not data."""
        f = sum(_linear(n, i, o) * (1 if data else 2) for _, n, i, o, data in self.linears)
        if self.recurrence:
            steps, b, h = self.recurrence
            f += steps * 2 * _linear(b, h, 4 * h)
        return f

    def backward_to_action(self):
        """A frozen critic in the actor loss: input gradients only, on the action's path
        (CFE and PI, or the whole MLP); nothing in the memory branch."""
        return sum(_linear(n, i, o) for branch, n, i, o, _ in self.linears if branch != "memory")


def update_flops(case, layout_name):
    """FLOPs of the critic part (every update), the actor part (every policy_delay-th) and
    their average per update."""
    actor, critic = _Net(case, layout_name, False), _Net(case, layout_name, True)
    critic_part = actor.forward() + 2 * critic.forward() + 2 * (critic.forward() + critic.backward_trained())
    actor_part = actor.forward() + actor.backward_trained() + critic.forward() + critic.backward_to_action()
    return {
        "critic_part": critic_part,
        "actor_part": actor_part,
        "per_update": critic_part + actor_part / twin.POLICY_DELAY,
    }


# ---------------------------------------------------------------------------------------


def cpu_info():
    model, flags = "unknown", set()
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                key, _, value = line.partition(":")
                if key.strip() == "model name" and model == "unknown":
                    model = value.strip()
                elif key.strip() == "flags" and not flags:
                    flags = set(value.split())
    except OSError:
        pass
    present = [f for f in ("avx512f", "avx2", "fma") if f in flags]
    absent = [f for f in ("avx512f", "avx2", "fma") if f not in flags]
    return model, present, absent, os.cpu_count()


def run_json(cmd):
    out = subprocess.run(cmd, capture_output=True, text=True)
    if out.returncode != 0:
        sys.exit(f"{' '.join(cmd)} failed:\n{out.stderr}")
    lines = [line for line in out.stdout.splitlines() if line.startswith("{")]
    if not lines:
        sys.exit(f"{' '.join(cmd)} printed no JSON:\n{out.stdout}\n{out.stderr}")
    return json.loads(lines[-1])


def fmt_rate(values):
    return " / ".join(f"{v:.1f}" for v in values)


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seconds", type=float, default=10.0, help="seconds measured per case and side")
    p.add_argument("--rounds", type=int, default=2)
    p.add_argument("--cases", nargs="+", help="case names or prefixes, e.g. 'LSTM-TD3(5)' TD3")
    p.add_argument("--layouts", nargs="+", choices=list(twin.LAYOUTS), default=list(twin.LAYOUTS))
    p.add_argument("--threads", nargs="+", type=int, default=[1, 2])
    p.add_argument(
        "--torch-adam",
        choices=["default", "foreach", "fused"],
        default="default",
        help="the twin's torch.optim.Adam implementation (default: torch's own choice, as the reference code)",
    )
    p.add_argument("--recall", default=os.path.join(ROOT, "target", "release", "recall"))
    p.add_argument("--json", help="also write every measurement to this file")
    args = p.parse_args()

    cases = [c for c in twin.CASES if not args.cases or any(c == q or c.startswith(q) for q in args.cases)]
    if not cases:
        sys.exit(f"no case matches {args.cases}; known: {', '.join(twin.CASES)}")
    # The layouts differ only in the LSTM-TD3 networks: TD3 runs once, as layout `-`.
    configs = []
    for case in cases:
        layouts = args.layouts if twin.CASES[case][0] == "lstm-td3" else [None]
        for layout in layouts:
            for threads in args.threads:
                configs.append((case, layout, threads))

    twin_script = os.path.join(HERE, "torch_learner.py")
    results = {cfg: {"recall": [], "torch": []} for cfg in configs}
    ceilings = {t: [] for t in args.threads}
    for r in range(args.rounds):
        for case, layout, threads in configs:
            common = ["--case", case, "--seconds", str(args.seconds), "--threads", str(threads)]
            common += ["--layout", layout or "recall"]
            label = f"round {r + 1}: {case} {layout or '-'} {threads} thread(s)"
            print(f"{label}: recall", file=sys.stderr, flush=True)
            results[(case, layout, threads)]["recall"].append(run_json([args.recall, "bench", "learner", *common]))
            print(f"{label}: torch", file=sys.stderr, flush=True)
            torch_cmd = [sys.executable, twin_script, *common, "--adam", args.torch_adam]
            results[(case, layout, threads)]["torch"].append(run_json(torch_cmd))
        for threads in args.threads:
            print(f"round {r + 1}: matmul ceiling, {threads} thread(s)", file=sys.stderr, flush=True)
            ceilings[threads].append(run_json([sys.executable, twin_script, "--matmul", "--threads", str(threads)]))

    import torch

    model, present, absent, cpus = cpu_info()
    print(f"CPU: {model} ({cpus} logical CPUs); flags: {', '.join(present) or 'none'} present", end="")
    print(f", {', '.join(absent)} absent" if absent else "")
    print(
        f"torch {torch.__version__} (Adam: {args.torch_adam}); {datetime.date.today().isoformat()}; "
        f"{platform.platform()}"
    )
    print(f"{args.rounds} round(s) of {args.seconds:g} s per case and side, Recall first in each pair.\n")

    shapes = list(ceilings[args.threads[0]][0]["gflops"])
    best = {t: {s: max(c["gflops"][s] for c in ceilings[t]) for s in shapes} for t in args.threads}
    print("Matmul ceiling (torch f32, best of the rounds), GFLOP/s:\n")
    print("| threads | " + " | ".join(shapes) + " |")
    print("| --- | " + " | ".join("---" for _ in shapes) + " |")
    for t in args.threads:
        print(f"| {t} | " + " | ".join(f"{best[t][s]:.1f}" for s in shapes) + " |")
    print()

    rounds = " / ".join(f"r{k + 1}" for k in range(args.rounds))
    print(
        f"| case | layout | threads | MFLOP/update | torch updates/s ({rounds}) | Recall updates/s ({rounds}) "
        "| Recall / torch (medians) | torch GFLOP/s | Recall GFLOP/s | ceiling GFLOP/s (1024³ / 100×256×512) |"
    )
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for case, layout, threads in configs:
        flops = update_flops(case, layout or "recall")["per_update"]
        res = results[(case, layout, threads)]
        t_rates = [m["updates_per_sec"] for m in res["torch"]]
        r_rates = [m["updates_per_sec"] for m in res["recall"]]
        t_med, r_med = statistics.median(t_rates), statistics.median(r_rates)
        ceiling = " / ".join(f"{best[threads][s]:.0f}" for s in shapes[:2])
        print(
            f"| {case} | {layout or '-'} | {threads} | {flops / 1e6:.1f} | {fmt_rate(t_rates)} | {fmt_rate(r_rates)} "
            f"| {r_med / t_med:.2f} | {t_med * flops / 1e9:.1f} | {r_med * flops / 1e9:.1f} | {ceiling} |"
        )

    print("\nFLOPs per update (matrix products only; see update_flops in bench_vs_torch.py):\n")
    print("| case | layout | critic part | actor part (every 2nd update) | per update |")
    print("| --- | --- | --- | --- | --- |")
    seen = set()
    for case, layout, _ in configs:
        if (case, layout) in seen:
            continue
        seen.add((case, layout))
        f = update_flops(case, layout or "recall")
        print(
            f"| {case} | {layout or '-'} | {f['critic_part'] / 1e6:.1f} M | {f['actor_part'] / 1e6:.1f} M "
            f"| {f['per_update'] / 1e6:.1f} M |"
        )

    if args.json:
        with open(args.json, "w") as f:
            json.dump(
                {
                    "cpu": model,
                    "flags": present,
                    "torch": torch.__version__,
                    "date": datetime.date.today().isoformat(),
                    "seconds": args.seconds,
                    "ceilings": ceilings,
                    "results": [
                        {"case": c, "layout": lay, "threads": t, **results[(c, lay, t)]} for c, lay, t in configs
                    ],
                },
                f,
                indent=1,
            )


if __name__ == "__main__":
    main()
