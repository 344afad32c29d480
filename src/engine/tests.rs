//! Engine tests against tiny generated ONNX models.
use super::fake::meta;
use super::testmodel::{mish_model_bytes, model_bytes};
use super::*;
use crate::bev::{BevEncoder, BevTensor};
use crate::model::ModelMeta;
use crate::pointcloud::Point;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::Mutex;

/// A one-frame BEV tensor of `m`'s grid with a few hundred points placed by `seed`.
/// 400 scattered points, different for each `seed`.
fn points(seed: usize) -> Vec<Point> {
    (0..400)
        .map(|i| {
            let k = (i * 7919 + seed * 104_729) % 10_000;
            Point::new(
                2.0 + (k % 100) as f32 * 0.35,
                -30.0 + (k / 100) as f32 * 0.6,
                -1.5 + (i % 7) as f32 * 0.3,
                (i % 10) as f32 / 10.0,
            )
        })
        .collect()
}

fn frame(m: &ModelMeta, seed: usize) -> BevTensor {
    let mut enc = BevEncoder::new(&m.bev);
    let mut out = enc.tensor(1);
    enc.encode(&points(seed), &mut out);
    out
}

fn write_model(dir: &tempfile::TempDir, name: &str, bytes: &[u8]) -> PathBuf {
    let p = dir.path().join(name);
    std::fs::write(&p, bytes).unwrap();
    p
}

fn cpu() -> EngineConfig {
    EngineConfig {
        device: Device::Cpu,
        intra_threads: 1,
        ..EngineConfig::default()
    }
}

#[test]
fn finds_the_runtime_and_names_missing_paths() {
    let path = init_runtime(None).unwrap();
    assert!(path.is_file(), "{}", path.display());
    let err = locate_runtime(Some(Path::new("/nonexistent/libonnxruntime.so"))).unwrap_err();
    let msg = err.to_string();
    assert!(
        msg.contains("/nonexistent/libonnxruntime.so") && msg.contains("1.31"),
        "{msg}"
    );
}

#[test]
fn loads_and_runs_a_model_with_metadata() {
    let dir = tempfile::tempdir().unwrap();
    let m = meta(32, 64, &[8, 16]);
    let path = write_model(&dir, "ok.onnx", &model_bytes(&m, Some(&m.to_json())));
    let model = OnnxModel::load(&path, &cpu()).unwrap();
    assert_eq!(model.meta(), &m);
    assert_eq!(model.device(), Device::Cpu);
    // The session reports the file's named batch axis and element type.
    let input = &model.inputs()[0];
    assert_eq!(input.elem_type, "FLOAT");
    assert_eq!(
        input.shape,
        Some(vec![
            crate::onnx::Dim::Param("batch".into()),
            crate::onnx::Dim::Fixed(3),
            crate::onnx::Dim::Fixed(32),
            crate::onnx::Dim::Fixed(64)
        ])
    );
    let frame = frame(&m, 1);
    let one = model.run(frame.view()).unwrap();
    assert_eq!(one.len(), 2);
    assert_eq!(one[0].shape(), [1, 20, 4, 8]);
    assert_eq!(one[1].shape(), [1, 20, 2, 4]);
    assert!(one[0].iter().any(|v| *v != 0.0));
    let pair = [frame.as_slice(), frame.as_slice()].concat();
    let two = model
        .run(ndarray::ArrayView4::from_shape((2, 3, 32, 64), &pair).unwrap())
        .unwrap();
    assert_eq!(two[0].shape(), [2, 20, 4, 8]);
    for (a, b) in one[0].iter().zip(view(&two[0], 1).unwrap()) {
        assert!((a - b).abs() < 1e-5);
    }
    assert!(view(&two[0], 2).is_none());
    let cut = frame.view().slice_move(ndarray::s![.., .., ..10, ..]);
    let err = model.run(cut).unwrap_err();
    assert!(matches!(err, EngineError::Input(_)), "{err}");
}

