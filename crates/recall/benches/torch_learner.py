#!/usr/bin/env python3
"""The PyTorch twin of `recall bench learner --case NAME --seconds S --threads T --layout L`.

The same networks and the same TD3 update as Recall's learner (crates/recall-nn,
crates/recall-algo/src/td3.rs), written in PyTorch, at the same sizes: HalfCheetah's
observation 26 and action 6, batch 100, random batches whose histories are all full
(every sample has len = l; l = 0 runs one step on a zero history, as Recall does). It
prints one JSON line like the Rust child: updates/s and the shares of wall time in
forward passes (the rest), backward passes and the optimiser (Adam and polyak).

    python torch_learner.py --case 'LSTM-TD3(5)' --seconds 10 --threads 1 --layout recall
    python torch_learner.py --matmul --threads 2      # torch's f32 matmul ceiling, GFLOP/s
    python torch_learner.py --params [--against CHECKPOINT.safetensors]

Layouts (the LSTM-TD3 cases; TD3 is an MLP [256, 256] either way):
  recall     Recall's defaults (configs/defaults.toml): ME [128] + LSTM 128, CFE [128],
             PI [128, 128], the critics' history with past actions.
  reference  The reference code's sizes: ME [128] + LSTM 128, CFE [128, 128], PI [128],
             the critics' history without past actions (the actor's keeps them).

The update, as td3.rs: y = r + γ (1 - d) min_j Q_j^-(o', a~, h') with
a~ = clamp(mu^-(o', h') + clip(N(0, 0.2), -0.5, 0.5), -1, 1); critic loss
sum_j mean (Q_j - y)², one Adam (lr 1e-3) over both critics; every 2nd update the actor
loss -mean Q_1(o, mu(o, h), h) through a frozen critic (requires_grad off, so neither its
weight gradients nor its memory branch's backward run), Adam (lr 1e-3) on the actor, then
polyak targ ← 0.005 net + 0.995 targ for the actor and both critics. Targets run under
no_grad. Parameter names follow Recall's checkpoints (`memory.pre.0.weight`,
`integrate.out.bias`, ...; the LSTM's carry PyTorch's `_l0` suffix).

Needs torch (the venv of `just bench-vs-torch`: target/torch-venv).
"""

import argparse
import json
import sys
import time

import torch
from torch import nn

OBS, ACT, BATCH = 26, 6, 100
GAMMA, TAU, POLICY_DELAY = 0.99, 0.005, 2
TARGET_NOISE, NOISE_CLIP, LR, ACT_LIMIT = 0.2, 0.5, 1e-3, 1.0
MLP_HIDDEN = [256, 256]

# name -> (algorithm, history length l), as bench.rs's CASES.
CASES = {
    "LSTM-TD3(5)": ("lstm-td3", 5),
    "LSTM-TD3(3)": ("lstm-td3", 3),
    "LSTM-TD3(1)": ("lstm-td3", 1),
    "LSTM-TD3(0)": ("lstm-td3", 0),
    "TD3 [256, 256]": ("td3", 0),
}

LAYOUTS = {
    "recall": {
        "memory_pre": [128],
        "memory_size": 128,
        "current": [128],
        "integrate": [128, 128],
        "critic_past_actions": True,
    },
    "reference": {
        "memory_pre": [128],
        "memory_size": 128,
        "current": [128, 128],
        "integrate": [128],
        "critic_past_actions": False,
    },
}


class Mlp(nn.Module):
    """Linear+ReLU layers `0, 1, ...`, then an optional linear `out` (Recall's mlp.rs)."""

    def __init__(self, in_dim, hidden, out_dim=None):
        super().__init__()
        self.layers = nn.ModuleDict()
        width = in_dim
        for k, h in enumerate(hidden):
            self.layers[str(k)] = nn.Linear(width, h)
            width = h
        if out_dim is not None:
            self.layers["out"] = nn.Linear(width, out_dim)
        self.out_dim = out_dim if out_dim is not None else width
        self.hidden = len(hidden)

    def forward(self, x):
        for k, layer in enumerate(self.layers.values()):
            x = layer(x)
            if k < self.hidden:
                x = torch.relu(x)
        return x

    def named_for_recall(self, prefix):
        return {f"{prefix}.{k}.{n}": p for k, layer in self.layers.items() for n, p in layer.named_parameters()}


