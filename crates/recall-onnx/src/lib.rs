//! A trained actor of the TD3 family as an ONNX graph (opset 17), so a robot's computer can
//! run the policy with any ONNX runtime and no Rust.
//!
//! The graph computes what [`recall_nn::Actor`] computes in test mode, from the inputs the
//! actor reads (`B` is the batch size, given at run time; `L` the history length the run
//! was trained with):
//!
//! | input | type | shape | meaning |
//! | --- | --- | --- | --- |
//! | `obs` | float | `[B, O]` | the current observation |
//! | `hist_obs` | float | `[B, L, O]` | the last `L` observations, oldest first, zeros after the real ones (recurrent actors only) |
//! | `hist_act` | float | `[B, L, A]` | the actions taken at them, laid out alike (recurrent actors only) |
//! | `hist_len` | int64 | `[B]` | how many history steps are real (recurrent actors only) |
//! | **output** `action` | float | `[B, A]` | `mu(o, h)` in the action bounds |
//!
//! Memory extraction runs `max(len, 1)` steps over the history with the positions at and
//! after `len` set to zero, as the actor does (a history of length 0 is one step of zeros).
//! The cell is ONNX's `LSTM` or `GRU` (`linear_before_reset = 1`, PyTorch's GRU) with the
//! gates reordered from PyTorch's order to ONNX's.

mod graph;
mod proto;

use candle_core::Tensor;
use prost::Message;
use recall_nn::actor::last_mlp;
use recall_nn::{Body, Checkpoint, MemoryCell, NetSpec, RecurrentSpec};

use crate::graph::Graph;
use crate::proto::{AttributeProto, Dim, FLOAT, INT32, INT64, ModelProto, OperatorSetIdProto, TensorProto};

/// The ONNX operator set the graph uses.
const OPSET: i64 = 17;
/// The IR version of opset 17.
const IR_VERSION: i64 = 8;

#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    #[error("the actor snapshot has no parameter `{0}`; was it written for this network?")]
    MissingParameter(String),
    #[error("reading parameter `{name}`: {source}")]
    Parameter { name: String, source: candle_core::Error },
    #[error("{0}")]
    Unsupported(String),
    #[error("reading the actor snapshot: {0}")]
    Snapshot(#[from] recall_nn::NnError),
}

/// What is exported: the actor's architecture, its snapshot and its action bounds.
pub struct ActorExport<'a> {
    pub spec: &'a NetSpec,
    /// Safetensors bytes of an actor snapshot (`Agent::actor_snapshot`).
    pub snapshot: &'a [u8],
    /// The history length the actor was trained with; the graph's `L`.
    pub history_length: usize,
    pub low: &'a [f32],
    pub high: &'a [f32],
    /// Written into the model's documentation string (run, task, algorithm).
    pub description: String,
}

/// The serialised ONNX model of the actor.
pub fn actor_model(export: &ActorExport<'_>) -> Result<Vec<u8>, ExportError> {
    let snapshot = Checkpoint::from_bytes(export.snapshot)?;
    let params = Params { snapshot: &snapshot };
    let (o, a) = (export.spec.obs_dim, export.spec.act_dim);
    let mut g = Graph::default();
    g.input("obs", FLOAT, &[Dim::Named("batch"), Dim::Fixed(o)]);
    let features = match &export.spec.body {
        Body::Mlp { .. } => "obs".to_string(),
        Body::Recurrent(r) => recurrent_features(&mut g, &params, export.spec, r, export.history_length)?,
        Body::Window { .. } => {
            return Err(ExportError::Unsupported(
                "TD3-OW's actor reads a flattened window; ONNX export covers LSTM-TD3 and the MLP actors".into(),
            ));
        }
    };
    let (name, hidden) = last_mlp(export.spec);
    let out = mlp(&mut g, &params, &features, &format!("actor.{name}"), hidden.len(), true)?;
    let squashed = g.node("Tanh", &[&out], vec![]);
    let half: Vec<f32> = export.low.iter().zip(export.high).map(|(l, h)| (h - l) / 2.0).collect();
    let mid: Vec<f32> = export.low.iter().zip(export.high).map(|(l, h)| (h + l) / 2.0).collect();
    let (half, mid) = (g.floats("half", &[a], half), g.floats("mid", &[a], mid));
    let scaled = g.node("Mul", &[&squashed, &half], vec![]);
    g.node_named("Add", &[&scaled, &mid], vec![], "action");
    g.output("action", FLOAT, &[Dim::Named("batch"), Dim::Fixed(a)]);
    let model = ModelProto {
        ir_version: IR_VERSION,
        producer_name: "recall".into(),
        producer_version: env!("CARGO_PKG_VERSION").into(),
        doc_string: export.description.clone(),
        graph: Some(g.finish("recall_actor")),
        opset_import: vec![OperatorSetIdProto { domain: String::new(), version: OPSET }],
    };
    Ok(model.encode_to_vec())
}

