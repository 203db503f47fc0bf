//! The arena backend exists so that the 15 Hz loop allocates nothing on any thread: tract's
//! plan allocated 5 times per encoder run and 160 per policy run (its LSTM scan re-spawned per
//! window), heap traffic and jitter for the life of a flight. Every activation is planned into
//! one arena at load; this test proves the runs allocate nothing. A counting global allocator
//! (all threads, not just this one) counts 1,000 runs each of the encoder, the avoidance
//! policy (through the `Backend` trait the inference thread uses), the planner and its streaming
//! form (through `PlannerNet`, as `flightd plan` and a mission run it), after the load and the
//! warm-up run. Any allocation added to a run fails it.
//!
//! One test in this binary, so that no other test's thread allocates during the count. The
//! count is taken in chunks of 100 runs: libtest's own thread prints a notice (allocating) once
//! when a test passes 60 s, so at most one chunk is counted again; an allocation of the runs
//! shows in every chunk, again in the recount, and fails the test.


use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

use firmware_runtime::alloc_count::CountingAlloc;
use firmware_runtime::config::workspace_root;
use firmware_runtime::control::window::{Features, WindowTensor};
use firmware_runtime::inference::arena::{ArenaBackend, ArenaModel};
use firmware_runtime::inference::backend::Backend;
use firmware_runtime::plan::model::PlannerNet;
use firmware_runtime::plan::rollout::{HeadingQ, OBS_LEN, PLAN_WINDOW};

static COUNTING: AtomicBool = AtomicBool::new(false);
static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

fn note() {
    if COUNTING.load(Ordering::Relaxed) {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
    }
}

#[global_allocator]
static GLOBAL: CountingAlloc = CountingAlloc::new(note);

const RUNS: usize = 1000;
const CHUNK: usize = 100;

/// Allocations (all threads) during `RUNS` calls of `run`, in chunks; one chunk may be
/// recounted once (see the module note). Returns (allocations, recounted chunks).
fn count(name: &str, mut run: impl FnMut(usize)) -> u64 {
    let mut recounted = false;
    let mut total = 0;
    let mut chunk = 0;
    while chunk < RUNS / CHUNK {
        ALLOCATIONS.store(0, Ordering::Relaxed);
        COUNTING.store(true, Ordering::Relaxed);
        for i in 0..CHUNK {
            run(chunk * CHUNK + i);
        }
        COUNTING.store(false, Ordering::Relaxed);
        let n = ALLOCATIONS.load(Ordering::Relaxed);
        if n > 0 && !recounted {
            recounted = true;
            eprintln!("{name}: {n} allocations in chunk {chunk}; counting it again");
            continue;
        }
        total += n;
        chunk += 1;
    }
    eprintln!("{name}: {total} allocations in {RUNS} runs");
    total
}

#[test]
fn zero_alloc_arena_runs() {
    let dir = workspace_root().join("onnx-models");
    let mut backend = ArenaBackend::load(&dir.join("encoder.onnx"), &dir.join("avoid_policy.onnx")).unwrap();
    backend.warm_up().unwrap();
    let mut planner = ArenaModel::load(&dir.join("planner.onnx"), &[("maps", vec![1, 5, 3, 120, 160])], &[("q", vec![1, 12])]).unwrap();
    planner.warm_up().unwrap();
    let q_ix = planner.output_index("q").unwrap();

    let mut rgb: Vec<u8> = (0..320 * 240 * 3).map(|i: usize| ((i * 2_654_435_761) >> 13) as u8).collect();
    let mut features: Features = [0.0; 256];
    let mut window: WindowTensor = [[0.0; 256]; 5];
    let mut q = [0f32; 5];
    let mut checksum = 0f64;

    let encoder = count("encoder", |i| {
        let n = rgb.len();
        rgb[i % n] = i as u8;
        backend.encode(&rgb, &mut features).unwrap();
        checksum += f64::from(features[i % 256]);
    });
    let policy = count("policy", |i| {
        window[i % 5] = features;
        window[i % 5][i % 256] = (i % 7) as f32 * 0.1;
        backend.policy(&window, &mut q).unwrap();
        checksum += f64::from(q[i % 5]);
    });
    let plan = count("planner", |i| {
        let maps = planner.input_mut(0);
        maps[(i * 7919) % maps.len()] = (i % 2) as f32;
        planner.run_in_place().unwrap();
        checksum += f64::from(planner.output(q_ix)[i % 12]);
    });
    // the streaming planner through PlannerNet (the arena is the default backend): rollouts of
    // 50 decisions, each starting afresh, its state carried between calls in buffers of its own
    let mut stream = PlannerNet::load(&dir.join("planner_stream.onnx")).unwrap();
    assert!(stream.is_stream());
    let mut maps = vec![0f32; PLAN_WINDOW * OBS_LEN];
    let mut calls = 0usize;
    stream.q(&maps, 0).unwrap();
    let stream_plan = count("planner_stream", |i| {
        let n = maps.len();
        maps[(i * 7919) % n] = (i % 2) as f32;
        let q = stream.q(&maps, calls % 50).unwrap();
        calls += 1;
        checksum += f64::from(q[i % 12]);
    });
    // the same on 2 threads (`flightd plan`'s default): posting a split product to the
    // helper allocates nothing on either thread
    let mut stream2 = PlannerNet::load_threads(&dir.join("planner_stream.onnx"), 2).unwrap();
    let mut calls2 = 0usize;
    stream2.q(&maps, 0).unwrap();
    let stream_plan2 = count("planner_stream on 2 threads", |i| {
        let n = maps.len();
        maps[(i * 7919) % n] = (i % 2) as f32;
        let q = stream2.q(&maps, calls2 % 50).unwrap();
        calls2 += 1;
        checksum += f64::from(q[i % 12]);
    });
    assert!(checksum.is_finite(), "outputs not finite: {checksum}");
    assert_eq!(
        (encoder, policy, plan, stream_plan, stream_plan2),
        (0, 0, 0, 0, 0),
        "allocations in {RUNS} runs: encoder {encoder}, policy {policy}, planner {plan}, streaming planner {stream_plan}, on 2 threads {stream_plan2}"
    );
}
