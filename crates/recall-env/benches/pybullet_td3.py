"""TD3 on PyBullet's own tasks, to set beside Recall's TD3 on the rapier3d rebuilds: does a
learning curve that stands still on ours stand still on PyBullet's too (docs/results.md)?

Spinning Up's TD3 with the paper's hyperparameters, as `configs/algos/td3.toml` runs it:
[256, 256] ReLU MLPs with PyTorch's default initialisation, Adam at 1e-3, batch 100,
gamma 0.99, polyak 0.995, exploration noise 0.1, target noise 0.2 clipped at 0.5, policy
delay 2, 10 000 uniform start steps, updates after 1 000 steps, 50 updates every 50 steps,
the time limit of 1 000 steps bootstrapped. Written in JAX (on PyPI as CPU wheels, where
torch's wheels are CUDA builds of several GB). Besides the walkers it runs PyBullet's
InvertedPendulum and InvertedDoublePendulum, and gym's Pendulum-v1 (time limit 200,
`--start-steps 1000` as Recall's Pendulum grids), the task Recall's Pendulum copies, to
check the two TD3s against each other on one simulator. `--flicker P` trains and tests on
POMDP-FLK(P): the observation zeroed with probability P, as Recall's sensor model does.
`--simulator recall` trains on Recall's own task instead (rapier3d, and Recall's sensor
model for `--flicker`), through `recall env stdio`: the other way to put both TD3s on one
simulator.
`ActSaturation` in its progress table is Recall's: the share of the actor batch's action
entries within 1% of a bound.

It writes a run directory that `recall plot`, `recall table` and `recall eval` read:
`progress.txt` (returns, lengths, the test episodes' distance as Recall measures it: the
mean x of the links' centres of mass, from reset to the end), `config.json`, and, every
epoch, `config.toml` with `checkpoints/latest.safetensors`: the networks in Recall's TD3
checkpoint format, so `recall eval` tests PyBullet's policy on Recall's task.

    target/pybullet-venv/bin/pip install jax==0.10.2 jaxlib==0.10.2
    target/pybullet-venv/bin/python crates/recall-env/benches/pybullet_td3.py Hopper \\
        --steps 200000 --seed 0 --out runs/pybullet/td3-hopper-200k-s0

The other way round, `--evaluate <Recall TD3 run directory>` tests the actor of a run's
`checkpoints/latest.safetensors` on PyBullet's task (10 deterministic episodes, seeds 0-9).
`--record <run directory> --out FILE` writes one episode of that actor on PyBullet's task
(seed 0): the start pose, then each step's action, observation and reward terms, which
`cargo bench -p recall-env --bench trajectory_replay -- FILE` replays on Recall's task.
`--record-limp TASK --out FILE` records 40 steps of a constant action from the model's
pose instead: zero torque (a drop and a landing), or `--action 0,1,0` (a joint pushed
into its limit).
"""
import argparse
import json
import pathlib
import struct
import subprocess
import time

import jax
import jax.numpy as jnp
import numpy as np

import gym

from pybullet_reference import WALKERS, pendulums

HIDDEN = (256, 256)
LEARNING_RATE = 1e-3
BATCH = 100
GAMMA = 0.99
POLYAK = 0.995
ACT_NOISE = 0.1
TARGET_NOISE = 0.2
NOISE_CLIP = 0.5
START_STEPS = 10_000
UPDATE_AFTER = 1_000
UPDATE_EVERY = 50
MAX_EPISODE_STEPS = 1_000
ADAM_BETAS = (0.9, 0.999)
ADAM_EPS = 1e-8
SATURATED = 0.99


def linear(key, fan_in, fan_out):
    """torch.nn.Linear's default initialisation: U(-1/sqrt(fan_in), 1/sqrt(fan_in))."""
    bound = 1.0 / np.sqrt(fan_in)
    weight_key, bias_key = jax.random.split(key)
    return {
        "w": jax.random.uniform(weight_key, (fan_in, fan_out), minval=-bound, maxval=bound),
        "b": jax.random.uniform(bias_key, (fan_out,), minval=-bound, maxval=bound),
    }


