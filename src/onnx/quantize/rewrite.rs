//! The QDQ graph written from a [`Plan`] and calibrated ranges (see [`super`]'s docs):
//! a Q/DQ pair on each quantized activation, `DequantizeLinear` nodes on the quantized
//! weights, biases and constants, the float initializers they replace dropped.

use super::super::proto::{DataType, ModelProto, NodeProto, TensorProto};
use super::super::{attr_int, tensor_f32};
use super::{COMPUTE_OPS, Plan, QuantizeError, Settings, Summary, checked_graph};
use super::{is_default_domain, scale};
use std::collections::{HashMap, HashSet};

fn tensor_bytes(name: &str, dims: &[i64], t: DataType, raw: Vec<u8>) -> TensorProto {
    TensorProto {
        name: name.into(),
        dims: dims.to_vec(),
        data_type: t as i32,
        raw_data: raw,
        ..Default::default()
    }
}

fn qnode(op: &str, inputs: [&str; 3], output: &str, axis: Option<i64>) -> NodeProto {
    NodeProto {
        input: inputs.iter().map(|s| s.to_string()).collect(),
        output: vec![output.into()],
        name: output.into(),
        op_type: op.into(),
        attribute: axis.map(|a| vec![attr_int("axis", a)]).unwrap_or_default(),
        ..Default::default()
    }
}

/// The QDQ model (see the module docs): `ranges` by tensor name for every
/// [`Plan::tensors`] entry. The model's other fields (metadata included) are kept.
pub fn quantize(
    model: &ModelProto,
    plan: &Plan,
    ranges: &HashMap<String, (f32, f32)>,
    settings: &Settings,
) -> Result<(ModelProto, Summary), QuantizeError> {
    checked_graph(model)?;
    let g = &plan.graph;
    let act = settings.activations;
    // Activation parameters, inherited ones resolved through their source.
    let mut params: HashMap<String, (f32, i32)> = HashMap::new();
    for t in &plan.tensors {
        let &(lo, hi) = ranges
            .get(t)
            .ok_or_else(|| QuantizeError::MissingRange(t.clone()))?;
        params.insert(t.clone(), scale::act_params(lo, hi, act));
    }
    for (t, src) in &plan.inherit {
        let mut root = src;
        while let Some(up) = plan.inherit.get(root) {
            root = up;
        }
        let p = *params
            .get(root)
            .ok_or_else(|| QuantizeError::MissingRange(root.clone()))?;
        params.insert(t.clone(), p);
    }

    let inits: HashMap<&str, &TensorProto> =
        g.initializer.iter().map(|t| (t.name.as_str(), t)).collect();
    let mut new_inits: Vec<TensorProto> = Vec::new();
    let mut replaced: HashSet<String> = HashSet::new();
    let mut summary = Summary {
        folded_relus: plan.folded_relus,
        ..Default::default()
    };
    let zp_tensor =
        |name: &str, zp: i32| tensor_bytes(name, &[], act.data_type(), vec![zp as i8 as u8]);
    let dq = |t: &str| format!("{t}_dequantized");
    // One Q/DQ pair per quantized activation.
    let pair = |t: &str,
                (scale, zp): (f32, i32),
                out: &mut Vec<NodeProto>,
                inits: &mut Vec<TensorProto>| {
        let (s, z, q) = (
            format!("{t}_scale"),
            format!("{t}_zero_point"),
            format!("{t}_quantized"),
        );
        inits.push(tensor_f32(&s, &[], &[scale]));
        inits.push(zp_tensor(&z, zp));
        out.push(qnode("QuantizeLinear", [t, &s, &z], &q, None));
        out.push(qnode("DequantizeLinear", [&q, &s, &z], &dq(t), None));
    };
    let mut nodes: Vec<NodeProto> = Vec::new();
    for v in &g.input {
        if let Some(&p) = params.get(&v.name) {
            pair(&v.name, p, &mut nodes, &mut new_inits);
            summary.qdq_pairs += 1;
        }
    }
    let graph_outputs: HashSet<&str> = g.output.iter().map(|v| v.name.as_str()).collect();
    for (i, n) in g.node.iter().enumerate() {
        let mut n = n.clone();
        let op = n.op_type.clone();
        let quantized = plan.quantized.contains(&i);
        let x = n.input.first().cloned().unwrap_or_default();
        for t in n.input.iter_mut() {
            if params.contains_key(t.as_str()) {
                *t = dq(t);
            }
        }
        if quantized {
            *summary.quantized.entry(op.clone()).or_default() += 1;
            if op == "Conv" {
                let (pre, gone) =
                    quantize_conv(&mut n, &x, &inits, &params, settings, &mut new_inits)?;
                nodes.extend(pre);
                replaced.extend(gone);
            } else if matches!(op.as_str(), "Add" | "Mul" | "Concat") {
                for t in n.input.iter_mut() {
                    if let Some(init) = inits.get(t.as_str()) {
                        let name = t.clone();
                        if replaced.contains(&name) {
                            *t = dq(&name); // quantized for an earlier node
                            continue;
                        }
                        let values = scale::f32_values(init)?;
                        let (scale, zp, raw) = scale::constant(&values, act);
                        let q = format!("{name}_quantized");
                        new_inits.push(tensor_bytes(&q, &init.dims, act.data_type(), raw));
                        new_inits.push(tensor_f32(&format!("{name}_scale"), &[], &[scale]));
                        new_inits.push(zp_tensor(&format!("{name}_zero_point"), zp));
                        nodes.push(qnode(
                            "DequantizeLinear",
                            [&q, &format!("{name}_scale"), &format!("{name}_zero_point")],
                            &dq(&name),
                            None,
                        ));
                        replaced.insert(name.clone());
                        *t = dq(&name);
                    }
                }
            }
        } else {
            *summary.float.entry(op.clone()).or_default() += 1;
            if COMPUTE_OPS.contains(&op.as_str()) && is_default_domain(&n) {
                summary.kept.push(if n.name.is_empty() {
                    n.output[0].clone()
                } else {
                    n.name.clone()
                });
            }
        }
        let outs: Vec<String> = n.output.clone();
        nodes.push(n);
        for t in outs.iter().filter(|t| !graph_outputs.contains(t.as_str())) {
            if let Some(&p) = params.get(t) {
                pair(t, p, &mut nodes, &mut new_inits);
                summary.qdq_pairs += 1;
            }
        }
    }
    let mut graph = g.clone();
    graph.node = nodes;
    // Quantized weights replace float ones no longer read anywhere.
    let read: HashSet<&str> = graph
        .node
        .iter()
        .flat_map(|n| n.input.iter().map(String::as_str))
        .collect();
    let mut initializer: Vec<TensorProto> = g
        .initializer
        .iter()
        .filter(|t| !replaced.contains(&t.name) || read.contains(t.name.as_str()))
        .cloned()
        .collect();
    initializer.extend(new_inits);
    graph.initializer = initializer;
    graph.value_info.clear();
    let mut out = model.clone();
    out.graph = Some(graph);
    Ok((out, summary))
}

