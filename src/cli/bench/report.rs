//! The Markdown report of `cyolo bench`: every figure beside the bare inference time of
//! the same run.

use super::{BATCH, Figures};

/// The Markdown report.
pub(super) fn table(f: &Figures) -> String {
    let inf = f.inference.batch1_median_ms;
    let mut out = String::new();
    let mut line = |s: String| {
        out += &s;
        out.push('\n');
    };
    line(format!(
        "model {} ({}), device {}, {} CPUs, intra-threads {}",
        f.model, f.model_name, f.device, f.cpus, f.intra_threads
    ));
    line(format!(
        "{} real frames, {:.0} points on average\n",
        f.frames, f.mean_points
    ));
    line("| stage | ms/frame | × inference | notes |".into());
    line("|---|---:|---:|---|".into());
    let mut row = |name: String, v: f64, note: String| {
        line(format!("| {name} | {v:.3} | {:.3} | {note} |", v / inf));
    };
    for b in &f.bev {
        let grid = format!("{}×{} ({} grid)", b.rows, b.cols, b.grid);
        let same = if b.identical {
            "identical to the scalar tensors"
        } else {
            "DIFFERS from the scalar tensors"
        };
        row(
            format!("BEV scalar reference, {grid}"),
            b.scalar_ms,
            "p50".into(),
        );
        row(
            format!("BEV fast encoder, {grid}"),
            b.fast_ms,
            format!(
                "p50, {same}, avx2 {}, {:.1}× faster than scalar",
                b.avx2,
                b.scalar_ms / b.fast_ms
            ),
        );
        if let Some(n) = &b.numpy {
            row(
                format!("BEV numpy lexsort encoder, {grid}"),
                n.p50_ms,
                format!(
                    "p50; the fast encoder is {:.1}× faster; {} of {} frames' tensors identical",
                    n.p50_ms / b.fast_ms.max(1e-9),
                    n.frames_identical,
                    n.frames
                ),
            );
        }
        row(
            format!("BEV memset floor (`fill(0.0)`), {grid}"),
            b.memset_ms,
            format!("{:.1} MB tensor", (b.rows * b.cols * 3 * 4) as f64 / 1e6),
        );
        row(
            format!("BEV fast encoder's floor, {grid}"),
            b.read_floor_ms + b.touched_floor_ms,
            format!(
                "p50 of reading the frame {:.3} + p50 of writing the cells occupied now or \
                 by the frame before {:.3}",
                b.read_floor_ms, b.touched_floor_ms
            ),
        );
    }
    let i = &f.inference;
    row(
        "ONNX Runtime inference, batch 1, p50".into(),
        i.batch1_median_ms,
        format!("{} runs", i.batch1_runs),
    );
    row(
        "ONNX Runtime inference, batch 1, p99".into(),
        i.batch1_p99_ms,
        format!("{} runs", i.batch1_runs),
    );
    row(
        format!("ONNX Runtime inference, batch {BATCH}, per frame"),
        i.batch4_per_frame_ms,
        format!(
            "p50 run {:.3} ms over {} runs",
            i.batch4_median_ms, i.batch4_runs
        ),
    );
    for (name, v, note) in f.int8.iter().flat_map(super::int8::rows) {
        row(name, v, note);
    }
    let d = &f.decode;
    row(
        "decode + NMS + 3D lift".into(),
        d.default_ms,
        format!(
            "p50, model thresholds, {:.1} boxes/frame",
            d.mean_detections
        ),
    );
    row(
        "decode + NMS, worst request (`score=0`)".into(),
        d.worst_ms,
        format!(
            "every candidate passes the score; the {} best enter NMS ({:.1}× the default)",
            d.top_k,
            d.worst_ms / d.default_ms.max(1e-9)
        ),
    );
    row(
        "the same without the pre-NMS cap".into(),
        d.uncapped_ms,
        format!(
            "all candidates into NMS ({:.1}× the default)",
            d.uncapped_ms / d.default_ms.max(1e-9)
        ),
    );
    let c = &f.cover;
    for run in [&c.front, &c.surround] {
        row(
            format!(
                "one rotation, cover={} (BEV + inference + decode)",
                run.cover
            ),
            run.total_ms,
            format!(
                "p50 over {} rotations: BEV {:.3}, inference {:.3}, decode {:.3} ms; {:.1} boxes",
                c.rotations, run.bev_ms, run.inference_ms, run.decode_ms, run.mean_detections
            ),
        );
    }
    for b in &f.bev {
        if let Some(e) = &b.numpy_error {
            line(format!(
                "\nthe numpy baseline at the {} grid was not measured: {e}",
                b.grid
            ));
        }
    }
    line(format!(
        "\ncover=surround costs {:.2}× cover=front per rotation (inference alone {:.2}×; \
         target ≤ {:.1}×): {:.1} rotations/s against {:.1} on one session",
        c.ratio,
        c.inference_ratio,
        c.target_ratio,
        1e3 / c.surround.total_ms.max(1e-9),
        1e3 / c.front.total_ms.max(1e-9),
    ));
    line(format!(
        "\nbare inference alone allows {:.2} frames/s at batch 1, {:.2} at batch {BATCH}; served \
         traffic end to end: `cyolo loadtest --profile serving`",
        1e3 / inf,
        1e3 / f.inference.batch4_per_frame_ms,
    ));
    out
}