def mlp(key, sizes):
    keys = jax.random.split(key, len(sizes) - 1)
    return [linear(k, i, o) for k, i, o in zip(keys, sizes[:-1], sizes[1:])]


def forward(layers, x):
    for layer in layers[:-1]:
        x = jax.nn.relu(x @ layer["w"] + layer["b"])
    return x @ layers[-1]["w"] + layers[-1]["b"]


def actor(params, obs):
    return jnp.tanh(forward(params["pi"], obs))


def q_values(params, obs, act):
    x = jnp.concatenate([obs, act], axis=-1)
    return forward(params["q1"], x)[..., 0], forward(params["q2"], x)[..., 0]


def adam(grads, params, moments, step):
    """torch.optim.Adam's update."""
    first, second = moments
    first = jax.tree.map(lambda m, g: ADAM_BETAS[0] * m + (1 - ADAM_BETAS[0]) * g, first, grads)
    second = jax.tree.map(lambda v, g: ADAM_BETAS[1] * v + (1 - ADAM_BETAS[1]) * g * g, second, grads)
    scale = LEARNING_RATE * jnp.sqrt(1 - ADAM_BETAS[1] ** step) / (1 - ADAM_BETAS[0] ** step)
    params = jax.tree.map(
        lambda p, m, v: p - scale * m / (jnp.sqrt(v) + ADAM_EPS * jnp.sqrt(1 - ADAM_BETAS[1] ** step)),
        params,
        first,
        second,
    )
    return params, (first, second)


def zeros_like(tree):
    return jax.tree.map(jnp.zeros_like, tree)


def critic_loss(critics, state, batch, key):
    obs, act, rew, next_obs, done = batch
    noise = jnp.clip(TARGET_NOISE * jax.random.normal(key, act.shape), -NOISE_CLIP, NOISE_CLIP)
    next_act = jnp.clip(actor(state["target"], next_obs) + noise, -1.0, 1.0)
    target_q1, target_q2 = q_values(state["target"], next_obs, next_act)
    backup = jax.lax.stop_gradient(rew + GAMMA * (1 - done) * jnp.minimum(target_q1, target_q2))
    q1, q2 = q_values(critics, obs, act)
    return ((q1 - backup) ** 2).mean() + ((q2 - backup) ** 2).mean(), q1


def actor_loss(pi, state, obs):
    """The loss, and the share of action entries within 1% of a bound (Recall's ActSaturation)."""
    act = actor({"pi": pi}, obs)
    q1, _ = q_values(state["params"], obs, act)
    return -q1.mean(), (jnp.abs(act) >= SATURATED).mean()


def critic_step(state, batch, key):
    critics = {"q1": state["params"]["q1"], "q2": state["params"]["q2"]}
    (loss, q1), grads = jax.value_and_grad(critic_loss, has_aux=True)(critics, state, batch, key)
    step = state["q_step"] + 1
    critics, state["q_moments"] = adam(grads, critics, state["q_moments"], step)
    state["params"] = {**state["params"], **critics}
    state["q_step"] = step
    return state, loss, q1.mean()


def actor_step(state, obs):
    (loss, saturation), grads = jax.value_and_grad(actor_loss, has_aux=True)(state["params"]["pi"], state, obs)
    step = state["pi_step"] + 1
    pi, state["pi_moments"] = adam(grads, state["params"]["pi"], state["pi_moments"], step)
    state["params"] = {**state["params"], "pi": pi}
    state["pi_step"] = step
    state["target"] = jax.tree.map(lambda t, p: POLYAK * t + (1 - POLYAK) * p, state["target"], state["params"])
    return state, loss, saturation


