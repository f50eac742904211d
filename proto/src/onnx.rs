//! A policy as an ONNX model (`pofd export --onnx`), so it runs in onnxruntime or anywhere
//! else without pofd. The messages are the part of onnx/onnx.proto the model needs, written
//! out here (field numbers as that file gives them).
//!
//! The graph: input `obs` (float64 `[batch, obs_dim]`, raw observations as the env gives
//! them); the observation normaliser folded in, in float64 as pofd computes it
//! (`clip((obs - mean) / sqrt(var + 1e-8), -clip, clip)`), then cast to float32; the policy
//! MLP (Gemm, Tanh between layers). Output `action`: for a Gaussian policy its mean clipped to
//! the action bounds (the deterministic action, float32 `[batch, dim]`), for a deterministic
//! one (DDPG) its output squashed into the bounds by tanh, for a squashed Gaussian (SAC) its
//! means (the first half of the outputs) squashed the same way; for a categorical one
//! the most likely index (int64 `[batch]`), with the `logits` (float32 `[batch, n]`) beside it.

use pofd_core::policy::agent::{Acting, ActionKind};
use pofd_core::policy::weights::PolicyWeights;
use prost::Message;

/// The ONNX IR version and the default-domain opset the model is written for.
pub const IR_VERSION: i64 = 8;
pub const OPSET: i64 = 13;

const FLOAT: i32 = 1;
const INT64: i32 = 7;
const DOUBLE: i32 = 11;
const ATTRIBUTE_INT: i32 = 2;

#[derive(Clone, PartialEq, Message)]
pub struct ModelProto {
    #[prost(int64, tag = "1")]
    pub ir_version: i64,
    #[prost(string, tag = "2")]
    pub producer_name: String,
    #[prost(string, tag = "3")]
    pub producer_version: String,
    #[prost(message, optional, tag = "7")]
    pub graph: Option<GraphProto>,
    #[prost(message, repeated, tag = "8")]
    pub opset_import: Vec<OperatorSetIdProto>,
}

#[derive(Clone, PartialEq, Message)]
pub struct OperatorSetIdProto {
    #[prost(string, tag = "1")]
    pub domain: String,
    #[prost(int64, tag = "2")]
    pub version: i64,
}

#[derive(Clone, PartialEq, Message)]
pub struct GraphProto {
    #[prost(message, repeated, tag = "1")]
    pub node: Vec<NodeProto>,
    #[prost(string, tag = "2")]
    pub name: String,
    #[prost(message, repeated, tag = "5")]
    pub initializer: Vec<TensorProto>,
    #[prost(message, repeated, tag = "11")]
    pub input: Vec<ValueInfoProto>,
    #[prost(message, repeated, tag = "12")]
    pub output: Vec<ValueInfoProto>,
}

#[derive(Clone, PartialEq, Message)]
pub struct NodeProto {
    #[prost(string, repeated, tag = "1")]
    pub input: Vec<String>,
    #[prost(string, repeated, tag = "2")]
    pub output: Vec<String>,
    #[prost(string, tag = "3")]
    pub name: String,
    #[prost(string, tag = "4")]
    pub op_type: String,
    #[prost(message, repeated, tag = "5")]
    pub attribute: Vec<AttributeProto>,
}

#[derive(Clone, PartialEq, Message)]
pub struct AttributeProto {
    #[prost(string, tag = "1")]
    pub name: String,
    #[prost(int64, tag = "3")]
    pub i: i64,
    #[prost(int32, tag = "20")]
    pub r#type: i32,
}

#[derive(Clone, PartialEq, Message)]
pub struct TensorProto {
    #[prost(int64, repeated, tag = "1")]
    pub dims: Vec<i64>,
    #[prost(int32, tag = "2")]
    pub data_type: i32,
    #[prost(string, tag = "8")]
    pub name: String,
    /// Little-endian values.
    #[prost(bytes = "vec", tag = "9")]
    pub raw_data: Vec<u8>,
}

#[derive(Clone, PartialEq, Message)]
pub struct ValueInfoProto {
    #[prost(string, tag = "1")]
    pub name: String,
    #[prost(message, optional, tag = "2")]
    pub r#type: Option<TypeProto>,
}

#[derive(Clone, PartialEq, Message)]
pub struct TypeProto {
    #[prost(message, optional, tag = "1")]
    pub tensor_type: Option<TensorType>,
}

/// `TypeProto.Tensor`.
#[derive(Clone, PartialEq, Message)]
pub struct TensorType {
    #[prost(int32, tag = "1")]
    pub elem_type: i32,
    #[prost(message, optional, tag = "2")]
    pub shape: Option<TensorShapeProto>,
}

#[derive(Clone, PartialEq, Message)]
pub struct TensorShapeProto {
    #[prost(message, repeated, tag = "1")]
    pub dim: Vec<Dimension>,
}