/// A model's ONNX `Mish` runs as the fast function ([`prepare_model`]) and gives the
/// definition's values: the same heads with and without it differ by exactly `mish`
/// elementwise, in ONNX Runtime.
#[test]
fn runs_the_fast_mish_function_as_defined() {
    let dir = tempfile::tempdir().unwrap();
    let m = meta(32, 64, &[8, 16]);
    let plain = write_model(&dir, "plain.onnx", &model_bytes(&m, Some(&m.to_json())));
    let mish = write_model(&dir, "mish.onnx", &mish_model_bytes(&m, Some(&m.to_json())));
    let info = crate::onnx::read_model_info(&mish).unwrap();
    assert_eq!(info.ops["Mish"], 2);
    let Prepared::FastMish(prepared, n) = prepare_model(&std::fs::read(&mish).unwrap()) else {
        panic!("Mish not retargeted");
    };
    assert_eq!(n, 2, "both Mish nodes run as the fast function");
    let prepared = crate::onnx::ModelInfo::from_bytes(&prepared).unwrap();
    assert_eq!(prepared.ops["ai.complex_yolo::Mish"], 2);
    assert_eq!(
        prepare_model(&std::fs::read(&plain).unwrap()),
        Prepared::AsIs
    );
    assert_eq!(prepare_model(b"not a model"), Prepared::AsIs);
    let (plain, mish) = (
        OnnxModel::load(&plain, &cpu()).unwrap(),
        OnnxModel::load(&mish, &cpu()).unwrap(),
    );
    let x = frame(&m, 3);
    let (a, b) = (plain.run(x.view()).unwrap(), mish.run(x.view()).unwrap());
    let mut range = (f32::MAX, f32::MIN);
    for (a, b) in a.iter().zip(&b) {
        assert_eq!(a.shape(), b.shape());
        for (&x, &y) in a.iter().zip(b.iter()) {
            let want = crate::onnx::functions::mish_reference(x);
            assert!(
                (y - want).abs() <= 1e-5 * want.abs().max(1e-2),
                "mish({x}) = {y}, want {want}"
            );
            range = (range.0.min(x), range.1.max(x));
        }
    }
    assert!(range.0 < -0.3 && range.1 > 0.3, "inputs span {range:?}");
}

#[test]
fn refuses_models_without_or_with_wrong_metadata() {
    let dir = tempfile::tempdir().unwrap();
    let m = meta(32, 64, &[8]);
    let none = write_model(&dir, "none.onnx", &model_bytes(&m, None));
    let err = OnnxModel::load(&none, &cpu()).unwrap_err();
    let msg = err.to_string();
    assert!(
        matches!(
            err,
            EngineError::Meta {
                source: MetaError::Missing,
                ..
            }
        ),
        "{msg}"
    );
    assert!(
        msg.contains("complex_yolo") && msg.contains("none.onnx"),
        "{msg}"
    );

    let mut wrong = m.clone();
    wrong.classes.pop();
    let path = write_model(&dir, "wrong.onnx", &model_bytes(&m, Some(&wrong.to_json())));
    let msg = OnnxModel::load(&path, &cpu()).unwrap_err().to_string();
    assert!(msg.contains("axis 1") && msg.contains("head8"), "{msg}");

    let path = write_model(&dir, "json.onnx", &model_bytes(&m, Some("{not json")));
    let msg = OnnxModel::load(&path, &cpu()).unwrap_err().to_string();
    assert!(msg.contains("not valid JSON"), "{msg}");

    let garbage = write_model(&dir, "garbage.onnx", b"this is not an onnx model at all");
    let err = OnnxModel::load(&garbage, &cpu()).unwrap_err();
    assert!(matches!(err, EngineError::Model { .. }), "{err}");
    assert!(err.to_string().contains("garbage.onnx"), "{err}");

    let err = OnnxModel::load(&dir.path().join("missing.onnx"), &cpu()).unwrap_err();
    assert!(err.to_string().contains("no such file"), "{err}");
}

#[cfg(not(feature = "cuda"))]
#[test]
fn cuda_without_the_feature_is_a_clear_error_and_auto_is_cpu() {
    let dir = tempfile::tempdir().unwrap();
    let m = meta(16, 32, &[8]);
    let path = write_model(&dir, "m.onnx", &model_bytes(&m, Some(&m.to_json())));
    let cfg = EngineConfig {
        device: Device::Cuda,
        ..cpu()
    };
    let err = OnnxModel::load(&path, &cfg).unwrap_err();
    assert!(err.to_string().contains("cuda"), "{err}");
    let cfg = EngineConfig {
        device: Device::Auto,
        ..cpu()
    };
    assert_eq!(OnnxModel::load(&path, &cfg).unwrap().device(), Device::Cpu);
    assert_eq!("GPU".parse::<Device>().unwrap(), Device::Cuda);
    assert!("tpu".parse::<Device>().is_err());
}

