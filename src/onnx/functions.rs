//! Model-local ONNX functions that restate operators ONNX Runtime runs slowly in
//! operators it runs fast; the engine points a model's nodes at them when it loads it
//! ([`retarget_mish`]), so model files keep ONNX's own operators.
//!
//! `Mish` is the one so far. ONNX (opset 18) defines it as `x · tanh(softplus(x))`, and
//! ONNX Runtime 1.31 has no kernel of its own for it: it inlines that definition, and its
//! `Softplus` kernel is scalar. In the shipped network that one operator took 60 % of a
//! frame's inference (profiled with ONNX Runtime's own profiler; 7× slower than the form
//! below on a 32 × 128 × 256 tensor). The function [`mish`] computes the same value
//! through `tanh(ln(1 + eˣ)) = n / (n + 2)` with `n = eˣ (eˣ + 2)`, in `Exp`, `Add`,
//! `Mul` and `Div`, which are vectorised. `x` is capped at 20 inside the exponential
//! (`n / (n + 2)` is 1 in f32 from there on, and `e^x` would overflow past 88), so the
//! result is finite wherever `x` is, and `NaN` / `±inf` propagate as in the definition.
//!
//! A retargeted node calls it as operator `Mish` in domain [`DOMAIN`]; the function
//! travels in the model's `functions`, with its opset import.

use super::OPSET;
use super::attr_float;
use super::proto::{FunctionProto, ModelProto, NodeProto, OperatorSetIdProto};

/// The operator domain of the project's model-local functions.
pub const DOMAIN: &str = "ai.complex_yolo";
/// The version of [`DOMAIN`] the functions are written for.
pub const DOMAIN_VERSION: i64 = 1;
/// The operator name of the fast `Mish`.
pub const MISH: &str = "Mish";
/// The exponent cap inside the fast `Mish`: `n / (n + 2)` rounds to 1 in f32 from here.
pub const MISH_EXP_CAP: f32 = 20.0;

fn node(op: &str, inputs: &[&str], output: &str) -> NodeProto {
    NodeProto {
        input: inputs.iter().map(|s| s.to_string()).collect(),
        output: vec![output.into()],
        name: output.into(),
        op_type: op.into(),
        ..Default::default()
    }
}

fn constant(output: &str, value: f32) -> NodeProto {
    NodeProto {
        attribute: vec![attr_float("value_float", value)],
        ..node("Constant", &[], output)
    }
}

/// `Mish(X) = X · n / (n + 2)`, `n = e (e + 2)`, `e = exp(min(X, 20))`: ONNX's `Mish` in
/// vectorised operators (see the module docs).
pub fn mish() -> FunctionProto {
    FunctionProto {
        name: MISH.into(),
        domain: DOMAIN.into(),
        doc_string: "Mish(x) = x * tanh(softplus(x)), computed as x * n / (n + 2) with \
                     n = e * (e + 2), e = exp(min(x, 20))"
            .into(),
        input: vec!["X".into()],
        output: vec!["Y".into()],
        opset_import: vec![OperatorSetIdProto {
            domain: String::new(),
            version: OPSET,
        }],
        node: vec![
            constant("cap", MISH_EXP_CAP),
            constant("two", 2.0),
            node("Min", &["X", "cap"], "xc"),
            node("Exp", &["xc"], "e"),
            node("Add", &["e", "two"], "e2"),
            node("Mul", &["e", "e2"], "n"),
            node("Add", &["n", "two"], "d"),
            node("Div", &["n", "d"], "r"),
            node("Mul", &["X", "r"], "Y"),
        ],
    }
}

/// Points every `ai.onnx` `Mish` node of `model`'s graph at the fast [`mish`] function
/// and attaches it (with its opset import); returns how many nodes now call it. A model
/// without `Mish` nodes is left as it was. The values are the same (see the module docs).
pub fn retarget_mish(model: &mut ModelProto) -> usize {
    let Some(graph) = model.graph.as_mut() else {
        return 0;
    };
    let mut n = 0;
    for node in &mut graph.node {
        if node.op_type == MISH && matches!(node.domain.as_str(), "" | "ai.onnx") {
            node.domain = DOMAIN.into();
            n += 1;
        }
    }
    if n > 0
        && !model
            .functions
            .iter()
            .any(|f| f.domain == DOMAIN && f.name == MISH)
    {
        model.functions.push(mish());
        model.opset_import.push(OperatorSetIdProto {
            domain: DOMAIN.into(),
            version: DOMAIN_VERSION,
        });
    }
    n
}

/// `x · tanh(softplus(x))` as [`mish`] computes it, in f32 (for tests and references).
pub fn mish_reference(x: f32) -> f32 {
    let e = x.min(MISH_EXP_CAP).exp();
    let n = e * (e + 2.0);
    x * (n / (n + 2.0))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The rewritten form equals the definition over the whole f32 range that matters.
    #[test]
    fn the_fast_form_equals_the_definition() {
        let definition = |x: f64| x * (x.exp().ln_1p()).tanh();
        let mut x = -100.0f32;
        while x <= 100.0 {
            let want = definition(x as f64);
            let got = mish_reference(x) as f64;
            assert!(
                (got - want).abs() <= 1e-6 * want.abs().max(1e-3),
                "mish({x}) = {got}, definition {want}"
            );
            x += 0.01;
        }
        assert_eq!(mish_reference(1e30), 1e30);
        assert_eq!(mish_reference(f32::INFINITY), f32::INFINITY);
        assert!(mish_reference(f32::NAN).is_nan());
        assert_eq!(mish_reference(-1e30), 0.0);
    }

    #[test]
    fn only_native_mish_nodes_are_retargeted_once() {
        let node = |op: &str, domain: &str| NodeProto {
            op_type: op.into(),
            domain: domain.into(),
            ..Default::default()
        };
        let mut model = ModelProto::default();
        assert_eq!(retarget_mish(&mut model), 0, "no graph");
        model.graph = Some(super::super::proto::GraphProto {
            node: vec![node("Conv", ""), node("Relu", "")],
            ..Default::default()
        });
        assert_eq!(retarget_mish(&mut model), 0);
        assert!(model.functions.is_empty() && model.opset_import.is_empty());
        let graph = model.graph.as_mut().unwrap();
        graph.node.push(node("Mish", ""));
        graph.node.push(node("Mish", "ai.onnx"));
        graph.node.push(node("Mish", "com.example"));
        assert_eq!(retarget_mish(&mut model), 2);
        let domains: Vec<_> = model
            .graph
            .as_ref()
            .unwrap()
            .node
            .iter()
            .map(|n| n.domain.as_str())
            .collect();
        assert_eq!(domains, ["", "", DOMAIN, DOMAIN, "com.example"]);
        assert_eq!(retarget_mish(&mut model), 0, "already retargeted");
        assert_eq!(model.functions.len(), 1);
        assert_eq!(model.opset_import.len(), 1);
    }
}