@jax.jit
def update_block(state, batches, key):
    """UPDATE_EVERY updates; the actor and the targets step after every second critic step,
    from the first on, as Spinning Up's `j % policy_delay == 0`."""

    def pair(state, inputs):
        first, second, key = inputs
        first_key, second_key = jax.random.split(key)
        state, loss_q, q1 = critic_step(state, first, first_key)
        state, loss_pi, saturation = actor_step(state, first[0])
        state, _, _ = critic_step(state, second, second_key)
        return state, (loss_q, q1, loss_pi, saturation)

    halves = jax.tree.map(lambda x: x.reshape((UPDATE_EVERY // 2, 2) + x.shape[1:]), batches)
    first = jax.tree.map(lambda x: x[:, 0], halves)
    second = jax.tree.map(lambda x: x[:, 1], halves)
    keys = jax.random.split(key, UPDATE_EVERY // 2)
    state, (loss_q, q1, loss_pi, saturation) = jax.lax.scan(pair, state, (first, second, keys))
    return state, loss_q.mean(), q1.mean(), loss_pi.mean(), saturation.mean()


def numpy_actor(params):
    layers = [(np.asarray(layer["w"]), np.asarray(layer["b"])) for layer in params["pi"]]

    def act(obs):
        x = obs
        for w, b in layers[:-1]:
            x = np.maximum(x @ w + b, 0.0)
        w, b = layers[-1]
        return np.tanh(x @ w + b)

    return act


def centre_x(env):
    """The mean x of the centres of mass of the links that have a mass: Recall's `distance`
    (0 for Pendulum)."""
    if not hasattr(env, "_p"):
        return 0.0
    client = env._p
    xs = []
    for body in range(client.getNumBodies()):
        for link in range(-1, client.getNumJoints(body)):
            if client.getDynamicsInfo(body, link)[0] == 0:
                continue
            if link == -1:
                xs.append(client.getBasePositionAndOrientation(body)[0][0])
            else:
                xs.append(client.getLinkState(body, link)[0][0])
    return float(np.mean(xs))


class GymPendulum:
    """gym 0.26's Pendulum-v1 (Recall's Pendulum) behind the old API PyBullet's tasks have:
    `seed`, `reset` returning the observation, `step` taking actions in [-1, 1] and
    returning four values."""

    MAX_TORQUE = 2.0

    def __init__(self):
        self.env = gym.make("Pendulum-v1", disable_env_checker=True)
        self.observation_space, self.action_space = self.env.observation_space, self.env.action_space
        self.next_seed = None

    def seed(self, seed):
        self.next_seed = seed

    def reset(self):
        obs, _ = self.env.reset(seed=self.next_seed)
        self.next_seed = None
        return obs

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(self.MAX_TORQUE * np.asarray(action, np.float32))
        return obs, reward, terminated or truncated, info


class RecallTask:
    """Recall's own task, sensor model included, through `recall env stdio`: the same old
    API as PyBullet's tasks, actions in [-1, 1] scaled onto the task's bounds, so the
    reference TD3 trains on Recall's rapier3d dynamics and Recall's POMDPs, and the two TD3s
    can be set side by side on one simulator. `stream` keeps the reset seeds of the
    training and the test environment apart, as Recall's own streams do."""

    def __init__(self, recall, name, stream):
        self.process = subprocess.Popen(
            [recall, "env", "stdio", name], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, bufsize=1
        )
        spec = self._reply()["spec"]
        self.name, self.max_episode_steps = spec["name"], spec["max_episode_steps"]
        self.low, self.high = np.array(spec["action_low"]), np.array(spec["action_high"])
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (spec["obs_dim"],), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (len(self.low),), np.float32)
        self.stream, self.run_seed, self.episodes = stream, 0, 0

    def _reply(self, request=None):
        try:
            if request is not None:
                self.process.stdin.write(json.dumps(request) + "\n")
            line = self.process.stdout.readline()
        except BrokenPipeError:
            line = ""
        if not line:
            raise RuntimeError(f"`recall env stdio` exited with status {self.process.wait()}")
        reply = json.loads(line)
        if "error" in reply:
            raise RuntimeError(f"recall env stdio: {reply['error']}")
        return reply

    def seed(self, seed):
        self.run_seed, self.episodes = seed, 0

    def reset(self):
        """The k-th reset after `seed(s)` takes a seed drawn from (stream, s, k): distinct
        across streams, seeds and episodes."""
        reset_seed = np.random.SeedSequence([self.stream, self.run_seed, self.episodes]).generate_state(1, np.uint64)
        reply = self._reply({"reset": int(reset_seed[0])})
        self.episodes += 1
        return np.array(reply["observation"], np.float32)

    def step(self, action):
        action = np.asarray(action, np.float64)
        if not np.all(np.isfinite(action)):
            raise ValueError(f"the actor gave a non-finite action {action}")
        scaled = self.low + (action + 1.0) / 2.0 * (self.high - self.low)
        reply = self._reply({"step": [float(a) for a in scaled]})
        info = {"truncated": reply["truncated"]}
        if "distance" in reply:
            info["distance"] = reply["distance"]
        return np.array(reply["observation"], np.float32), reply["reward"], reply["terminated"] or reply["truncated"], info


class Flicker:
    """POMDP-FLK(p) as Recall's sensor model has it: the whole observation is zeroed with
    probability `p`, at reset and after every step, from its own generator."""

    def __init__(self, env, p, seed):
        self.env, self.p = env, p
        self.rng = np.random.default_rng(seed)
        self.observation_space, self.action_space = env.observation_space, env.action_space

    def sensed(self, obs):
        return np.zeros_like(obs) if self.rng.random() < self.p else obs

    def seed(self, seed):
        self.env.seed(seed)

    def reset(self):
        return self.sensed(self.env.reset())

    def step(self, action):
        obs, reward, done, info = self.env.step(action)
        return self.sensed(obs), reward, done, info

    @property
    def _p(self):
        return self.env._p


# Each task's maker and time limit: the walkers, the two pendulums, and Pendulum to compare
# the two TD3s on one simulator.
TASKS = {name: (env_class, MAX_EPISODE_STEPS) for name, (env_class, _) in WALKERS.items()}
TASKS["InvertedPendulum"] = (pendulums.InvertedPendulumBulletEnv, MAX_EPISODE_STEPS)
TASKS["InvertedDoublePendulum"] = (pendulums.InvertedDoublePendulumBulletEnv, MAX_EPISODE_STEPS)
TASKS["Pendulum"] = (GymPendulum, 200)


def exp_name(task, simulator="pybullet"):
    """The legend's name: which TD3, on whose simulator."""
    if simulator == "recall":
        return "TD3 reference (JAX, Recall's task)"
    return f"TD3 reference (JAX, {'gym' if task == 'Pendulum' else 'PyBullet'})"


def torch_layers(layers, prefix):
    """A JAX MLP as Recall names its layers: `<prefix>.mlp.0`, `.1`, `.out`, each a
    `weight` of [out, in] and a `bias`."""
    names = [str(i) for i in range(len(layers) - 1)] + ["out"]
    tensors = {}
    for name, layer in zip(names, layers):
        tensors[f"{prefix}.mlp.{name}.weight"] = np.asarray(layer["w"]).T
        tensors[f"{prefix}.mlp.{name}.bias"] = np.asarray(layer["b"])
    return tensors


def write_safetensors(path, tensors, metadata):
    header = {"__metadata__": metadata}
    offset, blobs = 0, []
    for name, tensor in tensors.items():
        blob = np.ascontiguousarray(tensor, dtype="<f4").tobytes()
        header[name] = {"dtype": "F32", "shape": list(tensor.shape), "data_offsets": [offset, offset + len(blob)]}
        offset += len(blob)
        blobs.append(blob)
    text = json.dumps(header).encode()
    text += b" " * (-len(text) % 8)
    path.write_bytes(struct.pack("<Q", len(text)) + text + b"".join(blobs))


def read_safetensors(path):
    data = path.read_bytes()
    size = struct.unpack("<Q", data[:8])[0]
    header = json.loads(data[8 : 8 + size])
    header.pop("__metadata__", None)
    body = data[8 + size :]
    return {
        name: np.frombuffer(body[info["data_offsets"][0] : info["data_offsets"][1]], "<f4").reshape(info["shape"])
        for name, info in header.items()
    }


def save_checkpoint(out, task, sensor, seed, state, updates, simulator):
    """Recall's TD3 checkpoint: the networks, their targets, Adam's moments, and the counts."""
    networks, optimiser = {}, {}
    for net in ["pi", "q1", "q2"]:
        prefix = {"pi": "actor", "q1": "critic1", "q2": "critic2"}[net]
        networks.update(torch_layers(state["params"][net], prefix))
        networks.update(torch_layers(state["target"][net], f"target.{prefix}"))
    first, second = state["pi_moments"]
    for name, moments in [("exp_avg", first), ("exp_avg_sq", second)]:
        optimiser.update({f"optim.actor.{name}.{k}": v for k, v in torch_layers(moments, "actor").items()})
    first, second = state["q_moments"]
    for name, moments in [("exp_avg", first), ("exp_avg_sq", second)]:
        for net, prefix in [("q1", "critic1"), ("q2", "critic2")]:
            optimiser.update({f"optim.critic.{name}.{k}": v for k, v in torch_layers(moments[net], prefix).items()})
    metadata = {
        "format": "recall-agent-checkpoint/1",
        "algo": "td3",
        "updates": str(updates),
        "batches": str(updates),
        "skipped_non_finite": "0",
        "optim.actor.step": str(int(state["pi_step"])),
        "optim.critic.step": str(int(state["q_step"])),
        "update_rng": "0" * 64 + ":0:0",
    }
    (out / "checkpoints").mkdir(exist_ok=True)
    write_safetensors(out / "checkpoints" / "latest.safetensors", {**networks, **optimiser}, metadata)
    (out / "config.toml").write_text(
        f'exp_name = "{exp_name(task, simulator)}"\nseed = {seed}\ntask = "{task}/{sensor}"\n\n[algo]\nname = "td3"\n'
    )


def recall_run_actor(run):
    """The task and the TD3 actor of a Recall run directory (or of one this script wrote)."""
    config = (run / "config.toml").read_text()
    task = next(line.split('"')[1] for line in config.splitlines() if line.startswith("task")).split("/")[0]
    tensors = read_safetensors(run / "checkpoints" / "latest.safetensors")
    layers = [
        (tensors[f"actor.mlp.{name}.weight"].T, tensors[f"actor.mlp.{name}.bias"])
        for name in ["0", "1", "out"]
    ]

    def act(obs):
        x = obs
        for w, b in layers[:-1]:
            x = np.maximum(x @ w + b, 0.0)
        return np.tanh(x @ layers[-1][0] + layers[-1][1])

    return task, act


def record_episode(task, act, path, zero_pose=False, max_steps=MAX_EPISODE_STEPS):
    """One episode of `act` on PyBullet's `task` from seed 0 (from the model's pose, the
    joints at 0, if `zero_pose`), as trajectory_replay reads it: the task, the joints' start
    offsets, then `action | observation after it | reward terms` per step (alive, progress,
    electricity with stall, joints at limit)."""
    env = WALKERS[task][0]()
    env.seed(0)
    obs = env.reset()
    if zero_pose:
        for joint in env.robot.ordered_joints:
            joint.reset_current_position(0, 0)
        obs = env.robot.calc_state()
    lines = [task, " ".join(f"{joint.current_position()[0]:.9g}" for joint in env.robot.ordered_joints)]
    done, length = False, 0
    while not done and length < max_steps:
        action = act(obs)
        obs, _, done, _ = env.step(action)
        length += 1
        lines.append(" | ".join(" ".join(f"{x:.9g}" for x in part) for part in (action, obs, env.rewards[:4])))
    path.write_text("\n".join(lines) + "\n")
    print(f"{length} steps of PyBullet's {task} written to {path}")


def evaluate_recall_run(run, episodes=10):
    """Recall's TD3 actor from `run` on PyBullet's version of its task."""
    task, act = recall_run_actor(run)
    env_class, max_steps = TASKS[task]
    returns, lengths, distances = test_episodes(env_class(), act, episodes, 0, max_steps)
    print(
        f"{run} on PyBullet's {task}: return {np.mean(returns):.1f} ± {np.std(returns):.1f}, "
        f"length {np.mean(lengths):.0f}, distance {np.mean(distances):.2f} m over {episodes} episodes"
    )


def statistics(name, values):
    values = np.asarray(values, dtype=np.float64)
    if values.size == 0:
        return {f"Average{name}": np.nan, f"Std{name}": np.nan, f"Max{name}": np.nan, f"Min{name}": np.nan}
    return {
        f"Average{name}": values.mean(),
        f"Std{name}": values.std(),
        f"Max{name}": values.max(),
        f"Min{name}": values.min(),
    }


def test_episodes(env, act, episodes, seed, max_steps=MAX_EPISODE_STEPS):
    returns, lengths, distances = [], [], []
    for episode in range(episodes):
        env.seed(seed + episode)
        obs = env.reset()
        start = centre_x(env)
        ret, length, done, info = 0.0, 0, False, {}
        while not done and length < max_steps:
            obs, reward, done, info = env.step(act(obs))
            ret, length = ret + reward, length + 1
        returns.append(ret)
        lengths.append(length)
        # Recall's tasks report their distance; PyBullet's are measured here.
        distances.append(info["distance"] if "distance" in info else centre_x(env) - start)
    return returns, lengths, distances


def train(task, steps, seed, steps_per_epoch, test_count, start_steps, flicker, out, recall=None):
    """TD3 on PyBullet's `task`, or on Recall's when `recall` names its executable."""
    sensor = "MDP" if flicker is None else f"POMDP-FLK({flicker})"
    if recall is not None:
        env, test_env = RecallTask(recall, f"{task}/{sensor}", 0), RecallTask(recall, f"{task}/{sensor}", 1)
        max_steps = env.max_episode_steps
    else:
        env_class, max_steps = TASKS[task]
        env, test_env = env_class(), env_class()
        if flicker is not None:
            env, test_env = Flicker(env, flicker, 2 * seed), Flicker(test_env, flicker, 2 * seed + 1)
    simulator = "pybullet" if recall is None else "recall"
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
    rng = np.random.default_rng(seed)
    key = jax.random.PRNGKey(seed)
    key, pi_key, q1_key, q2_key = jax.random.split(key, 4)
    params = {
        "pi": mlp(pi_key, (obs_dim, *HIDDEN, act_dim)),
        "q1": mlp(q1_key, (obs_dim + act_dim, *HIDDEN, 1)),
        "q2": mlp(q2_key, (obs_dim + act_dim, *HIDDEN, 1)),
    }
    critics = {"q1": params["q1"], "q2": params["q2"]}
    state = {
        "params": params,
        "target": jax.tree.map(jnp.array, params),
        "q_moments": (zeros_like(critics), zeros_like(critics)),
        "pi_moments": (zeros_like(params["pi"]), zeros_like(params["pi"])),
        "q_step": jnp.zeros((), jnp.int32),
        "pi_step": jnp.zeros((), jnp.int32),
    }
    act = numpy_actor(params)

    buffer_obs = np.zeros((steps, obs_dim), np.float32)
    buffer_act = np.zeros((steps, act_dim), np.float32)
    buffer_rew = np.zeros(steps, np.float32)
    buffer_next = np.zeros((steps, obs_dim), np.float32)
    buffer_done = np.zeros(steps, np.float32)

    out.mkdir(parents=True, exist_ok=True)
    (out / "config.json").write_text(
        json.dumps(
            {"exp_name": exp_name(task, simulator), "task": f"{task}/{sensor}", "seed": seed, "total_steps": steps},
            indent=2,
        )
    )
    progress = open(out / "progress.txt", "w")
    header = None
    started = time.time()
    env.seed(seed)
    obs, ep_ret, ep_len = env.reset(), 0.0, 0
    episode_returns, episode_lengths, losses = [], [], []
    for t in range(steps):
        if t < start_steps:
            action = rng.uniform(-1.0, 1.0, act_dim)
        else:
            action = np.clip(act(obs) + ACT_NOISE * rng.standard_normal(act_dim), -1.0, 1.0)
        next_obs, reward, done, _ = env.step(action)
        ep_ret, ep_len = ep_ret + reward, ep_len + 1
        buffer_obs[t], buffer_act[t], buffer_rew[t], buffer_next[t] = obs, action, reward, next_obs
        buffer_done[t] = float(done and ep_len < max_steps)
        obs = next_obs
        if done or ep_len == max_steps:
            episode_returns.append(ep_ret)
            episode_lengths.append(ep_len)
            obs, ep_ret, ep_len = env.reset(), 0.0, 0
        if t + 1 >= UPDATE_AFTER and (t + 1) % UPDATE_EVERY == 0:
            index = rng.integers(0, t + 1, (UPDATE_EVERY, BATCH))
            batches = (buffer_obs[index], buffer_act[index], buffer_rew[index], buffer_next[index], buffer_done[index])
            key, block_key = jax.random.split(key)
            state, loss_q, q1, loss_pi, saturation = update_block(state, batches, block_key)
            losses.append((float(loss_q), float(q1), float(loss_pi), float(saturation)))
            act = numpy_actor(state["params"])
        if (t + 1) % steps_per_epoch == 0:
            epoch = (t + 1) // steps_per_epoch
            returns, lengths, distances = test_episodes(
                test_env, act, test_count, 10_000 * seed + 100 * epoch, max_steps
            )
            loss_q, q1, loss_pi, saturation = np.mean(losses, axis=0) if losses else (np.nan,) * 4
            row = {
                "Epoch": epoch,
                **statistics("EpRet", episode_returns),
                **statistics("TestEpRet", returns),
                "EpLen": np.mean(episode_lengths) if episode_lengths else np.nan,
                "TestEpLen": np.mean(lengths),
                **statistics("TestDistance", distances),
                "TotalEnvInteracts": t + 1,
                "AverageQ1Vals": q1,
                "LossPi": loss_pi,
                "LossQ": loss_q,
                "ActSaturation": saturation,
                "Time": time.time() - started,
            }
            if header is None:
                header = list(row)
                progress.write("\t".join(header) + "\n")
            progress.write("\t".join(f"{row[c]:.6f}" for c in header) + "\n")
            progress.flush()
            print(
                f"{task} seed {seed}: epoch {epoch}, {t + 1} steps, test return {np.mean(returns):.1f}, "
                f"distance {np.mean(distances):.2f} m, {time.time() - started:.0f} s",
                flush=True,
            )
            episode_returns, episode_lengths, losses = [], [], []
            save_checkpoint(out, task, sensor, seed, state, int(state["q_step"]), simulator)
    (out / "done").write_text("")


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("task", nargs="?", choices=sorted(TASKS))
    parser.add_argument("--steps", type=int, default=200_000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--steps-per-epoch", type=int, default=4_000)
    parser.add_argument("--test-episodes", type=int, default=5)
    parser.add_argument("--start-steps", type=int, default=START_STEPS)
    parser.add_argument("--flicker", type=float, metavar="P", help="train and test on POMDP-FLK(P)")
    parser.add_argument(
        "--simulator",
        choices=["pybullet", "recall"],
        default="pybullet",
        help="train on PyBullet's task (gym's for Pendulum) or on Recall's, through `recall env stdio`",
    )
    parser.add_argument("--recall", default="target/release/recall", help="with --simulator recall: the executable")
    parser.add_argument("--out", type=pathlib.Path)
    parser.add_argument("--evaluate", type=pathlib.Path, metavar="RUN", help="a Recall TD3 run directory")
    parser.add_argument("--record", type=pathlib.Path, metavar="RUN", help="a run directory; needs --out FILE")
    parser.add_argument(
        "--record-limp", choices=sorted(WALKERS), metavar="TASK", help="40 steps of --action from the zero pose"
    )
    parser.add_argument("--action", help="with --record-limp: the constant action, e.g. 0,1,0 (default zeros)")
    args = parser.parse_args()
    if args.evaluate:
        evaluate_recall_run(args.evaluate)
        return
    if args.record or args.record_limp:
        if args.out is None:
            parser.error("recording needs --out FILE")
        if args.record:
            task, act = recall_run_actor(args.record)
            record_episode(task, act, args.out)
        else:
            joints = WALKERS[args.record_limp][0]().action_space.shape[0]
            action = np.array([float(a) for a in args.action.split(",")]) if args.action else np.zeros(joints)
            if action.shape != (joints,):
                parser.error(f"--action needs {joints} comma-separated numbers for {args.record_limp}")
            record_episode(args.record_limp, lambda _: action, args.out, zero_pose=True, max_steps=40)
        return
    if args.task is None or args.out is None:
        parser.error("training needs a task and --out")
    train(
        args.task,
        args.steps,
        args.seed,
        args.steps_per_epoch,
        args.test_episodes,
        args.start_steps,
        args.flicker,
        args.out,
        args.recall if args.simulator == "recall" else None,
    )


if __name__ == "__main__":
    main()
