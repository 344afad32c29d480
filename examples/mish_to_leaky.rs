//! Graph surgery for a speed measurement: a copy of a model with every `Mish` replaced by
//! `LeakyRelu(0.1)`, its weights unchanged. Its detections mean nothing; it shows what
//! INT8 gains on a network whose activations all have integer kernels, before a network
//! trained with such activations exists (`docs/figures.md`, INT8).
//!
//! `cargo run --release --example mish_to_leaky -- IN.onnx OUT.onnx`

use complex_yolo::onnx::{attr_float, read_model, write_model};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [input, output] = args.as_slice() else {
        return Err("usage: mish_to_leaky IN.onnx OUT.onnx".into());
    };
    let mut model = read_model(input)?;
    let graph = model.graph.as_mut().ok_or("the model has no graph")?;
    let mut n = 0;
    for node in &mut graph.node {
        if node.op_type == "Mish" && matches!(node.domain.as_str(), "" | "ai.onnx") {
            node.op_type = "LeakyRelu".into();
            node.attribute = vec![attr_float("alpha", 0.1)];
            n += 1;
        }
    }
    write_model(&model, output)?;
    println!("{output}: {n} Mish nodes replaced by LeakyRelu(0.1)");
    Ok(())
}
