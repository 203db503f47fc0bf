//! The arena backend re-implements every op of the shipped graphs (convolutions, products,
//! the LSTM's scan, the dueling head's reductions, the planner's flips and averaging) on its
//! own kernels and memory plan. A wrong stride, gate order, broadcast or a buffer the planner
//! let two live values share would change the numbers without any error, so this test holds
//! the arena to tract on every model's reference inputs (every output within 1e-5 of tract's,
//! relative to the output's scale where that exceeds 1,
//! and within `verify-model`'s 1e-4 of the exporter's reference), shipped and untrained test
//! models alike, and then checks that the two backends choose the same action on held-out
//! camera frames (`sitl render` of seeds 1,000,000..; `$FLIGHTD_HELDOUT_FRAMES` may name a
//! folder of 320x240 PNGs instead).

mod common;

use std::path::{Path, PathBuf};

use firmware_runtime::config::workspace_root;
use firmware_runtime::control::setpoint::argmax;
use firmware_runtime::control::window::{Features, WindowTensor};
use firmware_runtime::inference::arena::{ArenaBackend, ArenaModel};
use firmware_runtime::inference::backend::Backend;
use firmware_runtime::inference::card;
use firmware_runtime::inference::npy;
use firmware_runtime::inference::tract::{TractBackend, TractModel};
use firmware_runtime::inference::verify::TOLERANCE;

/// Largest allowed |arena - tract| on any output.
const PARITY: f32 = 1e-5;

fn max_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0f32, |m, d| if d.is_nan() { f32::INFINITY } else { m.max(d) })
}

/// Compare both backends on `model`'s reference vectors; returns the compared output count.
fn check(model: &Path) -> usize {
    let card = card::load(model).unwrap();
    let refs = card::reference_dir(model);
    let inputs: Vec<(String, npy::NpyArray)> = card.inputs.iter().map(|s| (s.name.clone(), npy::read(&refs.join(format!("input_{}.npy", s.name))).unwrap())).collect();
    let in_shapes: Vec<(&str, Vec<usize>)> = inputs.iter().map(|(n, a)| (n.as_str(), a.shape.clone())).collect();
    let out_shapes: Vec<(&str, Vec<usize>)> = card.outputs.iter().map(|s| (s.name.as_str(), s.shape.clone())).collect();
    let mut tract = TractModel::load(model, &in_shapes, &out_shapes).unwrap();
    let mut arena = ArenaModel::load(model, &in_shapes, &out_shapes).unwrap_or_else(|e| panic!("{}: arena load: {e}", model.display()));
    let ordered: Vec<&[f32]> = tract.input_names().iter().map(|n| inputs.iter().find(|(m, _)| m == n).map(|(_, a)| a.data.as_slice()).unwrap()).collect();
    let want = tract.run(&ordered).unwrap();
    // Twice: the second run must not see anything the first left in the arena (LSTM state).
    for round in 0..2 {
        let got = arena.run(&ordered).unwrap();
        let mut compared = 0;
        for spec in &card.outputs {
            let ix = tract.output_index(&spec.name).unwrap();
            assert_eq!(arena.output_index(&spec.name), Some(ix));
            let d = max_diff(&got[ix], &want[ix]);
            // 1e-5, relative to the output's scale where that exceeds 1 (Q-values of ~100 differ
            // by one float step, 1.5e-5, under any other summation order).
            let scale = want[ix].iter().fold(1f32, |m, v| m.max(v.abs()));
            eprintln!("{} {} (round {round}): max |arena - tract| {d:.2e} over {} values (max |tract| {scale:.3})", model.display(), spec.name, got[ix].len());
            assert!(d <= PARITY * scale, "{} output {}: arena differs from tract by {d:e} (> {PARITY:e} x {scale})", model.display(), spec.name);
            let file = refs.join(format!("output_{}.npy", spec.name));
            if file.exists() {
                let r = npy::read(&file).unwrap();
                let d = max_diff(&got[ix], &r.data);
                assert!(d <= TOLERANCE, "{} output {}: arena differs from the exporter's reference by {d:e}", model.display(), spec.name);
            }
            compared += 1;
        }
        assert!(compared > 0);
        if round == 1 {
            return compared;
        }
    }
    unreachable!()
}