/// Points a quantized `Conv` at per-channel int8 weights and an int32 bias (see the
/// module docs); its data input already reads the dequantized activation.
/// Returns the weights' `DequantizeLinear` nodes (to go before it) and the float
/// initializers it no longer reads.
fn quantize_conv(
    n: &mut NodeProto,
    x: &str,
    inits: &HashMap<&str, &TensorProto>,
    params: &HashMap<String, (f32, i32)>,
    settings: &Settings,
    new_inits: &mut Vec<TensorProto>,
) -> Result<(Vec<NodeProto>, Vec<String>), QuantizeError> {
    let x = x.to_string();
    let (x_scale, _) = *params
        .get(&x)
        .ok_or_else(|| QuantizeError::MissingRange(x.clone()))?;
    let wname = n.input[1].clone();
    let w = inits[wname.as_str()];
    let values = scale::f32_values(w)?;
    let out_ch = *w.dims.first().unwrap_or(&0) as usize;
    if out_ch == 0 || !values.len().is_multiple_of(out_ch) {
        return Err(QuantizeError::Initializer {
            name: wname,
            reason: format!("dims {:?} are not a convolution's weights", w.dims),
        });
    }
    let (scales, raw) = scale::weights(&values, out_ch, settings.reduce_range);
    let names = |t: &str| {
        (
            format!("{t}_quantized"),
            format!("{t}_scale"),
            format!("{t}_zero_point"),
        )
    };
    let (wq, ws, wz) = names(&wname);
    new_inits.push(tensor_bytes(&wq, &w.dims, DataType::Int8, raw));
    new_inits.push(tensor_f32(&ws, &[out_ch as i64], &scales));
    new_inits.push(tensor_bytes(
        &wz,
        &[out_ch as i64],
        DataType::Int8,
        vec![0; out_ch],
    ));
    let mut pre = vec![qnode(
        "DequantizeLinear",
        [&wq, &ws, &wz],
        &format!("{wname}_dequantized"),
        Some(0),
    )];
    n.input[1] = format!("{wname}_dequantized");
    let mut replaced = vec![wname.clone()];
    if let Some(bname) = n.input.get(2).filter(|b| !b.is_empty()).cloned() {
        let b = inits
            .get(bname.as_str())
            .ok_or_else(|| QuantizeError::Initializer {
                name: bname.clone(),
                reason: "a convolution bias computed at run time".into(),
            })?;
        let bias = scale::f32_values(b)?;
        if bias.len() != out_ch {
            return Err(QuantizeError::Initializer {
                name: bname,
                reason: format!("{} values for {out_ch} output channels", bias.len()),
            });
        }
        let (bscales, raw) = scale::bias(&bias, &scales, x_scale);
        let (bq, bs, bz) = names(&bname);
        new_inits.push(tensor_bytes(&bq, &[out_ch as i64], DataType::Int32, raw));
        new_inits.push(tensor_f32(&bs, &[out_ch as i64], &bscales));
        new_inits.push(tensor_bytes(
            &bz,
            &[out_ch as i64],
            DataType::Int32,
            vec![0; 4 * out_ch],
        ));
        pre.push(qnode(
            "DequantizeLinear",
            [&bq, &bs, &bz],
            &format!("{bname}_dequantized"),
            Some(0),
        ));
        n.input[2] = format!("{bname}_dequantized");
        replaced.push(bname);
    }
    Ok((pre, replaced))
}