#[cfg(feature = "cuda")]
#[test]
fn auto_falls_back_to_cpu_when_cuda_cannot_register() {
    use ::ort::ep::ExecutionProvider;
    let dir = tempfile::tempdir().unwrap();
    let m = meta(16, 32, &[8]);
    let path = write_model(&dir, "m.onnx", &model_bytes(&m, Some(&m.to_json())));
    init_runtime(None).unwrap();
    let cfg = EngineConfig {
        device: Device::Auto,
        ..cpu()
    };
    let model = OnnxModel::load(&path, &cfg).unwrap();
    if !::ort::ep::CUDA::is_available().unwrap_or(false) {
        assert_eq!(model.device(), Device::Cpu);
        let cfg = EngineConfig {
            device: Device::Cuda,
            ..cpu()
        };
        let err = OnnxModel::load(&path, &cfg).unwrap_err();
        assert!(err.to_string().contains("CUDA"), "{err}");
    }
    // Whatever the device, the model runs.
    assert_eq!(model.run(frame(&m, 2).view()).unwrap().len(), 1);
}

#[test]
fn tensorrt_without_a_gpu_falls_back_to_the_cpu() {
    let dir = tempfile::tempdir().unwrap();
    let m = meta(16, 32, &[8]);
    let path = write_model(&dir, "m.onnx", &model_bytes(&m, Some(&m.to_json())));
    init_runtime(None).unwrap();
    let gpu = GpuConfig {
        tensorrt: true,
        trt_precision: TrtPrecision::Int8,
        trt_cache: Some(dir.path().join("trt")),
        io_binding: true,
    };
    // This machine has no GPU (a GPU machine checks the TensorRT path with `cyolo bench`).
    for device in [Device::Auto, Device::Cpu] {
        let cfg = EngineConfig {
            device,
            gpu: gpu.clone(),
            ..cpu()
        };
        let model = OnnxModel::load(&path, &cfg).unwrap();
        assert_eq!(model.device(), Device::Cpu, "{device}");
        let heads = model.run(frame(&m, 3).view()).unwrap();
        assert_eq!(heads[0].shape(), [1, 20, 2, 4]);
        // The CPU result is the plain session's.
        let plain = OnnxModel::load(&path, &cpu()).unwrap();
        assert_eq!(plain.run(frame(&m, 3).view()).unwrap(), heads);
    }
    for (s, p) in [
        ("fp32", TrtPrecision::Fp32),
        ("FP16", TrtPrecision::Fp16),
        ("int8", TrtPrecision::Int8),
    ] {
        assert_eq!(s.parse::<TrtPrecision>(), Ok(p));
        assert_eq!(p.to_string(), s.to_ascii_lowercase());
    }
    let err = "int4".parse::<TrtPrecision>().unwrap_err();
    assert!(err.contains("fp16"), "{err}");
    assert_eq!(
        EngineConfig::default().gpu.trt_precision,
        TrtPrecision::Fp16
    );
}

fn engine(rows: usize, cols: usize, cfg: EngineConfig) -> (tempfile::TempDir, Engine) {
    let dir = tempfile::tempdir().unwrap();
    let m = meta(rows, cols, &[8]);
    let path = write_model(&dir, "m.onnx", &model_bytes(&m, Some(&m.to_json())));
    let e = Engine::start(&path, cfg, None).unwrap();
    (dir, e)
}

#[test]
fn engine_answers_every_accepted_job_and_refuses_when_full() {
    let cfg = EngineConfig {
        queue_size: 2,
        ..cpu()
    };
    let (_dir, e) = engine(256, 512, cfg);
    assert!(e.wait_ready(Duration::from_secs(30)));
    let m = e.meta().clone();
    let mut accepted = Vec::new();
    let mut refused = 0;
    // Tensors first, so the submissions come faster than the worker can drain them.
    let buffers: Vec<BevTensor> = (0..40).map(|i| frame(&m, i)).collect();
    for buf in buffers {
        match e.submit(buf) {
            Ok(rx) => accepted.push(rx),
            Err(r) => {
                assert!(matches!(r.error, EngineError::QueueFull));
                assert_eq!(r.input.shape(), [1, 3, 256, 512]);
                refused += 1;
            }
        }
    }
    assert!(refused > 0, "a queue of 2 should overflow");
    for rx in accepted {
        let out = rx.blocking_recv().unwrap();
        let heads = out.result.unwrap();
        assert_eq!(heads[0].shape(), [1, 20, 32, 64]);
        assert_eq!(out.input.shape(), [1, 3, 256, 512]);
    }
    assert_eq!(e.queue_depth(), 0);
    // Another grid's tensor, and a job of no frame, are refused.
    let err = e.submit(frame(&meta(32, 64, &[8]), 0)).unwrap_err();
    assert!(matches!(err.error, EngineError::Input(_)));
    let err = e.submit(BevTensor::new(&m.bev, 0)).unwrap_err();
    assert!(matches!(err.error, EngineError::Input(_)));
    // A job of two frames (the views of one rotation) runs as one batch of two and is
    // answered with both frames' heads, in order.
    let out = e
        .submit(BevTensor::new(&m.bev, 2))
        .unwrap()
        .blocking_recv()
        .unwrap();
    assert_eq!(out.batch_size, 2);
    assert_eq!(out.result.unwrap()[0].shape(), [2, 20, 32, 64]);
    assert_eq!(out.input.shape(), [2, 3, 256, 512]);
    e.shutdown();
    assert!(matches!(
        e.submit(frame(&m, 0)).unwrap_err().error,
        EngineError::Stopped
    ));
}