fn models_in(dir: &Path) -> Vec<PathBuf> {
    ["encoder.onnx", "avoid_policy.onnx", "planner.onnx", "planner_stream.onnx"].iter().map(|f| dir.join(f)).filter(|p| p.exists()).collect()
}

#[test]
fn arena_matches_tract_on_shipped_reference_vectors() {
    let models = models_in(&workspace_root().join("onnx-models"));
    assert_eq!(models.len(), 4, "onnx-models/ should ship encoder, avoid_policy, planner and planner_stream");
    let outputs: usize = models.iter().map(|m| check(m)).sum();
    assert!(outputs >= 3 + 3 + 3);
}

#[test]
fn arena_matches_tract_on_untrained_test_models() {
    let models = models_in(&common::test_models());
    assert!(models.len() >= 2);
    for m in &models {
        check(m);
    }
}

/// Splitting the large products (and the first convolution) across threads
/// (`ArenaModel::set_threads`, `inference::split`) cuts each into disjoint columns or pixels,
/// each summed by the one-thread kernel in its order: every output bit of every shipped model
/// is the one-thread run's, on 2 and 3 threads, run after run.
#[test]
fn arena_threads_give_the_one_thread_bits_on_shipped_models() {
    let models = models_in(&workspace_root().join("onnx-models"));
    assert_eq!(models.len(), 4);
    for model in &models {
        let card = card::load(model).unwrap();
        let refs = card::reference_dir(model);
        let shapes: Vec<(&str, Vec<usize>)> = card.inputs.iter().map(|s| (s.name.as_str(), s.shape.clone())).collect();
        let outs: Vec<(&str, Vec<usize>)> = card.outputs.iter().map(|s| (s.name.as_str(), s.shape.clone())).collect();
        let mut one = ArenaModel::load(model, &shapes, &outs).unwrap();
        let inputs: Vec<npy::NpyArray> = one.input_names().to_vec().iter().map(|n| npy::read(&refs.join(format!("input_{n}.npy"))).unwrap()).collect();
        let ins: Vec<&[f32]> = inputs.iter().map(|a| a.data.as_slice()).collect();
        let want = one.run(&ins).unwrap();
        for threads in [2, 3] {
            let mut many = ArenaModel::load(model, &shapes, &outs).unwrap();
            many.set_threads(threads).unwrap();
            assert_eq!(many.threads(), threads);
            for round in 0..3 {
                let got = many.run(&ins).unwrap();
                for (o, (g, w)) in got.iter().zip(&want).enumerate() {
                    let same = g.len() == w.len() && g.iter().zip(w).all(|(x, y)| x.to_bits() == y.to_bits());
                    assert!(same, "{} output {o} on {threads} threads (run {round}): not the one-thread bits (max diff {:e})", model.display(), max_diff(g, w));
                }
            }
        }
    }
}

/// `ArenaModel::profile` times the plan it runs: one entry per top-level step, each named by
/// its kernel, and a profiled model still computes the reference outputs afterwards.
#[test]
fn arena_profile_names_and_times_every_step() {
    let model = common::test_models().join("planner_stream.onnx");
    let card = card::load(&model).unwrap();
    let shapes: Vec<(&str, Vec<usize>)> = card.inputs.iter().map(|s| (s.name.as_str(), s.shape.clone())).collect();
    let outs: Vec<(&str, Vec<usize>)> = card.outputs.iter().map(|s| (s.name.as_str(), s.shape.clone())).collect();
    let mut arena = ArenaModel::load(&model, &shapes, &outs).unwrap();
    let prof = arena.profile(3).unwrap();
    assert_eq!(prof.len(), arena.steps());
    assert!(prof.iter().all(|s| s.ms >= 0.0 && s.ms.is_finite() && !s.step.is_empty()));
    let gemms: Vec<_> = prof.iter().filter(|s| s.step.starts_with("gemm")).collect();
    assert!(gemms.iter().any(|s| s.step.contains("16x1152")), "the 16-row recurrent product is not among {gemms:?}");
    let refs = card::reference_dir(&model);
    let inputs: Vec<npy::NpyArray> = arena.input_names().to_vec().iter().map(|n| npy::read(&refs.join(format!("input_{n}.npy"))).unwrap()).collect();
    let got = arena.run(&inputs.iter().map(|a| a.data.as_slice()).collect::<Vec<_>>()).unwrap();
    let want = npy::read(&refs.join("output_q.npy")).unwrap();
    let d = max_diff(&got[arena.output_index("q").unwrap()], &want.data);
    assert!(d <= TOLERANCE, "after profiling, q differs from the reference by {d:e}");
}

