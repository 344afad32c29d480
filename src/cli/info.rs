//! `cyolo info`: what a model file holds, read without ONNX Runtime.

use anyhow::Context;
use complex_yolo::model::{METADATA_KEY, ModelMeta};
use complex_yolo::onnx::{ModelInfo, TensorInfo};
use std::path::PathBuf;

/// Arguments of `cyolo info`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// ONNX model file (default: the shipped model).
    #[arg(env = "CYOLO_MODEL", default_value = super::DEFAULT_MODEL)]
    pub model: PathBuf,
    /// Print one JSON document instead of text.
    #[arg(long, env = "CYOLO_INFO_JSON")]
    pub json: bool,
}

fn shape(t: &TensorInfo) -> String {
    match &t.shape {
        Some(dims) => format!(
            "[{}]",
            dims.iter()
                .map(|d| d.to_string())
                .collect::<Vec<_>>()
                .join(", ")
        ),
        None => "(no shape)".into(),
    }
}

/// Runs `cyolo info`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let info = ModelInfo::read(&args.model)
        .with_context(|| format!("cannot read model {}", args.model.display()))?;
    let meta = info
        .metadata
        .get(METADATA_KEY)
        .map(|j| ModelMeta::from_json(j));
    let check = match &meta {
        Some(Ok(m)) => m
            .check_io(&info.input_shapes(), &info.output_shapes())
            .map_err(|e| e.to_string()),
        Some(Err(e)) => Err(e.to_string()),
        None => Err(format!(
            "no `{METADATA_KEY}` metadata: the server would refuse this model"
        )),
    };
    if args.json {
        let doc = serde_json::json!({
            "path": args.model.display().to_string(),
            "info": info,
            "nodes": info.node_count(),
            "metadata": meta.as_ref().and_then(|m| m.as_ref().ok()),
            "valid": check.is_ok(),
            "problem": check.as_ref().err(),
        });
        outln!("{}", serde_json::to_string_pretty(&doc)?)?;
        return Ok(());
    }
    outln!("model      {}", args.model.display())?;
    outln!(
        "producer   {} {} (IR {}, opsets {})",
        info.producer_name,
        info.producer_version,
        info.ir_version,
        info.opsets
            .iter()
            .map(|(d, v)| format!("{d} {v}"))
            .collect::<Vec<_>>()
            .join(", ")
    )?;
    outln!(
        "parameters {} in {} initializers",
        info.parameters,
        info.initializers
    )?;
    outln!(
        "nodes      {} ({})",
        info.node_count(),
        info.ops
            .iter()
            .map(|(op, n)| format!("{op} {n}"))
            .collect::<Vec<_>>()
            .join(", ")
    )?;
    for t in &info.inputs {
        outln!("input      {} {} {}", t.name, t.elem_type, shape(t))?;
    }
    for t in &info.outputs {
        outln!("output     {} {} {}", t.name, t.elem_type, shape(t))?;
    }
    if let Some(Ok(m)) = &meta {
        outln!("metadata\n{}", serde_json::to_string_pretty(m)?)?;
    }
    for (k, v) in info
        .metadata
        .iter()
        .filter(|(k, _)| k.as_str() != METADATA_KEY)
    {
        outln!("meta {k} = {v}")?;
    }
    match check {
        Ok(()) => outln!("valid      yes: metadata matches the tensors"),
        Err(e) => outln!("valid      NO: {e}"),
    }
}
