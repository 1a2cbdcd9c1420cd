//! Building an ONNX graph: inputs, constant tensors and nodes, each node's outputs named
//! after its operator and position.

use crate::proto::{AttributeProto, Dim, FLOAT, GraphProto, INT64, NodeProto, TensorProto, ValueInfoProto};

#[derive(Default)]
pub struct Graph {
    nodes: Vec<NodeProto>,
    initializers: Vec<TensorProto>,
    inputs: Vec<ValueInfoProto>,
    outputs: Vec<ValueInfoProto>,
}

impl Graph {
    pub fn input(&mut self, name: &str, elem_type: i32, dims: &[Dim]) {
        self.inputs.push(ValueInfoProto::tensor(name, elem_type, dims));
    }

    pub fn output(&mut self, name: &str, elem_type: i32, dims: &[Dim]) {
        self.outputs.push(ValueInfoProto::tensor(name, elem_type, dims));
    }

    /// A float constant; returns its name.
    pub fn floats(&mut self, name: &str, dims: &[usize], values: Vec<f32>) -> String {
        debug_assert_eq!(dims.iter().product::<usize>(), values.len(), "{name}");
        let dims = dims.iter().map(|&d| d as i64).collect();
        self.constant(TensorProto {
            dims,
            data_type: FLOAT,
            float_data: values,
            name: name.into(),
            ..Default::default()
        })
    }

    /// An int64 constant; returns its name.
    pub fn ints(&mut self, name: &str, dims: &[usize], values: Vec<i64>) -> String {
        let dims = dims.iter().map(|&d| d as i64).collect();
        self.constant(TensorProto {
            dims,
            data_type: INT64,
            int64_data: values,
            name: name.into(),
            ..Default::default()
        })
    }

    fn constant(&mut self, tensor: TensorProto) -> String {
        assert!(self.initializers.iter().all(|t| t.name != tensor.name), "two constants named {}", tensor.name);
        let name = tensor.name.clone();
        self.initializers.push(tensor);
        name
    }

    /// A node of one output; returns the output's name.
    pub fn node(&mut self, op: &str, inputs: &[&str], attributes: Vec<AttributeProto>) -> String {
        let name = format!("{}_{}", op.to_lowercase(), self.nodes.len());
        self.node_named(op, inputs, attributes, &name);
        name
    }

    /// A node of one output named `output`.
    pub fn node_named(&mut self, op: &str, inputs: &[&str], attributes: Vec<AttributeProto>, output: &str) {
        self.push(op, inputs, attributes, vec![output.to_string()]);
    }

    /// A node of `count` outputs; returns their names in order.
    pub fn node_outputs(
        &mut self,
        op: &str,
        inputs: &[&str],
        attributes: Vec<AttributeProto>,
        count: usize,
    ) -> Vec<String> {
        let outputs: Vec<String> =
            (0..count).map(|k| format!("{}_{}_{k}", op.to_lowercase(), self.nodes.len())).collect();
        self.push(op, inputs, attributes, outputs.clone());
        outputs
    }

    fn push(&mut self, op: &str, inputs: &[&str], attributes: Vec<AttributeProto>, output: Vec<String>) {
        self.nodes.push(NodeProto {
            input: inputs.iter().map(|s| s.to_string()).collect(),
            output,
            name: format!("{op}{}", self.nodes.len()),
            op_type: op.into(),
            attribute: attributes,
        });
    }

    pub fn finish(self, name: &str) -> GraphProto {
        GraphProto {
            node: self.nodes,
            name: name.into(),
            initializer: self.initializers,
            input: self.inputs,
            output: self.outputs,
        }
    }
}
