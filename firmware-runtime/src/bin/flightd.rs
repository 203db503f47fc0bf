//! `flightd`: fly the learned avoidance policy through a PX4-style autopilot, or verify a model.
//!
//! ```text
//! flightd fly [--config FILE] [--duration-s S]   # defaults fly the SITL
//! flightd fly --mission FILE [--config FILE]     # fly a mission: planned path + avoidance
//! flightd plan --scenario FILE [--threads N]      # plan a path on a known map with the planner network (JSON + PNG)
//! flightd verify-model PATH.onnx                 # reference inputs through tract, |diff| <= 1e-4
//! flightd check-config FILE                      # parse + validate, print the effective config
//! flightd check [--config FILE] [--wait-s S]     # autopilot link + camera, never arms
//! flightd bench [--backend arena|tract] [--threads N] [--iterations N] [--models DIR] [--json]   # encoder, policy, full tick latency
//! ```

use std::path::PathBuf;
use std::sync::atomic::Ordering;
use std::sync::Arc;

use anyhow::Context;
use clap::{Parser, Subcommand};

use firmware_runtime::config::{BackendKind, Config};
use firmware_runtime::control::ports::{FramedSetpoint, SetpointFrame};
use firmware_runtime::control::setpoint::select;
use firmware_runtime::control::window::{Features, WindowTensor};
use firmware_runtime::inference::backend::Backend;
use firmware_runtime::inference::arena::ArenaBackend;
use firmware_runtime::inference::tract::{TractBackend, TractOptions, MAX_THREADS};
use firmware_runtime::link::codec::{self, Sender};
use firmware_runtime::inference::verify::{verify_model, TOLERANCE};
use firmware_runtime::runtime::{self, Signals};

/// Heap allocations so far, all threads (`bench`'s allocations per run, `fly`'s steady state).
static ALLOCS: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
fn note_allocation() {
    ALLOCS.fetch_add(1, Ordering::Relaxed);
}
#[global_allocator]
static GLOBAL: firmware_runtime::alloc_count::CountingAlloc = firmware_runtime::alloc_count::CountingAlloc::new(note_allocation);

/// Allocations so far, all threads (the counter `fly` reports the avoid phase's steady state from).
fn allocations() -> u64 {
    ALLOCS.load(Ordering::Relaxed)
}