/// `TensorShapeProto.Dimension`: a size, or a named one (the batch).
#[derive(Clone, PartialEq, Message)]
pub struct Dimension {
    #[prost(int64, optional, tag = "1")]
    pub dim_value: Option<i64>,
    #[prost(string, optional, tag = "2")]
    pub dim_param: Option<String>,
}

/// The policy of `weights` (acting deterministically) as an encoded ONNX model.
pub fn policy_model(weights: &PolicyWeights) -> Vec<u8> {
    let agent = &weights.agent;
    let moments = &weights.normalizer.moments;
    let clip = weights.normalizer.clip;
    let mut g = Graph::default();
    // The normaliser, in float64 as pofd computes it.
    let std: Vec<f64> = moments.var.iter().map(|v| (v + 1e-8).sqrt()).collect();
    g.f64s("norm_mean", &[agent.obs_dim as i64], &moments.mean);
    g.f64s("norm_std", &[agent.obs_dim as i64], &std);
    g.f64s("norm_low", &[], &[-clip]);
    g.f64s("norm_high", &[], &[clip]);
    g.node("Sub", &["obs", "norm_mean"], "centred", vec![]);
    g.node("Div", &["centred", "norm_std"], "scaled", vec![]);
    g.node(
        "Clip",
        &["scaled", "norm_low", "norm_high"],
        "clipped",
        vec![],
    );
    g.node(
        "Cast",
        &["clipped"],
        "z",
        vec![int_attribute("to", i64::from(FLOAT))],
    );
    // The policy MLP: weights [in, out] row-major, then the bias, layer by layer.
    let sizes = &agent.layout.policy.0;
    let (params, _, _) = agent.layout.split(&agent.params);
    let (mut at, mut x) = (0, "z".to_string());
    let layers = sizes.len() - 1;
    for (l, w) in sizes.windows(2).enumerate() {
        let (i, o) = (w[0], w[1]);
        let (weight, bias) = (format!("w{l}"), format!("b{l}"));
        g.f32s(&weight, &[i as i64, o as i64], &params[at..at + i * o]);
        g.f32s(&bias, &[o as i64], &params[at + i * o..at + i * o + o]);
        at += i * o + o;
        let y = format!("layer{l}");
        g.node("Gemm", &[&x, &weight, &bias], &y, vec![]);
        x = if l + 1 < layers {
            let h = format!("hidden{l}");
            g.node("Tanh", &[&y], &h, vec![]);
            h
        } else {
            y
        };
    }
    let batch = || Dimension {
        dim_value: None,
        dim_param: Some("batch".into()),
    };
    let size = |n: usize| Dimension {
        dim_value: Some(n as i64),
        dim_param: None,
    };
    let mut outputs = Vec::new();
    match agent.kind {
        ActionKind::Gaussian { dim, low, high }
            if matches!(agent.acting, Acting::Deterministic { .. }) =>
        {
            // DDPG's squash: the centre plus half the range times tanh.
            let half = 0.5 * (high - low);
            g.f32s("action_half", &[], &[half as f32]);
            g.f32s("action_centre", &[], &[(low + half) as f32]);
            g.node("Tanh", &[&x], "squashed", vec![]);
            g.node("Mul", &["squashed", "action_half"], "scaled_action", vec![]);
            g.node("Add", &["scaled_action", "action_centre"], "action", vec![]);
            outputs.push(value_info("action", FLOAT, vec![batch(), size(dim)]));
        }
        ActionKind::Gaussian { dim, low, high } if agent.acting == Acting::Squashed => {
            // SAC's: the means are the first half of the outputs; tanh squashes them.
            let half = 0.5 * (high - low);
            g.i64s("mean_starts", &[1], &[0]);
            g.i64s("mean_ends", &[1], &[dim as i64]);
            g.i64s("mean_axes", &[1], &[1]);
            g.f32s("action_half", &[], &[half as f32]);
            g.f32s("action_centre", &[], &[(low + half) as f32]);
            g.node(
                "Slice",
                &[&x, "mean_starts", "mean_ends", "mean_axes"],
                "mean",
                vec![],
            );
            g.node("Tanh", &["mean"], "squashed", vec![]);
            g.node("Mul", &["squashed", "action_half"], "scaled_action", vec![]);
            g.node("Add", &["scaled_action", "action_centre"], "action", vec![]);
            outputs.push(value_info("action", FLOAT, vec![batch(), size(dim)]));
        }
        ActionKind::Gaussian { dim, low, high } => {
            g.f32s("action_low", &[], &[low as f32]);
            g.f32s("action_high", &[], &[high as f32]);
            g.node("Clip", &[&x, "action_low", "action_high"], "action", vec![]);
            outputs.push(value_info("action", FLOAT, vec![batch(), size(dim)]));
        }
        ActionKind::Discrete { n } => {
            g.node("Identity", &[&x], "logits", vec![]);
            let argmax = vec![int_attribute("axis", 1), int_attribute("keepdims", 0)];
            g.node("ArgMax", &["logits"], "action", argmax);
            outputs.push(value_info("action", INT64, vec![batch()]));
            outputs.push(value_info("logits", FLOAT, vec![batch(), size(n)]));
        }
    }
    let model = ModelProto {
        ir_version: IR_VERSION,
        producer_name: "pofd".into(),
        producer_version: env!("CARGO_PKG_VERSION").into(),
        graph: Some(GraphProto {
            node: g.nodes,
            name: "pofd_policy".into(),
            initializer: g.initializers,
            input: vec![value_info(
                "obs",
                DOUBLE,
                vec![batch(), size(agent.obs_dim)],
            )],
            output: outputs,
        }),
        opset_import: vec![OperatorSetIdProto {
            domain: String::new(),
            version: OPSET,
        }],
    };
    model.encode_to_vec()
}