class Memory(nn.Module):
    """ME: Linear+ReLU on every history step, then an LSTM; the memory is the LSTM output at
    each sample's last real step, max(len, 1) - 1 (memory.rs)."""

    def __init__(self, step_dim, pre, hidden):
        super().__init__()
        self.pre = Mlp(step_dim, pre)
        self.lstm = nn.LSTM(self.pre.out_dim, hidden, batch_first=True)

    def forward(self, hist, last):
        # hist [B, T, F], zeros after each sample's len; last [B, 1, H]: index of its last
        # real step, broadcast over H for gather.
        out, _ = self.lstm(self.pre(hist))
        return out.gather(1, last).squeeze(1)

    def named_for_recall(self, prefix):
        named = self.pre.named_for_recall(f"{prefix}.pre")
        named.update({f"{prefix}.lstm.{n.removesuffix('_l0')}": p for n, p in self.lstm.named_parameters()})
        return named


class RecurrentNet(nn.Module):
    """PI(ME(h) ++ CFE(o)) for the actor, PI(ME(h) ++ CFE(o ++ a)) with a scalar output for a
    critic (perception.rs, actor.rs, critic.rs)."""

    def __init__(self, layout, step_dim, current_in, out_dim):
        super().__init__()
        self.memory = Memory(step_dim, layout["memory_pre"], layout["memory_size"])
        self.current = Mlp(current_in, layout["current"])
        self.integrate = Mlp(layout["memory_size"] + self.current.out_dim, layout["integrate"], out_dim)

    def features(self, x, hist, last):
        return self.integrate(torch.cat([self.memory(hist, last), self.current(x)], 1))

    def named_for_recall(self, prefix):
        named = self.memory.named_for_recall(f"{prefix}.memory")
        named.update(self.current.named_for_recall(f"{prefix}.current"))
        named.update(self.integrate.named_for_recall(f"{prefix}.integrate"))
        return named


class Actor(nn.Module):
    def __init__(self, algo, layout):
        super().__init__()
        self.recurrent = algo == "lstm-td3"
        if self.recurrent:
            self.net = RecurrentNet(layout, OBS + ACT, OBS, ACT)
        else:
            self.net = Mlp(OBS, MLP_HIDDEN, ACT)

    def forward(self, o, hist=None, last=None):
        x = self.net.features(o, hist, last) if self.recurrent else self.net(o)
        return ACT_LIMIT * torch.tanh(x)

    def named_for_recall(self, prefix):
        return self.net.named_for_recall(prefix if self.recurrent else f"{prefix}.mlp")


class Critic(nn.Module):
    def __init__(self, algo, layout):
        super().__init__()
        self.recurrent = algo == "lstm-td3"
        if self.recurrent:
            step = OBS + (ACT if layout["critic_past_actions"] else 0)
            self.net = RecurrentNet(layout, step, OBS + ACT, 1)
        else:
            self.net = Mlp(OBS + ACT, MLP_HIDDEN, 1)

    def forward(self, o, a, hist=None, last=None):
        x = torch.cat([o, a], 1)
        q = self.net.features(x, hist, last) if self.recurrent else self.net(x)
        return q.squeeze(1)

    def named_for_recall(self, prefix):
        return self.net.named_for_recall(prefix if self.recurrent else f"{prefix}.mlp")


def full_history_batch(gen, l, layout):
    """A batch as bench.rs's full_history_batch: U(-1, 1) everywhere, terminated 0, every
    history len = l. Returned as the tensors the networks read: o, a, r, d, o2, and for the
    actor and the critics the histories [B, T, F] (T = max(l, 1); zeros for l = 0) with the
    gather index of the last real step."""
    u = lambda *shape: torch.rand(*shape, generator=gen) * 2 - 1
    b = {"o": u(BATCH, OBS), "a": u(BATCH, ACT), "r": u(BATCH), "d": torch.zeros(BATCH), "o2": u(BATCH, OBS)}
    steps = max(l, 1)
    hidden = (layout or LAYOUTS["recall"])["memory_size"]
    last = torch.full((BATCH, 1, hidden), steps - 1, dtype=torch.long)
    for key in ("h", "h2"):
        hist_obs, hist_act = u(BATCH, l, OBS), u(BATCH, l, ACT)
        if l == 0:
            hist_obs, hist_act = torch.zeros(BATCH, 1, OBS), torch.zeros(BATCH, 1, ACT)
        b[key + "_actor"] = torch.cat([hist_obs, hist_act], 2).contiguous()
        with_act = layout is None or layout["critic_past_actions"]
        b[key + "_critic"] = b[key + "_actor"] if with_act else hist_obs.contiguous()
    b["last"] = last
    return b