#[derive(Parser)]
#[command(
    name = "flightd",
    version,
    about = "Companion-computer runtime: camera -> encoder + D3RQN -> MAVLink velocity setpoints",
    long_about = "Companion-computer runtime: camera -> encoder + D3RQN -> MAVLink velocity setpoints.\n\nLogs go to stderr; RUST_LOG filters them (default info; e.g. RUST_LOG=firmware_runtime=debug)."
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Fly: handshake, OFFBOARD, arm, take off, avoid, land/hold. Ctrl-C lands, a second Ctrl-C exits.
    Fly {
        /// TOML config (see the crate docs for every field); without it the defaults fly the SITL.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Stop after this many seconds of tick time (sim time with the frame clock).
        #[arg(long)]
        duration_s: Option<f64>,
        /// Stop after this many seconds of wall time, whatever the clock; exit 1 with a message
        /// naming the endpoint if no autopilot heartbeat came by then (a bound for harnesses: the
        /// frame clock's tick time stands still until the SITL's first frame).
        #[arg(long)]
        max_wall_s: Option<f64>,
        /// Fly a mission (TOML, firmware-runtime/README.md 'Missions'): checked on its known map
        /// and planned before the link opens (refused: exit 1, nothing armed); the avoid phase
        /// then follows the planned path, the avoidance policy taking over where its Q-values
        /// reject the path, re-planning, and landing at the goal. The summary's `mission` object
        /// is also printed as the last line of stdout.
        #[arg(long, value_name = "FILE")]
        mission: Option<PathBuf>,
    },
    /// Run PATH's reference inputs (PATH.ref/input_*.npy) through tract and compare with
    /// PATH.ref/output_*.npy; also checks PATH's card. Exit 1 on mismatch.
    VerifyModel {
        /// The .onnx file; its .card.json and .ref/ must lie beside it.
        path: PathBuf,
    },
    /// Latency of the encoder, the policy and the full tick (preprocess + encode + policy +
    /// setpoint serialisation) with the chosen backend, on this machine. With --json the last line is one
    /// JSON object: {"encoder"|"policy"|"tick": {p50_ms, p99_ms, max_ms, allocs_per_run},
    /// "samples_ms": {stage: [ms, ...]}, "threads", "conv", ...}.
    Bench {
        /// Timed runs per stage (after 3 warm-up runs).
        #[arg(long, default_value_t = 50)]
        iterations: usize,
        /// Model folder (encoder.onnx, avoid_policy.onnx); default: as `fly` (FLIGHTD_MODELS or onnx-models/).
        #[arg(long)]
        models: Option<PathBuf>,
        /// Threads per inference run (1: the calling thread; N > 1, tract only: a pool of N
        /// threads that tract's matrix products and the direct convolutions split across).
        #[arg(long, default_value_t = 1)]
        threads: usize,
        /// Backend: `arena` (planned at load, no allocation per run) or `tract`. Default: as
        /// `fly` (`$FLIGHTD_BACKEND`, else arena).
        #[arg(long, value_enum)]
        backend: Option<BackendArg>,
        /// Convolution path: `winograd` (default: stride-1 layers as Winograd F(2x2), the rest
        /// on the direct AVX2 kernel), `direct` (all on the direct kernel) or `tract` (tract's own
        /// im2col + matrix product, the path before both), for same-run comparisons.
        #[arg(long, value_enum, default_value_t = ConvPath::Winograd)]
        conv: ConvPath,
        /// Also print where each run's time goes to stderr: per graph node (tract) or per arena step (arena).
        #[arg(long)]
        profile: bool,
        /// Print the JSON object as the last line.
        #[arg(long)]
        json: bool,
    },
    /// Global path planning on a known map (paper 3.2): rasterise the known obstacles with the
    /// shared rasteriser, run the planner D3RQN with tract, print the waypoints (local NED, m)
    /// as JSON and write a PNG. Unreachable or invalid start/goal: clear error, exit 1.
    Plan(firmware_runtime::plan::PlanArgs),
    /// Before a first flight: listen for the autopilot's HEARTBEAT on link.endpoint (sending
    /// only our own) and read frames from the camera; report both, never arm or command.
    /// Exit 1 if either fails.
    Check {
        /// TOML config; default as `fly` ($FLIGHTD_CONFIG, else /etc/flightd/flightd.toml).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Longest wait for heartbeats, and for the frames, s.
        #[arg(long, default_value_t = 5.0)]
        wait_s: f64,
        /// Frames to time.
        #[arg(long, default_value_t = 30)]
        frames: u32,
    },
    /// Parse and validate a config file, print the effective configuration.
    CheckConfig {
        /// The TOML file.
        path: PathBuf,
    },
}

/// Which convolution implementation `bench` loads.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum ConvPath {
    Winograd,
    Direct,
    Tract,
}

/// `bench --backend`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum BackendArg {
    Arena,
    Tract,
}

/// What `bench` runs.
struct BenchArgs {
    backend: Option<BackendArg>,
    iterations: usize,
    models: Option<PathBuf>,
    threads: usize,
    conv: ConvPath,
    profile: bool,
    json: bool,
}

/// `--config`, else `$FLIGHTD_CONFIG`, else /etc/flightd/flightd.toml, else the defaults.
fn load_config(flag: Option<&PathBuf>) -> anyhow::Result<Config> {
    let env = std::env::var_os(firmware_runtime::paths::CONFIG_ENV);
    let choice = firmware_runtime::paths::config_path(flag.map(PathBuf::as_path), env.as_deref(), &|p: &std::path::Path| p.exists());
    tracing::info!(config = ?choice, "configuration");
    match choice.path() {
        Some(path) => Ok(Config::load(path)?),
        None => Ok(Config::default()),
    }
}