/// Held-out camera frames: `$FLIGHTD_HELDOUT_FRAMES`, else rendered by the workspace's
/// `sitl render` for seeds 1,000,000..1,000,039 into a temporary folder.
fn held_out_frames() -> Vec<PathBuf> {
    let dir = match std::env::var_os("FLIGHTD_HELDOUT_FRAMES") {
        Some(d) => PathBuf::from(d),
        None => {
            let sitl = workspace_root().join("target/release/sitl");
            assert!(sitl.exists(), "{} missing: build it (`cargo build --release --workspace --bins`) or set FLIGHTD_HELDOUT_FRAMES to a folder of 320x240 PNG frames", sitl.display());
            let dir = std::env::temp_dir().join(format!("arena-heldout-{}", std::process::id()));
            let seeds: Vec<String> = (1_000_000u64..1_000_040).map(|s| s.to_string()).collect();
            let status = std::process::Command::new(&sitl).args(["render", "--out"]).arg(&dir).args(["--seeds", &seeds.join(",")]).status().unwrap();
            assert!(status.success(), "sitl render failed");
            dir
        }
    };
    let pngs: Vec<PathBuf> = std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().path()).filter(|p| p.extension().is_some_and(|e| e == "png")).collect();
    // `sitl render` also writes depth and top views: its camera frames only, when present.
    let camera: Vec<PathBuf> = pngs.iter().filter(|p| p.to_string_lossy().ends_with("_camera.png")).cloned().collect();
    let mut frames = if camera.is_empty() { pngs } else { camera };
    frames.sort();
    frames
}

#[test]
fn arena_and_tract_choose_the_same_actions_on_held_out_frames() {
    let dir = workspace_root().join("onnx-models");
    let (enc, pol) = (dir.join("encoder.onnx"), dir.join("avoid_policy.onnx"));
    let mut tract = TractBackend::load(&enc, &pol).unwrap();
    let mut arena = ArenaBackend::load(&enc, &pol).unwrap();
    let frames = held_out_frames();
    assert!(frames.len() >= 100, "only {} held-out frames", frames.len());
    let mut rgb = vec![0u8; 320 * 240 * 3];
    let mut scratch = Vec::new();
    // Windows slide over the frames in order (each frame's features enter as the newest).
    let (mut wt, mut wa): (WindowTensor, WindowTensor) = ([[0.0; 256]; 5], [[0.0; 256]; 5]);
    let (mut agree, mut worst_f, mut worst_q, mut q_scale) = (0usize, 0f32, 0f32, 1f32);
    for (i, frame) in frames.iter().enumerate() {
        firmware_runtime::camera::replay::decode_png(frame, &mut rgb, &mut scratch).unwrap();
        let (mut ft, mut fa): (Features, Features) = ([0.0; 256], [0.0; 256]);
        tract.encode(&rgb, &mut ft).unwrap();
        arena.encode(&rgb, &mut fa).unwrap();
        worst_f = worst_f.max(max_diff(&ft, &fa));
        if i == 0 {
            wt = [ft; 5];
            wa = [fa; 5];
        } else {
            wt.rotate_left(1);
            wt[4] = ft;
            wa.rotate_left(1);
            wa[4] = fa;
        }
        let (mut qt, mut qa) = ([0f32; 5], [0f32; 5]);
        tract.policy(&wt, &mut qt).unwrap();
        arena.policy(&wa, &mut qa).unwrap();
        worst_q = worst_q.max(max_diff(&qt, &qa));
        q_scale = qt.iter().fold(q_scale, |m, v| m.max(v.abs()));
        agree += usize::from(argmax(&qt).unwrap() == argmax(&qa).unwrap());
    }
    eprintln!("held-out frames: {agree}/{} actions agree; max |features diff| {worst_f:.2e}, max |q diff| {worst_q:.2e}", frames.len());
    assert!(worst_f <= PARITY && worst_q <= PARITY * q_scale, "features {worst_f:e}, q {worst_q:e} (q scale {q_scale})");
    assert_eq!(agree, frames.len(), "actions differ on {} of {} frames", frames.len() - agree, frames.len());
}