#[test]
fn engine_micro_batches() {
    let batches = Arc::new(Mutex::new(Vec::new()));
    let seen = batches.clone();
    let observer: BatchObserver = Arc::new(move |s: &BatchStats| seen.lock().unwrap().push(s.size));
    let dir = tempfile::tempdir().unwrap();
    let m = meta(32, 64, &[8]);
    let path = write_model(&dir, "m.onnx", &model_bytes(&m, Some(&m.to_json())));
    let cfg = EngineConfig {
        max_batch: 4,
        batch_wait: Duration::from_millis(200),
        queue_size: 8,
        ..cpu()
    };
    let e = Engine::start(&path, cfg, Some(observer)).unwrap();
    assert!(e.wait_ready(Duration::from_secs(30)));
    let rxs: Vec<_> = (0..4).map(|i| e.submit(frame(&m, i)).unwrap()).collect();
    let outs: Vec<_> = rxs
        .into_iter()
        .map(|r| r.blocking_recv().unwrap())
        .collect();
    assert!(
        outs.iter().any(|o| o.batch_size > 1),
        "{:?}",
        batches.lock().unwrap()
    );
    // Each frame gets its own output, the same as running it alone.
    let model = OnnxModel::load(&path, &cpu()).unwrap();
    for (i, o) in outs.iter().enumerate() {
        let alone = model.run(frame(&m, i).view()).unwrap();
        let got = &o.result.as_ref().unwrap()[0];
        assert_eq!(got.shape(), alone[0].shape());
        for (a, b) in alone[0].iter().zip(got) {
            assert!((a - b).abs() < 1e-4);
        }
    }
    assert_eq!(batches.lock().unwrap().iter().sum::<usize>(), 4);
    // A two-frame job batched with one-frame jobs gets its own two frames back, in order.
    let pair = {
        let mut enc = BevEncoder::new(&m.bev);
        let mut t = enc.tensor(2);
        enc.encode_batch(&[&points(7), &points(8)], &mut t);
        t
    };
    let first = e.submit(frame(&m, 5)).unwrap();
    let both = e.submit(pair).unwrap();
    let last = e.submit(frame(&m, 6)).unwrap();
    let (first, both, last) = (
        first.blocking_recv().unwrap(),
        both.blocking_recv().unwrap(),
        last.blocking_recv().unwrap(),
    );
    assert!(both.batch_size >= 2, "{:?}", batches.lock().unwrap());
    let heads = both.result.unwrap();
    assert_eq!(heads[0].shape()[0], 2);
    for (k, seed) in [(0, 7), (1, 8)] {
        let alone = model.run(frame(&m, seed).view()).unwrap();
        let got = heads[0].index_axis(ndarray::Axis(0), k);
        for (a, b) in alone[0].index_axis(ndarray::Axis(0), 0).iter().zip(got) {
            assert!((a - b).abs() < 1e-4, "frame {k} of the pair");
        }
    }
    for (o, seed) in [(first, 5), (last, 6)] {
        let alone = model.run(frame(&m, seed).view()).unwrap();
        let got = &o.result.unwrap()[0];
        assert_eq!(got.shape(), alone[0].shape());
        for (a, b) in alone[0].iter().zip(got) {
            assert!((a - b).abs() < 1e-4);
        }
    }
    assert_eq!(batches.lock().unwrap().iter().sum::<usize>(), 8);
}

#[test]
fn worker_count_is_one_single_threaded_session_per_core_on_cpu_by_default() {
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let auto = EngineConfig::default();
    assert_eq!((auto.workers, auto.intra_threads), (0, 1));
    assert_eq!(auto.worker_count(Device::Cpu), cores);
    assert_eq!(auto.worker_count(Device::Auto), cores);
    assert_eq!(auto.worker_count(Device::Cuda), 1);
    let all_threads = EngineConfig {
        intra_threads: 0,
        ..EngineConfig::default()
    };
    assert_eq!(all_threads.worker_count(Device::Cpu), 1);
    let wide = EngineConfig {
        intra_threads: cores + 1,
        ..EngineConfig::default()
    };
    assert_eq!(wide.worker_count(Device::Cpu), 1, "at least one");
    let fixed = EngineConfig {
        workers: 3,
        ..EngineConfig::default()
    };
    assert_eq!(fixed.worker_count(Device::Cpu), 3);
    assert_eq!(fixed.worker_count(Device::Cuda), 3);
}