fn main() -> std::process::ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info".into()))
        .with_writer(std::io::stderr)
        .init();
    match run(Cli::parse()) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(error) => {
            eprintln!("flightd: error: {error:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::VerifyModel { path } => {
            let report = verify_model(&path)?;
            for output in &report.outputs {
                println!("{}: {} ok ({} values, max |diff| {:.3e} <= {:.0e})", path.display(), output.name, output.elements, output.max_abs_diff, TOLERANCE);
            }
            Ok(())
        }
        Command::Bench { iterations, models, threads, backend, conv, profile, json } => bench(&BenchArgs { backend, iterations, models, threads, conv, profile, json }),
        Command::Plan(args) => Ok(firmware_runtime::plan::run(&args)?),
        Command::Check { config, wait_s, frames } => {
            anyhow::ensure!(wait_s.is_finite() && wait_s > 0.0, "--wait-s {wait_s}: give a positive number of seconds");
            let config = load_config(config.as_ref())?;
            let report = firmware_runtime::check::run(&config, std::time::Duration::from_secs_f64(wait_s), frames)?;
            for (what, verdict) in [("link", &report.link), ("camera", &report.camera)] {
                let (tag, text) = match verdict {
                    firmware_runtime::check::Verdict::Ok(t) => ("ok", t),
                    firmware_runtime::check::Verdict::Warn(t) => ("WARN", t),
                    firmware_runtime::check::Verdict::Fail(t) => ("FAIL", t),
                };
                println!("{what:7}{tag:5} {text}");
            }
            anyhow::ensure!(report.passed(), "check failed (nothing was armed or commanded)");
            Ok(())
        }
        Command::CheckConfig { path } => {
            let config = Config::load(&path)?;
            let (encoder, policy) = config.model_paths();
            println!("{config:#?}\nencoder: {}\navoid_policy: {}", encoder.display(), policy.display());
            Ok(())
        }
        Command::Fly { config, duration_s, max_wall_s, mission } => {
            for (flag, v) in [("--duration-s", duration_s), ("--max-wall-s", max_wall_s)] {
                if let Some(v) = v {
                    anyhow::ensure!(v.is_finite() && v > 0.0, "{flag} {v}: give a positive number of seconds");
                }
            }
            let config = load_config(config.as_ref())?;
            // A mission is checked and planned before anything else is opened: refused, nothing is armed.
            let mission = match &mission {
                Some(path) => {
                    anyhow::ensure!(
                        config.control.after_flight == firmware_runtime::config::AfterFlight::Exit,
                        "--mission {}: a mission is flown once; control.after_flight must be \"exit\" (nothing was armed)",
                        path.display()
                    );
                    let model = config.models_dir().join(firmware_runtime::plan::DEFAULT_PLANNER);
                    let run = firmware_runtime::mission::MissionRun::prepare(path, &model).with_context(|| format!("mission {} refused (nothing was armed)", path.display()))?;
                    Some(run)
                }
                None => None,
            };
            let (encoder, policy) = config.model_paths();
            let backend = runtime::load_backend(&config).with_context(|| {
                format!("loading models {} and {} (set models.dir or FLIGHTD_MODELS)", encoder.display(), policy.display())
            })?;
            tracing::info!(encoder = %encoder.display(), policy = %policy.display(), backend = backend.kind().as_str(), "models checked");
            let signals = Arc::new(Signals::default());
            let handler = signals.clone();
            ctrlc::set_handler(move || {
                if handler.land.swap(true, Ordering::Relaxed) {
                    handler.exit.store(true, Ordering::Relaxed);
                }
            })
            .context("installing the Ctrl-C handler")?;
            let limits = runtime::Limits { tick_s: duration_s, wall_s: max_wall_s, allocations: Some(allocations) };
            let summary = runtime::fly_mission(&config, Box::new(backend), &signals, limits, mission)?;
            let json = serde_json::to_string_pretty(&summary)?;
            eprintln!("{}\ncounters: {:?}\nfinal phase: {:?}\nsteady-state allocations: {:?}", summary.latency, summary.counters, summary.final_phase, summary.steady_state);
            let out = &config.telemetry.latency_json;
            if !out.as_os_str().is_empty() {
                std::fs::write(out, &json).with_context(|| format!("writing {}", out.display()))?;
                tracing::info!(path = %out.display(), "latency report written");
            }
            if let Some(m) = &summary.mission {
                println!("{}", serde_json::json!({ "mission": m }));
            }
            Ok(())
        }
    }
}