class Td3:
    def __init__(self, algo, layout, adam="default"):
        self.actor = Actor(algo, layout)
        self.critics = [Critic(algo, layout), Critic(algo, layout)]
        self.actor_targ = Actor(algo, layout)
        self.critic_targs = [Critic(algo, layout), Critic(algo, layout)]
        for net, targ in zip([self.actor, *self.critics], [self.actor_targ, *self.critic_targs]):
            targ.load_state_dict(net.state_dict())
            targ.requires_grad_(False)
        self.critic_params = [p for c in self.critics for p in c.parameters()]
        # torch.optim.Adam's own choice on the CPU (the reference code's) is its per-tensor
        # loop; `foreach` and `fused` are its multi-tensor and fused kernels.
        opts = {"default": {}, "foreach": {"foreach": True}, "fused": {"fused": True}}[adam]
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=LR, **opts)
        self.critic_opt = torch.optim.Adam(self.critic_params, lr=LR, **opts)
        self.net_params = [p for n in [self.actor, *self.critics] for p in n.parameters()]
        self.targ_params = [p for n in [self.actor_targ, *self.critic_targs] for p in n.parameters()]
        self.updates = 0
        self.backward = 0.0
        self.optimiser = 0.0

    def update(self, b):
        o, a, r, d, o2, last = b["o"], b["a"], b["r"], b["d"], b["o2"], b["last"]
        with torch.no_grad():
            a2 = self.actor_targ(o2, b["h2_actor"], last)
            eps = (torch.randn_like(a2) * TARGET_NOISE).clamp(-NOISE_CLIP, NOISE_CLIP)
            a2 = (a2 + eps).clamp(-ACT_LIMIT, ACT_LIMIT)
            q_next = torch.min(*[t(o2, a2, b["h2_critic"], last) for t in self.critic_targs])
            y = r + GAMMA * (1 - d) * q_next
        loss_q = sum(((c(o, a, b["h_critic"], last) - y) ** 2).mean() for c in self.critics)
        self.critic_opt.zero_grad(set_to_none=True)
        clock = time.perf_counter()
        loss_q.backward()
        self.backward += time.perf_counter() - clock
        clock = time.perf_counter()
        self.critic_opt.step()
        self.optimiser += time.perf_counter() - clock
        loss_q.item()  # Recall reads the loss (its non-finite check)
        self.updates += 1
        if self.updates % POLICY_DELAY:
            return
        q1 = self.critics[0]
        q1.requires_grad_(False)
        loss_pi = -q1(o, self.actor(o, b["h_actor"], last), b["h_critic"], last).mean()
        self.actor_opt.zero_grad(set_to_none=True)
        clock = time.perf_counter()
        loss_pi.backward()
        self.backward += time.perf_counter() - clock
        clock = time.perf_counter()
        self.actor_opt.step()
        with torch.no_grad():
            torch._foreach_lerp_(self.targ_params, self.net_params, TAU)
        self.optimiser += time.perf_counter() - clock
        q1.requires_grad_(True)
        loss_pi.item()


def param_count(net):
    return sum(p.numel() for p in net.parameters())


def describe(case, layout_name):
    algo, _ = CASES[case]
    layout = LAYOUTS[layout_name]
    actor, critic = Actor(algo, layout), Critic(algo, layout)
    named = actor.named_for_recall("actor")
    named.update(critic.named_for_recall("critic1"))
    return {
        "actor_params": param_count(actor),
        "critic_params": param_count(critic),
        "shapes": {n: list(p.shape) for n, p in named.items()},
    }


