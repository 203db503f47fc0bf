//! `flightd`: fly the learned avoidance policy through a PX4-style autopilot, or verify a model.
//!
//! ```text
//! flightd fly [--config FILE] [--duration-s S]   # defaults fly the SITL
//! flightd verify-model PATH.onnx                 # reference inputs through tract, |diff| <= 1e-4
//! flightd check-config FILE                      # parse + validate, print the effective config
//! ```

use std::path::PathBuf;
use std::sync::atomic::Ordering;
use std::sync::Arc;

use anyhow::Context;
use clap::{Parser, Subcommand};

use firmware_runtime::config::Config;
use firmware_runtime::inference::verify::{verify_model, TOLERANCE};
use firmware_runtime::runtime::{self, Signals};

#[derive(Parser)]
#[command(name = "flightd", version, about = "Companion-computer runtime: camera -> encoder + D3RQN -> MAVLink velocity setpoints")]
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
    },
    /// Run PATH's reference inputs (PATH.ref/input_*.npy) through tract and compare with
    /// PATH.ref/output_*.npy; also checks PATH's card. Exit 1 on mismatch.
    VerifyModel {
        /// The .onnx file; its .card.json and .ref/ must lie beside it.
        path: PathBuf,
    },
    /// Parse and validate a config file, print the effective configuration.
    CheckConfig {
        /// The TOML file.
        path: PathBuf,
    },
}

fn load_config(path: Option<&PathBuf>) -> anyhow::Result<Config> {
    match path {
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
        Command::CheckConfig { path } => {
            let config = Config::load(&path)?;
            let (encoder, policy) = config.model_paths();
            println!("{config:#?}\nencoder: {}\navoid_policy: {}", encoder.display(), policy.display());
            Ok(())
        }
        Command::Fly { config, duration_s } => {
            let config = load_config(config.as_ref())?;
            let (encoder, policy) = config.model_paths();
            let backend = runtime::load_backend(&config).with_context(|| {
                format!("loading models {} and {} (set models.dir or FLIGHTD_MODELS)", encoder.display(), policy.display())
            })?;
            tracing::info!(encoder = %encoder.display(), policy = %policy.display(), "models checked");
            let signals = Arc::new(Signals::default());
            let handler = signals.clone();
            ctrlc::set_handler(move || {
                if handler.land.swap(true, Ordering::Relaxed) {
                    handler.exit.store(true, Ordering::Relaxed);
                }
            })
            .context("installing the Ctrl-C handler")?;
            let summary = runtime::fly(&config, Box::new(backend), &signals, duration_s)?;
            let json = serde_json::to_string_pretty(&summary)?;
            eprintln!("{}\ncounters: {:?}\nfinal phase: {:?}", summary.latency, summary.counters, summary.final_phase);
            let out = &config.telemetry.latency_json;
            if !out.as_os_str().is_empty() {
                std::fs::write(out, &json).with_context(|| format!("writing {}", out.display()))?;
                tracing::info!(path = %out.display(), "latency report written");
            }
            Ok(())
        }
    }
}