#[derive(serde::Serialize)]
struct StageStats {
    p50_ms: f64,
    p99_ms: f64,
    max_ms: f64,
    allocs_per_run: f64,
}

fn stats(ms: &[f64], allocs: u64) -> StageStats {
    let n = ms.len().max(1);
    let mut ms = ms.to_vec();
    ms.sort_by(f64::total_cmp);
    let at = |p: f64| ms.get(((ms.len().saturating_sub(1)) as f64 * p).round() as usize).copied().unwrap_or(f64::NAN);
    StageStats { p50_ms: at(0.5), p99_ms: at(0.99), max_ms: at(1.0), allocs_per_run: allocs as f64 / n as f64 }
}

/// Warm up 3 runs, then time `iterations` runs: the statistics and the raw samples (ms).
fn time_stage(iterations: usize, mut f: impl FnMut() -> anyhow::Result<()>) -> anyhow::Result<(StageStats, Vec<f64>)> {
    for _ in 0..3 {
        f()?;
    }
    let mut ms = Vec::with_capacity(iterations);
    let a0 = ALLOCS.load(Ordering::Relaxed);
    for _ in 0..iterations {
        let t = std::time::Instant::now();
        f()?;
        ms.push(t.elapsed().as_secs_f64() * 1e3); // within capacity: no allocation counted
    }
    let allocs = ALLOCS.load(Ordering::Relaxed) - a0;
    Ok((stats(&ms, allocs), ms))
}