/// The snapshot's parameters as host floats.
struct Params<'a> {
    snapshot: &'a Checkpoint,
}

impl Params<'_> {
    /// The parameter `name`'s shape and values.
    fn get(&self, name: &str) -> Result<(Vec<usize>, Vec<f32>), ExportError> {
        let tensor: &Tensor =
            self.snapshot.tensor(name).map_err(|_| ExportError::MissingParameter(name.to_string()))?;
        let read = |t: &Tensor| t.flatten_all()?.to_vec1::<f32>();
        let values = read(tensor).map_err(|source| ExportError::Parameter { name: name.into(), source })?;
        Ok((tensor.dims().to_vec(), values))
    }
}

/// `x W^T + b`, `W` stored transposed so that the product is a plain `MatMul` over any
/// leading dimensions.
fn linear(g: &mut Graph, params: &Params, x: &str, layer: &str) -> Result<String, ExportError> {
    let (dims, w) = params.get(&format!("{layer}.weight"))?;
    let (out_dim, in_dim) = (dims[0], dims[1]);
    let mut wt = vec![0.0; w.len()];
    for (row, values) in w.chunks_exact(in_dim).enumerate() {
        for (col, v) in values.iter().enumerate() {
            wt[col * out_dim + row] = *v;
        }
    }
    let wt = g.floats(&format!("{layer}.weight_t"), &[in_dim, out_dim], wt);
    let (_, b) = params.get(&format!("{layer}.bias"))?;
    let b = g.floats(&format!("{layer}.bias"), &[out_dim], b);
    let product = g.node("MatMul", &[x, &wt], vec![]);
    Ok(g.node("Add", &[&product, &b], vec![]))
}

/// Linear+ReLU layers `{prefix}.0 … {prefix}.{hidden-1}`, then `{prefix}.out` if `with_out`.
fn mlp(
    g: &mut Graph,
    params: &Params,
    x: &str,
    prefix: &str,
    hidden: usize,
    with_out: bool,
) -> Result<String, ExportError> {
    let mut x = x.to_string();
    for k in 0..hidden {
        let pre = linear(g, params, &x, &format!("{prefix}.{k}"))?;
        x = g.node("Relu", &[&pre], vec![]);
    }
    if with_out { linear(g, params, &x, &format!("{prefix}.out")) } else { Ok(x) }
}