def run_case(case, layout_name, seconds, threads, warmup, adam):
    algo, l = CASES[case]
    layout = LAYOUTS[layout_name]
    torch.manual_seed(0)
    gen = torch.Generator().manual_seed(0)
    learner = Td3(algo, layout, adam)
    batches = [full_history_batch(gen, l, layout if algo == "lstm-td3" else None) for _ in range(8)]
    for k in range(warmup):
        learner.update(batches[k % len(batches)])
    learner.backward = learner.optimiser = 0.0
    start, updates = time.perf_counter(), 0
    while time.perf_counter() - start < seconds:
        learner.update(batches[updates % len(batches)])
        updates += 1
    wall = time.perf_counter() - start
    backward, optimiser = learner.backward / wall, learner.optimiser / wall
    return {
        "updates_per_sec": updates / wall,
        "forward": 1.0 - backward - optimiser,
        "backward": backward,
        "optimiser": optimiser,
        "case": case,
        "layout": layout_name,
        "threads": threads,
        "updates": updates,
        "adam": adam,
        "actor_params": param_count(learner.actor),
        "critic_params": param_count(learner.critics[0]),
        "torch": torch.__version__,
    }


# Products timed for the ceiling: (m, k, n) of an [m, k] @ [k, n] product. 100×256×512 is a
# batch against a layer of the update's typical size; 500×128×512 is the LSTM's input
# projection at l = 5 (T·B rows, P = 128, 4H = 512).
MATMUL_SHAPES = [(1024, 1024, 1024), (100, 256, 512), (500, 128, 512)]


def matmul_gflops(m, k, n, trials=7, trial_seconds=0.15):
    """Best of `trials` of repeated `torch.mm(a, b, out=c)`, in GFLOP/s (2mkn per product)."""
    a, b, c = torch.randn(m, k), torch.randn(k, n), torch.empty(m, n)
    for _ in range(3):
        torch.mm(a, b, out=c)
    clock, reps = time.perf_counter(), 0
    while time.perf_counter() - clock < trial_seconds / 4:
        torch.mm(a, b, out=c)
        reps += 1
    reps = max(1, int(reps * 4))
    best = float("inf")
    for _ in range(trials):
        clock = time.perf_counter()
        for _ in range(reps):
            torch.mm(a, b, out=c)
        best = min(best, (time.perf_counter() - clock) / reps)
    return 2.0 * m * k * n / best / 1e9


def check_against(checkpoint, case, layout_name):
    """Compares actor and critic1 names and shapes with a Recall checkpoint's."""
    from safetensors import safe_open

    mine = describe(case, layout_name)["shapes"]
    with safe_open(checkpoint, "pt") as f:
        theirs = {
            n: list(f.get_slice(n).get_shape()) for n in f.keys() if n.startswith(("actor.", "critic1."))
        }
    missing = sorted(set(theirs) - set(mine))
    extra = sorted(set(mine) - set(theirs))
    differ = sorted(n for n in set(mine) & set(theirs) if mine[n] != theirs[n])
    count = lambda shapes, prefix: sum(
        int(torch.tensor(s).prod()) for n, s in shapes.items() if n.startswith(prefix)
    )
    return {
        "ok": not (missing or extra or differ),
        "only_in_recall": missing,
        "only_in_torch": extra,
        "shapes_differ": differ,
        "recall_actor_params": count(theirs, "actor."),
        "recall_critic_params": count(theirs, "critic1."),
        "torch_actor_params": count(mine, "actor."),
        "torch_critic_params": count(mine, "critic1."),
    }


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--case", default="LSTM-TD3(5)", choices=list(CASES))
    p.add_argument("--layout", default="recall", choices=list(LAYOUTS))
    p.add_argument("--seconds", type=float, default=10.0)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--warmup", type=int, default=4, help="updates before the clock starts (bench.rs: 4)")
    p.add_argument(
        "--adam",
        choices=["default", "foreach", "fused"],
        default="default",
        help="torch.optim.Adam's implementation (default: its own choice, the per-tensor loop on the CPU)",
    )
    p.add_argument("--matmul", action="store_true", help="measure torch's f32 matmul ceiling instead")
    p.add_argument("--params", action="store_true", help="print the networks' parameter names and shapes")
    p.add_argument("--against", help="with --params: a Recall checkpoint (safetensors) to compare with")
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    if args.matmul:
        shapes = {f"{m}x{k}x{n}": matmul_gflops(m, k, n) for m, k, n in MATMUL_SHAPES}
        print(json.dumps({"threads": args.threads, "gflops": shapes, "torch": torch.__version__}))
    elif args.params:
        out = check_against(args.against, args.case, args.layout) if args.against else describe(args.case, args.layout)
        print(json.dumps(out))
        if args.against and not out["ok"]:
            sys.exit(1)
    else:
        print(json.dumps(run_case(args.case, args.layout, args.seconds, args.threads, args.warmup, args.adam)))


if __name__ == "__main__":
    main()
