# Shortcuts for the commands in the README and docs (`cargo install just` to use them).

# The README's main job: LSTM-TD3(5) on Pendulum/POMDP-FLK(0.2), all in one process.
train *ARGS:
    cargo run --release -- train {{ARGS}}

# The README's test command; .ci/run runs the same.
test:
    cargo test --workspace --release

# Formatting and lints, as a reviewer will run them.
check:
    cargo fmt --all -- --check
    cargo clippy --workspace --all-targets --release -- -D warnings

# Replay sampling speed and memory per transition.
bench-replay:
    cargo bench -p recall-replay --bench sample

# Environment steps per second, Recall's tasks against PyBullet's, alternated over two
# rounds (docs/benchmarks.md); needs the venv in pybullet_env_steps.py's docstring.
bench-env:
    cargo bench -p recall-env --bench env_steps --no-run
    for round in 1 2; do \
        cargo bench -p recall-env --bench env_steps; \
        target/pybullet-venv/bin/python crates/recall-env/benches/pybullet_env_steps.py; \
    done

# The venv the PyBullet reference scripts run in (pybullet_env_steps.py,
# pybullet_reference.py, pybullet_td3.py).
pybullet-venv:
    python3 -m venv target/pybullet-venv
    target/pybullet-venv/bin/pip install pybullet==3.2.7 gym==0.26.2 numpy jax==0.10.2 jaxlib==0.10.2

# PyBullet's side and Recall's side of the physics figures in docs/results.md.
physics-reference:
    target/pybullet-venv/bin/python crates/recall-env/benches/pybullet_reference.py
    cargo bench -p recall-env --bench physics_reference

# TD3 on PyBullet's own walker, beside Recall's (docs/results.md), e.g.
# `just pybullet-td3 Hopper 200000 0`.
pybullet-td3 TASK STEPS SEED:
    target/pybullet-venv/bin/python crates/recall-env/benches/pybullet_td3.py {{TASK}} --steps {{STEPS}} \
        --seed {{SEED}} --out runs/pybullet/td3-$(echo {{TASK}} | tr A-Z a-z)-{{STEPS}}-s{{SEED}}

# A kept grid of the reproduction (docs/runs/README.md), e.g. `just grid inverted-pendulum-40k`:
# runs what is not finished, two at a time, into docs/runs/<grid>.
grid NAME:
    cargo run --release -- experiment configs/experiments/{{NAME}}.toml --jobs 2 --out docs/runs/{{NAME}}

# Stages the finished runs of the kept grids for a commit (a run still going has no `done`
# and would start again from scratch in the next checkout anyway).
keep-runs:
    for run in docs/runs/*/*/; do if [ -f "$run/done" ]; then git add "$run"; fi; done

# Recall's learner against its PyTorch twin (crates/recall/benches/torch_learner.py), every
# case × layout × threads, interleaved over rounds, with the matmul ceiling, e.g.
# `just bench-vs-torch --seconds 10 --cases 'LSTM-TD3(5)' TD3`. Run it on an idle machine.
# Makes the venv target/torch-venv when it has no torch.
[positional-arguments]
bench-vs-torch *ARGS:
    if ! target/torch-venv/bin/python -c 'import torch' 2>/dev/null; then \
        python3 -m venv target/torch-venv && target/torch-venv/bin/pip install torch==2.16.0 numpy; \
    fi
    cargo build --release
    target/torch-venv/bin/python crates/recall/benches/bench_vs_torch.py "$@"