/// `ME(h) ++ CFE(o)`, `[B, H + C]`.
fn recurrent_features(
    g: &mut Graph,
    params: &Params,
    spec: &NetSpec,
    r: &RecurrentSpec,
    history_length: usize,
) -> Result<String, ExportError> {
    let (o, a, l) = (spec.obs_dim, spec.act_dim, history_length);
    g.input("hist_obs", FLOAT, &[Dim::Named("batch"), Dim::Fixed(l), Dim::Fixed(o)]);
    g.input("hist_act", FLOAT, &[Dim::Named("batch"), Dim::Fixed(l), Dim::Fixed(a)]);
    g.input("hist_len", INT64, &[Dim::Named("batch")]);
    let f = spec.step_dim(r.past_actions);
    let (x, steps) = if l == 0 {
        // No window: every sample runs one step on zeros.
        let batch = g.node("Shape", &["obs"], vec![AttributeProto::int("end", 1)]);
        let rest = g.ints("one_step_shape", &[2], vec![1, f as i64]);
        let shape = g.node("Concat", &[&batch, &rest], vec![AttributeProto::int("axis", 0)]);
        let zero = TensorProto { dims: vec![1], data_type: FLOAT, float_data: vec![0.0], ..Default::default() };
        let x = g.node("ConstantOfShape", &[&shape], vec![AttributeProto::tensor("value", zero)]);
        (x, None)
    } else {
        let x = if r.past_actions {
            g.node("Concat", &["hist_obs", "hist_act"], vec![AttributeProto::int("axis", 2)])
        } else {
            "hist_obs".to_string()
        };
        // Positions at and after each sample's length are zeros.
        let positions = g.ints("positions", &[1, l], (0..l as i64).collect());
        let axis_1 = g.ints("axis_1", &[1], vec![1]);
        let lengths = g.node("Unsqueeze", &["hist_len", &axis_1], vec![]);
        let real = g.node("Less", &[&positions, &lengths], vec![]);
        let real = g.node("Cast", &[&real], vec![AttributeProto::int("to", FLOAT as i64)]);
        let axis_2 = g.ints("axis_2", &[1], vec![2]);
        let mask = g.node("Unsqueeze", &[&real, &axis_2], vec![]);
        let x = g.node("Mul", &[&x, &mask], vec![]);
        let one = g.ints("one", &[1], vec![1]);
        let steps = g.node("Max", &["hist_len", &one], vec![]);
        let steps = g.node("Cast", &[&steps], vec![AttributeProto::int("to", INT32 as i64)]);
        (x, Some(steps))
    };
    let x = mlp(g, params, &x, "actor.memory.pre", r.memory_pre.len(), false)?;
    let time_major = g.node("Transpose", &[&x], vec![AttributeProto::ints("perm", &[1, 0, 2])]);
    let memory = cell(g, params, r, &time_major, steps.as_deref())?;
    let current = if r.current_feature {
        mlp(g, params, "obs", "actor.current", r.current.len(), false)?
    } else {
        "obs".to_string()
    };
    Ok(g.node("Concat", &[&memory, &current], vec![AttributeProto::int("axis", 1)]))
}

/// The cell over the time-major `[T, B, P]` steps; its last hidden state, `[B, H]`.
fn cell(
    g: &mut Graph,
    params: &Params,
    r: &RecurrentSpec,
    x: &str,
    steps: Option<&str>,
) -> Result<String, ExportError> {
    let (op, name, order): (&str, &str, &[usize]) = match r.cell {
        // PyTorch's LSTM gates are i f g o, ONNX's i o f c; PyTorch's GRU r z n, ONNX's z r h.
        MemoryCell::Lstm => ("LSTM", "actor.memory.lstm", &[0, 3, 1, 2]),
        MemoryCell::Gru => ("GRU", "actor.memory.gru", &[1, 0, 2]),
    };
    let h = r.memory_size;
    let gates = |values: Vec<f32>| -> Vec<f32> {
        let block = values.len() / order.len();
        order.iter().flat_map(|&k| values[k * block..(k + 1) * block].to_vec()).collect()
    };
    let (dims_ih, w_ih) = params.get(&format!("{name}.weight_ih"))?;
    let (_, w_hh) = params.get(&format!("{name}.weight_hh"))?;
    let (_, b_ih) = params.get(&format!("{name}.bias_ih"))?;
    let (_, b_hh) = params.get(&format!("{name}.bias_hh"))?;
    let rows = order.len() * h;
    let w = g.floats(&format!("{name}.W"), &[1, rows, dims_ih[1]], gates(w_ih));
    let rw = g.floats(&format!("{name}.R"), &[1, rows, h], gates(w_hh));
    let b = g.floats(&format!("{name}.B"), &[1, 2 * rows], [gates(b_ih), gates(b_hh)].concat());
    let mut attributes = vec![AttributeProto::int("hidden_size", h as i64)];
    if r.cell == MemoryCell::Gru {
        attributes.push(AttributeProto::int("linear_before_reset", 1));
    }
    let inputs: Vec<&str> = match steps {
        Some(steps) => vec![x, &w, &rw, &b, steps],
        None => vec![x, &w, &rw, &b],
    };
    // Outputs Y and Y_h; Y_h `[1, B, H]` is each sample's state after its own last step.
    let last = g.node_outputs(op, &inputs, attributes, 2).pop().expect("two outputs");
    let axis_0 = g.ints("axis_0", &[1], vec![0]);
    Ok(g.node("Squeeze", &[&last, &axis_0], vec![]))
}