/// Every worker's session comes from the bytes read once: replacing or removing the
/// file after [`ModelFile::read`] changes none of them.
#[test]
fn sessions_are_built_from_the_bytes_read_once() {
    let dir = tempfile::tempdir().unwrap();
    let m = meta(32, 64, &[8, 16]);
    let path = write_model(&dir, "m.onnx", &mish_model_bytes(&m, Some(&m.to_json())));
    let file = ModelFile::read(&path).unwrap();
    assert_eq!(file.fast_mish(), 2);
    std::fs::write(&path, b"replaced by something that is not a model").unwrap();
    let a = OnnxModel::from_file(&file, &cpu()).unwrap();
    std::fs::remove_file(&path).unwrap();
    let b = OnnxModel::from_file(&file, &cpu()).unwrap();
    let x = frame(&m, 1);
    assert_eq!(a.run(x.view()).unwrap(), b.run(x.view()).unwrap());
    assert!(OnnxModel::load(&path, &cpu()).is_err());
}

#[test]
fn engine_start_loads_one_session_per_worker() {
    let dir = tempfile::tempdir().unwrap();
    let m = meta(32, 64, &[8, 16]);
    let path = write_model(&dir, "m.onnx", &model_bytes(&m, Some(&m.to_json())));
    let config = EngineConfig {
        device: Device::Cpu,
        ..EngineConfig::default()
    };
    let sessions = load_sessions(&path, &config).unwrap();
    assert_eq!(sessions.len(), config.worker_count(Device::Cpu));
    let engine = Engine::start(&path, config.clone(), None).unwrap();
    assert_eq!(engine.config().workers, config.worker_count(Device::Cpu));
}

/// A fake that notes which worker ran each batch.
struct Noting {
    id: usize,
    fake: super::fake::FakeBackend,
    ran: Arc<Mutex<Vec<usize>>>,
}

impl Backend for Noting {
    fn info(&self) -> &BackendInfo {
        self.fake.info()
    }

    fn run(&mut self, input: ndarray::ArrayView4<'_, f32>) -> Result<Vec<HeadOutput>, EngineError> {
        self.ran.lock().unwrap().push(self.id);
        self.fake.run(input)
    }
}

/// One job at a time (a paced sensor): the worker that went idle last takes the next, so
/// one session runs them all with its memory warm; two at once use both workers.
#[test]
fn an_idle_pool_hands_each_job_to_the_worker_idle_last() {
    let m = meta(32, 64, &[8]);
    let ran = Arc::new(Mutex::new(Vec::new()));
    let backends: Vec<WorkerBackend> = (0..3)
        .map(|id| {
            let fake =
                super::fake::FakeBackend::new(m.clone()).with_delay(Duration::from_millis(20));
            Box::new(Noting {
                id,
                fake,
                ran: ran.clone(),
            }) as WorkerBackend
        })
        .collect();
    let e = Engine::from_backends(backends, cpu(), None).unwrap();
    assert!(e.wait_ready(Duration::from_secs(10)));
    // Every worker has waited since its warm-up; forget the warm-up runs.
    std::thread::sleep(Duration::from_millis(50));
    ran.lock().unwrap().clear();
    for i in 0..6 {
        let out = e.submit(frame(&m, i)).unwrap().blocking_recv().unwrap();
        assert!(out.result.is_ok());
        // Idle again before the next job comes.
        std::thread::sleep(Duration::from_millis(10));
    }
    let one = ran.lock().unwrap().clone();
    assert_eq!(one.len(), 6);
    assert!(one.iter().all(|&w| w == one[0]), "taken in turn: {one:?}");
    // Two jobs at once: the second does not wait for the first's worker.
    ran.lock().unwrap().clear();
    let (a, b) = (
        e.submit(frame(&m, 7)).unwrap(),
        e.submit(frame(&m, 8)).unwrap(),
    );
    a.blocking_recv().unwrap();
    b.blocking_recv().unwrap();
    let two = ran.lock().unwrap().clone();
    assert_eq!(two.len(), 2);
    assert_ne!(two[0], two[1], "{two:?}");
    e.shutdown();
}