/// The nodes and initializers of a graph as it is built.
#[derive(Default)]
struct Graph {
    nodes: Vec<NodeProto>,
    initializers: Vec<TensorProto>,
}

impl Graph {
    fn node(&mut self, op: &str, inputs: &[&str], output: &str, attribute: Vec<AttributeProto>) {
        self.nodes.push(NodeProto {
            input: inputs.iter().map(|s| s.to_string()).collect(),
            output: vec![output.into()],
            name: output.into(),
            op_type: op.into(),
            attribute,
        });
    }

    fn f32s(&mut self, name: &str, dims: &[i64], values: &[f32]) {
        let raw_data = values.iter().flat_map(|v| v.to_le_bytes()).collect();
        self.tensor(name, dims, FLOAT, raw_data);
    }

    fn f64s(&mut self, name: &str, dims: &[i64], values: &[f64]) {
        let raw_data = values.iter().flat_map(|v| v.to_le_bytes()).collect();
        self.tensor(name, dims, DOUBLE, raw_data);
    }

    fn i64s(&mut self, name: &str, dims: &[i64], values: &[i64]) {
        let raw_data = values.iter().flat_map(|v| v.to_le_bytes()).collect();
        self.tensor(name, dims, INT64, raw_data);
    }

    fn tensor(&mut self, name: &str, dims: &[i64], data_type: i32, raw_data: Vec<u8>) {
        self.initializers.push(TensorProto {
            dims: dims.to_vec(),
            data_type,
            name: name.into(),
            raw_data,
        });
    }
}

fn int_attribute(name: &str, i: i64) -> AttributeProto {
    AttributeProto {
        name: name.into(),
        i,
        r#type: ATTRIBUTE_INT,
    }
}

fn value_info(name: &str, elem_type: i32, dim: Vec<Dimension>) -> ValueInfoProto {
    ValueInfoProto {
        name: name.into(),
        r#type: Some(TypeProto {
            tensor_type: Some(TensorType {
                elem_type,
                shape: Some(TensorShapeProto { dim }),
            }),
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use pofd_core::normalizer::ObsNormalizer;
    use pofd_core::policy::agent::{Agent, Layout};

    /// The model decodes back with a node per step of the forward pass and the policy's
    /// parameters as initializers, byte for byte.
    #[test]
    fn the_model_holds_the_policy_layers_and_the_normaliser() {
        for (id, last) in [("Hopper-v4", "Clip"), ("CartPole-v1", "ArgMax")] {
            let spec = pofd_core::env::spec(id).unwrap();
            let kind = ActionKind::of(spec);
            let n = Layout::new(kind, spec.obs_dim, 0, &[64, 64]);
            let count = n.policy.param_count() + n.log_std + n.value.param_count();
            let params = (0..count).map(|i| i as f32 * 1e-3).collect();
            let agent = Agent::from_params(kind, spec.obs_dim, 0, &[64, 64], params);
            let normalizer = ObsNormalizer::new(spec.obs_dim, 10.0);
            let weights = PolicyWeights::from_agent(&agent, &normalizer, 3);
            let model = ModelProto::decode(&policy_model(&weights)[..]).unwrap();
            let graph = model.graph.unwrap();
            let ops: Vec<&str> = graph.node.iter().map(|n| n.op_type.as_str()).collect();
            assert_eq!(&ops[..4], ["Sub", "Div", "Clip", "Cast"], "{id}");
            assert_eq!(ops.iter().filter(|o| **o == "Gemm").count(), 3, "{id}");
            assert_eq!(*ops.last().unwrap(), last, "{id}");
            let w0 = graph.initializer.iter().find(|t| t.name == "w0").unwrap();
            assert_eq!(w0.dims, [spec.obs_dim as i64, 64]);
            let first: Vec<u8> = agent.params[..spec.obs_dim * 64]
                .iter()
                .flat_map(|v| v.to_le_bytes())
                .collect();
            assert_eq!(w0.raw_data, first, "{id}");
        }
    }
}