fn bench(args: &BenchArgs) -> anyhow::Result<()> {
    let &BenchArgs { iterations, threads, conv, profile, json, .. } = args;
    if !(1..=MAX_THREADS).contains(&threads) {
        anyhow::bail!("--threads {threads}: use 1 to {MAX_THREADS} (1 runs on the calling thread, N > 1 adds a pool of N threads)");
    }
    if iterations == 0 {
        anyhow::bail!("--iterations 0: time at least one run");
    }
    let mut config = Config::default();
    if let Some(dir) = &args.models {
        config.models.dir = Some(dir.clone());
    }
    let (encoder, policy) = config.model_paths();
    let kind = match args.backend {
        Some(BackendArg::Arena) => BackendKind::Arena,
        Some(BackendArg::Tract) => BackendKind::Tract,
        None => BackendKind::effective(config.models.backend)?,
    };
    let options = TractOptions { threads, direct_conv: conv != ConvPath::Tract, winograd: conv == ConvPath::Winograd };
    let loading = || format!("loading {} and {}", encoder.display(), policy.display());
    let mut tract = None;
    let mut arena = None;
    let backend: &mut dyn Backend = match kind {
        BackendKind::Tract => tract.insert(TractBackend::load_with(&encoder, &policy, &options).with_context(loading)?),
        BackendKind::Arena => {
            anyhow::ensure!(threads == 1, "--threads {threads}: the arena backend runs on one thread (use --backend tract for a pool)");
            anyhow::ensure!(conv == ConvPath::Winograd, "--conv: the arena backend runs the default convolutions (Winograd where stride 1, else direct)");
            let mut b = ArenaBackend::load(&encoder, &policy).with_context(loading)?;
            b.warm_up()?;
            arena.insert(b)
        }
    };
    // A deterministic textured frame (the cost does not depend on content).
    let rgb: Vec<u8> = (0..320 * 240 * 3).map(|i: usize| ((i * 2_654_435_761) >> 13) as u8).collect();
    let mut features: Features = [0.0; 256];
    let mut window: WindowTensor = [[0.5; 256]; 5];
    let mut q = [0.0f32; 5];
    let (enc, enc_ms) = time_stage(iterations, || {
        backend.encode(&rgb, &mut features).map(|_| ()).map_err(anyhow::Error::from)
    })?;
    let (pol, pol_ms) = time_stage(iterations, || backend.policy(&window, &mut q).map_err(anyhow::Error::from))?;
    let mut sender = Sender { system_id: 1, component_id: 191, sequence: 0 };
    let mut raw = mavlink::MAVLinkV2MessageRaw::new();
    let mut sent_bytes = 0usize;
    let (tick, tick_ms) = time_stage(iterations, || {
        backend.encode(&rgb, &mut features)?;
        window.rotate_left(1);
        window[4] = features;
        backend.policy(&window, &mut q)?;
        let (_, body) = select(&q, 2.0)?;
        let sp = FramedSetpoint { frame: SetpointFrame::BodyFrd, velocity_mps: [body.forward_mps, body.right_mps, body.down_mps], yaw_rate_rps: body.yaw_rate_rps, body };
        sent_bytes += sender.encode(&mut raw, &codec::setpoint_message((1, 1), &sp, 0), None).len();
        Ok(())
    })?;
    if let (true, Some(backend)) = (profile, tract.as_mut()) {
        let (enc_model, pol_model) = backend.models_mut();
        for (name, model) in [("encoder", enc_model), ("policy", pol_model)] {
            let nodes = model.profile(iterations.clamp(1, 10))?;
            let total: f64 = nodes.iter().map(|n| n.ms).sum();
            eprintln!("{name}: {total:.3} ms per run in nodes, slowest first");
            for n in nodes.iter().take(16) {
                eprintln!("  {:8.3} ms {:5.1}%  {:18} {}", n.ms, 100.0 * n.ms / total.max(1e-9), n.op, n.name);
            }
        }
    }
    if let (true, Some(backend)) = (profile, arena.as_mut()) {
        let (enc_model, pol_model) = backend.models_mut();
        for (name, model) in [("encoder", enc_model), ("policy", pol_model)] {
            let mut steps = model.profile(iterations.clamp(1, 10))?;
            let total: f64 = steps.iter().map(|s| s.ms).sum();
            steps.sort_by(|a, b| b.ms.total_cmp(&a.ms));
            eprintln!("{name}: {total:.3} ms per run in arena steps, slowest first");
            for s in steps.iter().take(16) {
                eprintln!("  {:8.3} ms {:5.1}%  {}", s.ms, 100.0 * s.ms / total.max(1e-9), s.step);
            }
        }
    }
    let report = serde_json::json!({
        "encoder": enc, "policy": pol, "tick": tick,
        "threads": threads, "iterations": iterations, "backend": match kind { BackendKind::Arena => "arena", BackendKind::Tract => "tract-onnx 0.23" },
        "arena_bytes": arena.as_mut().map(|a| { let (e, p) = a.models_mut(); e.arena_bytes() + p.arena_bytes() }),
        "conv": match conv { ConvPath::Winograd => "winograd", ConvPath::Direct => "direct", ConvPath::Tract => "tract" },
        "direct_convs": match (&mut tract, &mut arena) { (Some(t), _) => t.encoder_direct_convs(), (_, Some(a)) => a.models_mut().0.direct_convs(), _ => 0 },
        "models": config.models.dir.as_ref().map(|d| d.display().to_string()),
        "setpoint_bytes": sent_bytes / (iterations + 3),
        "samples_ms": { "encoder": enc_ms, "policy": pol_ms, "tick": tick_ms },
    });
    if !json {
        for (name, s) in [("encoder", &report["encoder"]), ("policy", &report["policy"]), ("tick", &report["tick"])] {
            println!("{name:8} p50 {:8.3} ms  p99 {:8.3} ms  max {:8.3} ms  allocs/run {:8.1}", s["p50_ms"].as_f64().unwrap_or(f64::NAN), s["p99_ms"].as_f64().unwrap_or(f64::NAN), s["max_ms"].as_f64().unwrap_or(f64::NAN), s["allocs_per_run"].as_f64().unwrap_or(f64::NAN));
        }
    }
    println!("{}", serde_json::to_string(&report)?);
    Ok(())
}
